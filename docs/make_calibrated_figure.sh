#!/usr/bin/env bash
# Reproduces docs/figures/calibrated_multibody_coal-30.png (issue 12's figure: the head
# sprocket's tight side, point 145, and three more points, truth against the calibrated
# estimate with its band; the RMS along the loop, calibrated against the interpolation
# baseline) on the rigid-link multibody truth of the paper conveyor carrying 30 % less coal
# than configured, and prints the evaluation. The calibration (7 virtual multibody runs)
# is the long part: 5-12 minutes here.
set -euo pipefail
out=${1:-docs/figures}
work=$(mktemp -d)
mkdir -p "$out"
chaintension config show --preset paper > "$work/paper.toml"
sed 's/^coal_per_metre = 480.0/coal_per_metre = 336.0/' "$work/paper.toml" > "$work/coal-30.toml"
grep -q "^coal_per_metre = 336.0" "$work/coal-30.toml"
chaintension calibrate --preset paper --q 8 --plant multibody --out "$work/cal.nc" --quiet
chaintension simulate "$work/coal-30.toml" --duration 5 --plant multibody --solver rk4 \
  --out "$work/run.nc" --quiet
chaintension sensors "$work/run.nc" --q 8 --seed 1 --out "$work/s.csv"
chaintension estimate --preset paper --data "$work/s.csv" --observer calibrated \
  --calibration "$work/cal.nc" --out "$work/est.nc" --quiet
chaintension estimate --preset paper --data "$work/s.csv" --observer interpolate \
  --out "$work/base.nc" --quiet
chaintension evaluate "$work/est.nc" --truth "$work/run.nc" --baseline "$work/base.nc"
chaintension plot "$work/est.nc" --truth "$work/run.nc" --baseline "$work/base.nc" \
  --points 145,0,72,73 --out "$out/calibrated_multibody_coal-30.png"
rm -rf "$work"
