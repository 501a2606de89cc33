"""Linear simulator at n = 16,000 elements: wall time per simulated second, repeated.

Run on demand: ``python benchmarks/bench_linear_16k.py [--repeats 4] [--rate 1000]``.
Prints, for the ``modal`` integrator on the face-300 chain lengthened to Ns = 7999
(n = 16,000), the wall seconds per simulated second of each repeat and their median;
the ``rk4`` integrator is timed once over a shorter window as the baseline of the same run.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

from chaintension import build_model, load_preset
from chaintension.simulate import simulate


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=4)
    ap.add_argument("--rate", type=float, default=1000.0, help="output samples per s")
    ap.add_argument("--duration", type=float, default=5.0, help="simulated s per repeat")
    args = ap.parse_args(argv)
    cfg = load_preset("face-300")
    cfg = cfg.replace(conveyor=dataclasses.replace(cfg.conveyor, centre_distance=7999 * 0.152))
    model = build_model(cfg)
    t0 = time.perf_counter()
    simulate(model, duration=0.05, plant="linear", solver="rk4", sample_rate=args.rate)
    rk4 = (time.perf_counter() - t0) / 0.05
    costs = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        simulate(model, duration=args.duration, plant="linear", solver="modal",
                 sample_rate=args.rate)
        costs.append((time.perf_counter() - t0) / args.duration)
    med = statistics.median(costs)
    print(f"n = {model.n}, output {args.rate:g} Hz")
    print("modal: wall s per simulated s, each repeat: "
          + ", ".join(f"{c:.2f}" for c in costs) + f"; median {med:.2f} "
          f"({1 / med:.2f}x real time)")
    print(f"rk4 (0.05 s window, setup included): {rk4:.1f} s per simulated s; "
          f"rk4 / modal = {rk4 / med:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
