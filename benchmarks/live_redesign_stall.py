"""The stall when sensors die or are flagged: each new sensor set needs the steady Kalman
design of the remaining sensors (a Riccati equation at full order, seconds).

A lumped truth run of a preset is sampled by its sensors (1 kHz), and tension sensors die
one after another (NaN from ``--die`` seconds on, one more each second); the record is
replayed at ``--speed`` times real time through :class:`chaintension.live.Monitor` (below
1 on a loaded machine, so that the estimator keeps up and the lag shows the stall, not a
lack of throughput). Three runs on the same data, in the same process: the baseline
makes each design at once in the estimator's loop (``background_designs=False``, what
the service did); then in a worker thread (the first fix tried: SciPy's QZ holds the
interpreter lock, so it stalls too); then in a worker process (what the service does).
Printed per run: the estimator's time per block (p50 / max: the stall is one block that
waits for a design), the lag (sample due -> estimate) p50 / p99 / max, the designs made
and their total time, and the ratios against the baseline.

    nice -n 10 python benchmarks/live_redesign_stall.py                  # paper, 3 sensors
    nice -n 10 python benchmarks/live_redesign_stall.py --preset face-300 --speed 0.2
"""

from __future__ import annotations

import argparse
import asyncio
import os
import time

import numpy as np

from chaintension.config import load_preset
from chaintension.io.sensors import SensorData, layout_from_config, synthesize
from chaintension.live import Monitor, ReplaySource
from chaintension.model.chain import build_model
from chaintension.observe.availability import SteadyRegimes
from chaintension.simulation.run import simulate


def record(preset: str, seconds: float, die: float, dead: int) -> tuple:
    cfg = load_preset(preset)
    truth = simulate(build_model(cfg), duration=seconds, plant="lumped",
                     sample_rate=cfg.sensors.rate).to_xarray()
    data = synthesize(truth, layout_from_config(cfg), rng=np.random.default_rng(0))
    tension = data.tension.copy()
    for j in range(dead):
        tension[data.time >= die + j, j] = np.nan
    return cfg, SensorData(time=data.time, points=data.points, tension=tension,
                           speed=data.speed, torque=data.torque)


def run(cfg, data, *, background: bool, speed: float, worker: str = "process") -> dict:
    SteadyRegimes.worker = worker
    mon = Monitor(cfg, ReplaySource(data, speed=speed, block=cfg.monitor.block),
                  background_designs=background)
    blocks = []
    process = mon._process

    def timed(blk):  # the estimator thread's time per block
        t = time.perf_counter()
        try:
            return process(blk)
        finally:
            blocks.append(time.perf_counter() - t)

    mon._process = timed
    t0 = time.perf_counter()
    rep = asyncio.run(mon.run())
    wall = time.perf_counter() - t0
    reg = mon._estimator.regimes
    return {"block50": float(np.median(blocks)), "blockmax": float(np.max(blocks)),
            "p50": rep.lag_p50, "p99": rep.lag_p99, "max": rep.lag_max, "wall": wall,
            "designs": reg.redesigns, "design_s": reg.design_s,
            "stand_in": reg.stand_in_steps, "samples": rep.samples}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--die", type=float, default=2.0, help="first sensor dies at (s)")
    ap.add_argument("--dead", type=int, default=3, help="sensors that die, 1 s apart")
    ap.add_argument("--speed", type=float, default=0.25, help="replay speed (default 0.25)")
    args = ap.parse_args()
    cfg, data = record(args.preset, args.seconds, args.die, args.dead)
    print(f"{args.preset}: {data.time.size} samples at {cfg.sensors.rate:g} Hz, "
          f"{args.dead} tension sensors die from {args.die:g} s, 1 s apart; replay at "
          f"{args.speed:g}x; "
          f"load average {os.getloadavg()[0]:.2f}")
    base = run(cfg, data, background=False, speed=args.speed)
    thread = run(cfg, data, background=True, speed=args.speed, worker="thread")
    fix = run(cfg, data, background=True, speed=args.speed, worker="process")
    print(f"{'':22s}{'block p50':>11s}{'max':>10s}{'lag p50':>10s}{'p99':>10s}{'max':>10s}"
          f"{'designs':>9s}{'design s':>10s}{'stand-in':>10s}")
    for name, r in (("in the loop (before)", base), ("worker thread", thread),
                    ("worker process (now)", fix)):
        print(f"{name:22s}{1e3 * r['block50']:>9.1f}ms{1e3 * r['blockmax']:>8.1f}ms"
              f"{1e3 * r['p50']:>8.1f}ms{1e3 * r['p99']:>8.1f}ms"
              f"{1e3 * r['max']:>8.1f}ms{r['designs']:>9d}{r['design_s']:>10.2f}"
              f"{r['stand_in']:>10d}")
    print(f"ratios now/before: block max {fix['blockmax'] / base['blockmax']:.3g}, "
          f"lag p50 {fix['p50'] / base['p50']:.3g}, p99 {fix['p99'] / base['p99']:.3g}, "
          f"max {fix['max'] / base['max']:.3g}; "
          f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
