"""Predicted against measured wall time of observer designs, the observability test and the
time-varying filter (chaintension.observe.cost).

Run: ``python benchmarks/design_cost.py [--luenberger]`` (a few minutes; ``--luenberger``
adds the 78-state pole placement, about 2 minutes more). For each case the step is timed
and compared with its estimate; the ratio measured / predicted should be within about 3
either way on a machine of this class (the constants were measured on 2 shared cores at a
load average of about 5, so an idle machine shows ratios below 1).
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from chaintension.config import load_preset
from chaintension.io.sensors import equal_interval_layout, synthesize
from chaintension.model import build_model
from chaintension.observe.cost import design_seconds, observability_seconds, tv_realtime_factor
from chaintension.observe.design import design_observer
from chaintension.observe.estimator import estimate
from chaintension.observe.pbh import observability
from chaintension.observe.pipeline import auto_modes
from chaintension.simulation import simulate


def _row(what: str, predicted: float, measured: float) -> None:
    print(f"{what:44s} {predicted:12.3g} {measured:11.3g} {measured / predicted:6.2f}")


def main() -> None:
    print(f"load average {os.getloadavg()[0]:.2f}")
    print(f"{'case':44s} {'predicted s':>12s} {'measured s':>11s} {'ratio':>6s}")
    paper = load_preset("paper")
    cases = [("paper", 8, "kalman"), ("paper", 4, "kalman"), ("paper", 1, "kalman"),
             ("paper", 8, "luenberger"), ("paper", 6, "luenberger")]
    if "--luenberger" in sys.argv:
        cases.append(("paper", 4, "luenberger"))
    for preset, i0, method in cases:
        cfg = load_preset(preset)
        m = build_model(cfg, I0=i0)
        lay = equal_interval_layout(m, 8, cfg.sensors)
        t0 = time.perf_counter()
        d = design_observer(m, lay, method=method, modes=None)
        _row(f"{preset} I0={i0} {method} nodal ({d.system.n_states} states)",
             design_seconds(method, d.system.n_states), time.perf_counter() - t0)
    face = load_preset("face-300")
    m = build_model(face)
    lay = equal_interval_layout(m, 8, face.sensors)
    modes = auto_modes(m, face.sensors.rate)
    t0 = time.perf_counter()
    d = design_observer(m, lay, modes=modes)
    _row(f"face-300 kalman modal ({modes} modes, {d.system.n_states} states)",
         design_seconds("kalman", d.system.n_states, n=m.n, modes=modes),
         time.perf_counter() - t0)
    for cfg, i0 in ((paper, 1), (face, 4), (face, 2)):
        m = build_model(cfg, I0=i0)
        t0 = time.perf_counter()
        observability(m, equal_interval_layout(m, 8, cfg.sensors))
        _row(f"{cfg.name} I0={i0} observability (n = {m.n})", observability_seconds(m.n),
             time.perf_counter() - t0)
    full = build_model(paper)
    truth = simulate(full, duration=0.2).to_xarray()
    for i0 in (2, 1):
        m = build_model(paper, I0=i0)
        lay = equal_interval_layout(m, 8, paper.sensors)
        data = synthesize(truth, lay, rng=np.random.default_rng(0))
        d = design_observer(m, lay, method="kalman-tv", modes=None)
        res = estimate(d, data)
        span = float(data.time[-1] - data.time[0])
        _row(f"paper I0={i0} kalman-tv run, {span:g} s ({d.system.n_states} states)",
             span / tv_realtime_factor(d.system.n_states, lay.rate), res.run_s)


if __name__ == "__main__":
    main()
