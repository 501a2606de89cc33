"""Where face-300's calibrated estimate misses: the tension around the tail sprocket on the
prototype truth with 20 % less pretension (``face300_calibrated.py``'s cache).

For contact points around the tail sprocket's wrap (point 1975) it prints, over the steady
window (5-9 s), the truth's mean and spread (low-pass filtered at 20 Hz), the calibrated
estimate's mean, the error's mean and spread (its RMS in % of the face's mean tension)
and the mean band. The calibration is fitted once from the cache's virtual runs and kept
as ``DIR/cal.nc``.

Run ``python benchmarks/face300_tail_zone.py DIR`` (DIR: ``face300_calibrated.py``'s
``--cache``; about 4 minutes the first time, 1 after).
"""

from __future__ import annotations

import argparse
import os

import numpy as np
import xarray as xr

from chaintension import build_model, layout_from_config, load_preset, synthesize
from chaintension.observe import (
    CalibrationSettings,
    fit_calibration,
    read_calibration,
    write_calibration,
)
from chaintension.observe.calibration_runs import (
    TRUTH_VARIABLES,
    calibration_configs,
    sample_runs,
)
from chaintension.observe.pipeline import record_layout
from chaintension.simulation.band import truth_in_band

POINTS = (1970, 1973, 1974, 1975, 1976, 1977, 1980, 1990, 2000, 2100)


def _load(path):
    with xr.open_dataset(path) as ds:
        return ds[list(TRUTH_VARIABLES)].load()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cache")
    args = ap.parse_args()
    cfg = load_preset("face-300")
    model = build_model(cfg)
    layout = layout_from_config(cfg, q=16)
    settings = CalibrationSettings(plant="prototype")
    truth = _load(os.path.join(args.cache, "truth-pretension-20%-off.nc"))
    data = synthesize(truth, layout, rng=np.random.default_rng(1))
    rlayout = record_layout(model, data)
    path = os.path.join(args.cache, "cal.nc")
    if not os.path.exists(path):
        confs = list(calibration_configs(cfg, settings.spread, settings.vary))
        truths = [(name, _load(os.path.join(args.cache, f"run-{k}.nc")))
                  for k, name in enumerate(confs)]
        cal = fit_calibration(model, rlayout, settings=settings,
                              runs=sample_runs(truths, layout, settings))
        del truths
        write_calibration(cal, path)
    cal = read_calibration(path)
    est = cal.apply(model, data, rlayout)
    sel = data.time >= float(cfg.drive.ramp_time)
    act = truth_in_band(truth, np.array(POINTS), data.time[sel], cal.settings.truth_band,
                        margin=0.25)[0]
    mean = float(truth_in_band(truth, np.asarray(model.table.contact_origin),
                               data.time[sel][::50], cal.settings.truth_band,
                               margin=0.25)[0].mean())
    print(f"# face-300, pretension-20%-off, steady window; the face's mean tension "
          f"{mean / 1e3:.1f} kN")
    print("| point | truth mean kN | truth std kN | estimate mean kN | error mean kN | "
          "error std kN | error RMS % | band kN |")
    print("|---|---|---|---|---|---|---|---|")
    for j, p in enumerate(POINTS):
        e = est.tension[sel, p] - act[:, j]
        print(f"| {p} | {act[:, j].mean() / 1e3:.1f} | {act[:, j].std() / 1e3:.1f} | "
              f"{est.tension[sel, p].mean() / 1e3:.1f} | {e.mean() / 1e3:.2f} | "
              f"{e.std() / 1e3:.2f} | {100 * np.sqrt(np.mean(e**2)) / mean:.2f} | "
              f"{est.tension_std[sel, p].mean() / 1e3:.2f} |")


if __name__ == "__main__":
    main()
