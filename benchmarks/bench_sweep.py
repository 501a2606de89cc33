"""Sweep engine: the same 16-cell sweep on a local Dask cluster of one and of two workers.

In one run: the sweep (a grid of pretension x coal load, lumped truth, Kalman estimate,
about a second or two of work per cell on a short conveyor) with one worker, then with
two, each from an empty cell store. Prints wall seconds (cluster start separate), the
speed-up (target >= 1.7) and the engine's overhead per cell: the one-worker run's wall
time after the cluster is up, less the cells' own compute time, per cell.

Usage::

    python benchmarks/bench_sweep.py                 # 16 cells, 1 and 2 workers
    python benchmarks/bench_sweep.py --cells 24 --duration 2.0

The speed-up needs two idle cores: the load average is printed before and after.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

from chaintension.study.sweep import run_sweep
from chaintension.study.sweep_spec import sweep_from_toml


def sweep_text(cells: int, duration: float) -> str:
    half = cells // 2
    pre = ", ".join(f"{40e3 + 2e3 * k:.0f}.0" for k in range(half))
    return f"""
[sweep]
preset = "paper"
duration = {duration}
window = [{duration * 0.75}, {duration}]

[fixed]
"conveyor.centre_distance" = 3.648
"truth.solver" = "bdf"

[grid]
"conveyor.pretension" = [{pre}]
"load.coal_per_metre" = [100.0, 200.0]
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=16)
    ap.add_argument("--duration", type=float, default=1.5, help="s of truth per cell")
    args = ap.parse_args()
    spec = sweep_from_toml(sweep_text(args.cells, args.duration))
    print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; "
          f"{len(spec.cells)} cells")
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            run = run_sweep(spec, Path(tmp) / f"w{workers}.nc", n_workers=workers,
                            progress=False)
            runs[workers] = run
            compute = run.wall_s - run.connect_s
            print(f"{workers} worker(s): {run.wall_s:.1f} s wall, cluster start "
                  f"{run.connect_s:.1f} s, cells {compute:.1f} s, sum of cell times "
                  f"{run.cell_s:.1f} s ({run.cell_s / run.computed:.2f} s a cell)")
    one, two = runs[1], runs[2]
    speedup = (one.wall_s - one.connect_s) / (two.wall_s - two.connect_s)
    overhead = ((one.wall_s - one.connect_s) - one.cell_s) / one.computed
    print(f"speed-up two workers / one (cluster start excluded): {speedup:.2f} "
          f"(target 1.7); with the start: {one.wall_s / two.wall_s:.2f}")
    print(f"engine overhead per cell (one worker, after start): {overhead * 1e3:.0f} ms "
          f"({overhead / (one.cell_s / one.computed) * 100:.1f} % of a cell)")
    print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
