"""Missing samples: the steady filter by availability against the exact time-varying filter.

Run on demand: ``python benchmarks/compare_missing.py``. Paper preset, lumped truth (5 s),
8 equal-interval sensors, 1 % noise; for I0 = 1 and 4 and four cases of lost samples
(5 % and 20 % of the tension cells at random, sensor 2 dead from 1.5 s, both), prints the
RMS error (1-4.1 s), the 2-sigma coverage, the 1-sigma of ``kalman`` over that of
``kalman-tv`` (median and 5th percentile) and the cost of each in wall s per simulated s.
"""

from __future__ import annotations

import time

import numpy as np

from chaintension import build_model, load_preset
from chaintension.io.sensors import equal_interval_layout, synthesize
from chaintension.memory import avoid_hugepage_stalls
from chaintension.observe import design_observer
from chaintension.observe.estimator import estimate
from chaintension.simulation.run import simulate

CASES = ("drop5", "drop20", "dead", "dead+drop5")


def _holey(truth, layout, case: str):
    data = synthesize(truth, layout, rng=np.random.default_rng(0))
    rng = np.random.default_rng(1)
    frac = {"drop5": 0.05, "drop20": 0.20, "dead+drop5": 0.05}.get(case, 0.0)
    data.tension[rng.random(data.tension.shape) < frac] = np.nan
    if case.startswith("dead"):
        data.tension[data.time >= 1.5, 2] = np.nan
    return data


def main() -> int:
    avoid_hugepage_stalls()  # see chaintension.memory
    cfg = load_preset("paper")
    full = build_model(cfg)
    truth = simulate(full, duration=5.0, plant="lumped", solver="bdf").to_xarray()
    print(f"{'I0':>3} {'case':11s} {'rms kalman':>10} {'rms tv':>7} {'cov2 kalman':>11} "
          f"{'cov2 tv':>7} {'std ratio median':>16} {'p5':>5} {'s/sim s kalman':>14} "
          f"{'tv':>6}")
    for i0 in (1, 4):
        red = full.lumped(i0)
        layout = equal_interval_layout(red, 8, cfg.sensors)
        designs = {name: design_observer(red, layout, method=name)
                   for name in ("kalman", "kalman-tv")}
        actual = truth["tension"].values[:, red.table.contact_origin]
        sel = (truth["time"].values >= 1.0) & (truth["time"].values <= 4.1)
        for case in CASES:
            data = _holey(truth, layout, case)
            out = {}
            for name, d in designs.items():
                t0 = time.perf_counter()
                r = estimate(d, data)
                cost = (time.perf_counter() - t0) / 5.0
                e = r.tension[sel] - actual[sel]
                out[name] = (float(np.sqrt(np.mean(e**2))),
                             float(np.mean(np.abs(e) <= 2 * r.tension_std[sel])),
                             r.tension_std[sel], cost)
            ratio = out["kalman"][2] / out["kalman-tv"][2]
            print(f"{i0:3d} {case:11s} {out['kalman'][0]:10.0f} {out['kalman-tv'][0]:7.0f} "
                  f"{out['kalman'][1]:11.3f} {out['kalman-tv'][1]:7.3f} "
                  f"{np.median(ratio):16.3f} {np.percentile(ratio, 5):5.3f} "
                  f"{out['kalman'][3]:14.3f} {out['kalman-tv'][3]:6.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
