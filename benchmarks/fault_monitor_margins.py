"""The fault monitor's residual test: how far healthy and biased channels rise above baseline.

Run on demand: ``python benchmarks/fault_monitor_margins.py``. Paper preset, 8
equal-interval sensors, 1 % noise, 5 s. For the lumped and the prototype truth and
observers at I0 = 1, 4, 8 (lumped and modal reductions), prints each channel's largest
ratio of its windowed normalised residual power (0.25 s) after 1.5 s to its own level over
0.5-1.5 s (the 25th percentile of the windowed power), the statistic
:class:`chaintension.observe.estimator.FaultSettings` thresholds at 8; then the same for a
bias of 1, 2 and 5 kN added to sensor 2 from 2 s (lumped truth).
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from chaintension import build_model, load_preset
from chaintension.io.sensors import equal_interval_layout, synthesize
from chaintension.memory import avoid_hugepage_stalls
from chaintension.observe import design_observer
from chaintension.observe.estimator import FaultSettings, estimate
from chaintension.observe.faults import _baseline_level
from chaintension.observe.filter import innovation_variance
from chaintension.simulation.run import simulate


def _ratios(design, data) -> np.ndarray:
    res = estimate(design, data, faults=FaultSettings(enabled=False))
    s = design.system
    var = innovation_variance(s.H, design.gain.P_prior)
    e2 = (res.residual / s.y_sigma) ** 2 / var
    f = FaultSettings()
    alpha = s.dt / f.window_s
    ewma = lfilter([alpha], [1.0, alpha - 1.0], e2, axis=0)
    elapsed = res.time - res.time[0]
    base = _baseline_level(ewma[f.baseline_mask(elapsed)])  # the monitor's own level
    return (ewma[f.testing(elapsed)] / base).max(axis=0)


def main() -> int:
    avoid_hugepage_stalls()  # see chaintension.memory
    cfg = load_preset("paper")
    full = build_model(cfg)
    truths = {"lumped": simulate(full, duration=5.0, plant="lumped", solver="bdf").to_xarray(),
              "prototype": simulate(full, duration=5.0, plant="prototype").to_xarray()}
    print("largest ratio to the channel's own baseline, per channel "
          "(8 tensions, then head and tail speed); threshold 8")
    for name, truth in truths.items():
        for i0 in (1, 4, 8):
            red = full.lumped(i0)
            layout = equal_interval_layout(red, 8, cfg.sensors)
            data = synthesize(truth, layout, rng=np.random.default_rng(0))
            for method, design in (
                    ("lumped", design_observer(red, layout)),
                    ("modal", design_observer(full, layout, modes=red.n - 1))):
                r = _ratios(design, data)
                print(f"{name:9s} I0 = {i0} {method:6s}: " + " ".join(f"{x:5.1f}" for x in r))
    for i0 in (1, 4, 8):
        red = full.lumped(i0)
        layout = equal_interval_layout(red, 8, cfg.sensors)
        design = design_observer(red, layout)
        for bias in (1e3, 2e3, 5e3):
            data = synthesize(truths["lumped"], layout, rng=np.random.default_rng(0))
            data.tension[data.time >= 2.0, 2] += bias
            r = _ratios(design, data)
            print(f"bias {bias / 1e3:.0f} kN on sensor 2, I0 = {i0}: "
                  + " ".join(f"{x:5.1f}" for x in r))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
