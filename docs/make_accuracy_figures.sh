#!/usr/bin/env bash
# Reproduces docs/figures/accuracy_default.png, accuracy_structured.png and
# accuracy_calibrated.png (issue 12): multibody prototype truth, paper preset, q = 8 (1 %
# noise, seed 1); the estimate with the default and with the structured process noise, and
# the calibrated estimator (observe.calibration), each with the interpolation baseline's
# RMS along the loop, the trajectories at the head sprocket's tight (145) and slack (0)
# sides and at the tail's (72, 73), and prints the before/after numbers over 1-4.1 s.
# About 5 minutes here (the calibration's 7 virtual runs are most of it).
set -euo pipefail
out=${1:-docs/figures}
work=$(mktemp -d)
mkdir -p "$out"
chaintension simulate --preset paper --plant prototype --duration 5 --out "$work/run.nc" --quiet
chaintension sensors "$work/run.nc" --out "$work/s.csv" --q 8 --seed 1
chaintension estimate --preset paper --data "$work/s.csv" --out "$work/base.nc" --observer interpolate
for case in default structured calibrated; do
  extra=()
  [ "$case" = structured ] && extra=(--pretension-noise 2e4 --strand-noise 1e5)
  [ "$case" = calibrated ] && extra=(--observer calibrated)
  chaintension estimate --preset paper --data "$work/s.csv" --out "$work/e.nc" --quiet "${extra[@]}"
  echo "== $case"
  chaintension evaluate "$work/e.nc" --truth "$work/run.nc" --window 1,4.1 --data "$work/s.csv"
  chaintension plot "$work/e.nc" --truth "$work/run.nc" --baseline "$work/base.nc" \
    --window 1,4.1 --points 145,0,72,73 --out "$out/accuracy_$case.png"
done
rm -rf "$work"
