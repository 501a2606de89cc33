"""Predicted against measured wall time of short simulations (chaintension.simulation.cost).

Run: ``python benchmarks/simulation_cost.py``. For each preset and plant, a short RK4 run
is timed (after a warm-up that compiles the numba kernels) and compared with
``simulation_cost(...).seconds``; the ratio measured / predicted should be within about
3 either way on any machine of this class (the constants were fitted on 2 shared cores).
"""

from __future__ import annotations

import time

from chaintension.config import load_preset
from chaintension.model import build_model
from chaintension.simulation import simulate
from chaintension.simulation.cost import simulation_cost

CASES = [("paper", "lumped", 0.5), ("paper", "linear", 0.5), ("paper", "prototype", 0.5),
         ("face-300", "lumped", 0.1), ("face-300", "linear", 0.1),
         ("face-300", "prototype", 0.1)]


def main() -> None:
    print(f"{'preset':9s} {'plant':10s} {'n':>6s} {'steps':>8s} {'predicted s':>12s} "
          f"{'measured s':>11s} {'ratio':>6s}")
    for preset, plant, duration in CASES:
        model = build_model(load_preset(preset))
        simulate(model, duration=0.005, plant=plant)  # warm-up (numba compile)
        cost = simulation_cost(model, duration=duration, plant=plant)
        t0 = time.perf_counter()
        simulate(model, duration=duration, plant=plant)
        wall = time.perf_counter() - t0
        print(f"{preset:9s} {plant:10s} {model.n:6d} {cost.steps:8d} {cost.seconds:12.3g} "
              f"{wall:11.3g} {wall / cost.seconds:6.2f}")


if __name__ == "__main__":
    main()
