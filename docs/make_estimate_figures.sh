#!/usr/bin/env bash
# Reproduces docs/figures/estimate_q8.png, estimate_q4.png, estimate_q8_drop20.png and
# prints the RMS errors quoted in the observer issue's note. About 1 minute here.
set -euo pipefail
out=${1:-docs/figures}
work=$(mktemp -d)
mkdir -p "$out"
chaintension simulate --preset paper --duration 5 --out "$work/run.nc" --quiet
for q in 8 4; do
  chaintension sensors "$work/run.nc" --out "$work/s$q.csv" --q $q --seed 1
  chaintension estimate --preset paper --data "$work/s$q.csv" --out "$work/e$q.nc" --quiet
  chaintension plot "$work/e$q.nc" --truth "$work/run.nc" --out "$out/estimate_q$q.png"
  chaintension evaluate "$work/e$q.nc" --truth "$work/run.nc"
done
chaintension sensors "$work/run.nc" --out "$work/s8d.csv" --q 8 --seed 1 --drop 0.2
chaintension estimate --preset paper --data "$work/s8d.csv" --out "$work/e8d.nc" --quiet
chaintension plot "$work/e8d.nc" --truth "$work/run.nc" --out "$out/estimate_q8_drop20.png"
chaintension evaluate "$work/e8d.nc" --truth "$work/run.nc"
rm -rf "$work"
