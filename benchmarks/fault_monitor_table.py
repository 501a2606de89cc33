"""The fault monitor's table: fault x detected / delay / right channel / false flags.

Run on demand: ``python benchmarks/fault_monitor_table.py [SENSOR ...]``. Paper preset,
8 equal-interval sensors, 1 % noise, 3 s of start-up; for the lumped and the prototype
truth and lumped observers at I0 = 1, 4, 8, each fault of
:data:`chaintension.study.fault_table.FAULTS` on the given tension sensors (default 2)
from 1 s, and the healthy record (false flags). The default run's sensor 2, lumped truth,
I0 = 4 is the case of ``tests/unit/test_fault_monitor.py``; the rest is validation.
"""

from __future__ import annotations

import sys

import numpy as np

from chaintension import build_model, load_preset
from chaintension.io.sensors import equal_interval_layout, synthesize
from chaintension.memory import avoid_hugepage_stalls
from chaintension.observe import design_observer
from chaintension.observe.estimator import estimate
from chaintension.simulation.run import simulate
from chaintension.study.fault_table import FAULTS, fault_row


def main(argv: list[str]) -> int:
    avoid_hugepage_stalls()
    sensors = [int(a) for a in argv] or [2]
    cfg = load_preset("paper")
    full = build_model(cfg)
    truths = {"lumped": simulate(full, duration=3.0, plant="lumped").to_xarray(),
              "prototype": simulate(full, duration=3.0, plant="prototype").to_xarray()}
    print(f"{'truth':9s} {'I0':>2s} {'sensor':>6s} {'fault':24s} {'detected':8s} "
          f"{'delay s':>7s} {'channel':>7s} {'false flags':12s} {'outliers':>8s}")
    misses = 0
    for tname, truth in truths.items():
        for i0 in (1, 4, 8):
            red = full.lumped(i0)
            layout = equal_interval_layout(red, 8, cfg.sensors)
            design = design_observer(red, layout)
            data = synthesize(truth, layout, rng=np.random.default_rng(0))
            healthy = estimate(design, data)
            flags = list(np.flatnonzero(healthy.sensor_fault))
            print(f"{tname:9s} {i0:2d} {'-':>6s} {'healthy':24s} {'-':8s} {'-':>7s} "
                  f"{'-':>7s} {str(flags):12s} {'-':>8s}")
            misses += bool(flags)
            for j in sensors:
                for name in FAULTS:
                    r = fault_row(design, data, name, sensor=j)
                    ok = r.detected and not r.false_flags
                    misses += not ok
                    seen = "yes" if r.detected else "NO"
                    print(f"{tname:9s} {i0:2d} {j:6d} {name:24s} {seen:8s} {r.delay_s:7.3f} "
                          f"{r.channel:7d} {str(list(r.false_flags)):12s} {r.outliers:8d}")
    print(f"{misses} rows missed or with false flags")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
