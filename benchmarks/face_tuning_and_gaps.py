"""face-300: the tuned process noise and 5 % lost samples, with the large-scale observer.

Run on demand: ``python benchmarks/face_tuning_and_gaps.py`` (about 1 minute). The data of
``chaintension bench --preset face-300``: lumped truth 7 s, 16 equal-interval sensors,
1 % noise, error over 5.5-7 s, the modal observer. Prints the tuning (its wall time, the
tuned force noise, its mean NIS), the RMS error with the default and the tuned noise, and
the real-time factor of the block-by-block estimate written to a file, and the RMS and
real-time factor with 5 % of the tension cells lost at random (two runs each: the first
of a process faults its output memory in).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from chaintension import load_preset
from chaintension.memory import avoid_hugepage_stalls
from chaintension.observe import design_observer
from chaintension.observe.estimator import estimate
from chaintension.observe.modal import default_modes
from chaintension.observe.streaming import estimate_to_file
from chaintension.observe.tuning import tune_force_noise
from chaintension.study.bench import _truth_and_data
from chaintension.study.evaluate import rms_error

WINDOW = (5.5, 7.0)


def main() -> int:
    avoid_hugepage_stalls()  # see chaintension.memory
    model, truth, layout, data, away = _truth_and_data(load_preset("face-300"), 16, 7.0)
    modes = default_modes(model, layout.rate)
    t0 = time.perf_counter()
    tn = tune_force_noise(model, layout, data, modes=modes)
    print(f"tuning: {time.perf_counter() - t0:.1f} s, force {tn.noise.force:.3g} N/sqrt(Hz)"
          f"{' (grid end: ' + tn.bounded + ')' if tn.bounded else ''}, "
          f"mean NIS {tn.nis_tuned:.3f}")
    for label, noise in (("default", None), ("tuned", tn.noise)):
        res = estimate(design_observer(model, layout, noise=noise, modes=modes), data)
        err = rms_error(res.to_xarray(), truth, window=WINDOW)
        print(f"{label:8s} noise: RMS {100 * err.rms_relative:.2f} % of the mean tension, "
              f"worst point away from the sprockets "
              f"{100 * err.rms[away].max() / err.mean_tension:.2f} %, "
              f"2-sigma coverage {100 * err.coverage_2sigma:.1f} %")
    with tempfile.TemporaryDirectory() as tmp:
        for run in (1, 2):
            out = estimate_to_file(design_observer(model, layout, modes=modes), data,
                                   Path(tmp) / "e.nc")
            print(f"block by block to a file (complete record), run {run}: "
                  f"{out.realtime_factor:.2f}x real time")
    holey = data
    holey.tension[np.random.default_rng(1).random(holey.tension.shape) < 0.05] = np.nan
    design = design_observer(model, layout, modes=modes)
    for run in (1, 2):
        res = estimate(design, holey)
        err = rms_error(res.to_xarray(), truth, window=WINDOW)
        print(f"5 % of tension cells lost, run {run}: RMS {100 * err.rms_relative:.2f} %, "
              f"{res.realtime_factor:.2f}x real time")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
