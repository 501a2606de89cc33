#!/usr/bin/env bash
# Reproduces docs/figures/tuning_lumped.png and tuning_prototype.png (mean NIS against the
# process force noise, with the tuned value) and prints the RMS errors and coverage with the
# default and the tuned noise. About 2 minutes here.
set -euo pipefail
out=${1:-docs/figures}
work=$(mktemp -d)
mkdir -p "$out"
for truth in lumped prototype; do
  chaintension simulate --preset paper --plant "$truth" --duration 5 --out "$work/$truth.nc" --quiet
  chaintension sensors "$work/$truth.nc" --out "$work/s_$truth.csv" --q 8 --seed 1
  echo "== $truth truth, default process noise"
  chaintension estimate --preset paper --data "$work/s_$truth.csv" --out "$work/e.nc" --quiet
  chaintension evaluate "$work/e.nc" --truth "$work/$truth.nc"
  echo "== $truth truth, tuned process noise"
  chaintension estimate --preset paper --data "$work/s_$truth.csv" --out "$work/e.nc" --quiet \
    --tune-noise --tuning-plot "$out/tuning_$truth.png"
  chaintension evaluate "$work/e.nc" --truth "$work/$truth.nc"
done
rm -rf "$work"
