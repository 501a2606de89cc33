"""Cache what a band experiment of the calibrated estimator needs (issue 12's coverage bar).

A calibration costs minutes (a ``multibody`` one 8-10 min on the shared machine); a band
rule (how the 1 sigma at each contact point is made from the virtual runs) costs seconds
once the runs' features and targets and the records' are at hand. This script fits each
calibration of :mod:`benchmarks.prototype_variants`'s cases once and stores, under
``--cache`` (default ``out/covcache``):

- ``cal-<observer case>-<plant>.npz``: for each virtual run its features ``phi``
  ``(S_k, f)`` and targets ``T_true(band) - T_baseline`` ``(S_k, n)``, the run names; and
  ``cal-...nc``, the fitted :class:`~chaintension.observe.calibration.Calibration`
  (:func:`~chaintension.observe.calibration_file.write_calibration`).
- ``case-<case>-<truth plant>-<plant>.npz``: for each record seed (``--seeds``, the table's
  is 1) the record's features over the steady window ``(T, f)``, the target ``T_true(band)
  - T_baseline`` there ``(T, n)`` (judged as :func:`chaintension.study.evaluate.rms_error`
  judges: the truth filtered over the window and a margin), the held-out-sensor check's
  ratio on the record, and the steady window.

Then ``coverage_bands.py`` tries band rules on them. Run
``python benchmarks/coverage_cache.py --truth-plant multibody --calibration-plant multibody
--cases paper,coal-30%-off,...`` (cases already cached are skipped).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from prototype_variants import _cases  # run from benchmarks/

from chaintension import build_model, layout_from_config, load_preset, simulate, synthesize
from chaintension.memory import avoid_hugepage_stalls
from chaintension.observe import CalibrationSettings, fit_calibration
from chaintension.observe.calibration_base import base_estimate
from chaintension.observe.calibration_features import (
    calibration_features,
    phase_spec,
    sensor_profile,
)
from chaintension.observe.calibration_file import read_calibration, write_calibration
from chaintension.observe.calibration_runs import virtual_runs
from chaintension.observe.pipeline import record_layout
from chaintension.simulation.band import truth_in_band


def _observer_name(cases, name):
    """The case whose truth is the observer configuration of ``name`` (the calibration's
    key)."""
    obs = cases[name][1]
    for other, (truth, o) in cases.items():
        if truth is obs or (truth == obs and o == obs):
            return other
    return name


def _calibration(cache, key, model, layout, settings):
    """The calibration of ``key``, fitted (and cached with its runs' arrays) if new."""
    nc = os.path.join(cache, f"cal-{key}.nc")
    if os.path.exists(nc):
        return read_calibration(nc)
    t0 = time.perf_counter()
    runs = virtual_runs(model.config, layout, settings,
                        say=lambda s: print(f"#   {s}", flush=True))
    cal = fit_calibration(model, layout, settings=settings, runs=runs)
    pts = np.asarray(model.table.contact_origin, dtype=int)
    profile = sensor_profile(model, layout.points)
    phase = phase_spec(model, settings)
    arrays = {}
    for k, (_, truth, data) in enumerate(runs):
        base = base_estimate(model, data, layout, settings.base)
        arrays[f"phi{k}"] = calibration_features(data, profile, phase=phase)
        arrays[f"r{k}"] = (truth_in_band(truth, pts, data.time, settings.truth_band)[0]
                           - base.tension)
    np.savez(os.path.join(cache, f"cal-{key}.npz"), names=np.array([n for n, _, _ in runs]),
             contact_point=pts, sigma=cal.sigma, sigma_fit=cal.sigma_fit, **arrays)
    write_calibration(cal, nc)
    print(f"# calibration {key}: {time.perf_counter() - t0:.0f} s wall", flush=True)
    return cal


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", required=True)
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--q", type=int, default=8)
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--spread", type=float, default=0.25,
                    help="the design's spread (files named -s<spread> unless 0.25)")
    ap.add_argument("--truth-plant", default="multibody")
    ap.add_argument("--calibration-plant", default="multibody")
    ap.add_argument("--cache", default="out/covcache")
    ap.add_argument("--calibration-duration", type=float, default=None,
                    help="the virtual runs' length, s (default: the ramp plus 4 s)")
    args = ap.parse_args()
    os.makedirs(args.cache, exist_ok=True)
    avoid_hugepage_stalls()
    cases = _cases(load_preset("paper"))
    settings = CalibrationSettings(plant=args.calibration_plant,
                                   duration=args.calibration_duration, spread=args.spread)
    tag = "" if args.spread == 0.25 else f"-s{args.spread:g}"
    for name in args.cases.split(","):
        out = os.path.join(args.cache,
                           f"case-{name}-{args.truth_plant}-{args.calibration_plant}{tag}.npz")
        if os.path.exists(out):
            continue
        truth_cfg, obs_cfg = cases[name]
        model = build_model(obs_cfg)
        layout = layout_from_config(obs_cfg, q=args.q)
        key = f"{_observer_name(cases, name)}-{args.calibration_plant}{tag}"
        t0 = time.perf_counter()
        truth = simulate(build_model(truth_cfg), duration=args.duration,
                         plant=args.truth_plant, solver="rk4",
                         sample_rate=truth_cfg.sensors.rate).to_xarray()
        print(f"# truth {name}: {time.perf_counter() - t0:.0f} s wall", flush=True)
        first = synthesize(truth, layout, rng=np.random.default_rng(1))
        rlayout = record_layout(model, first)
        cal = _calibration(args.cache, key, model, rlayout, settings)
        pts = np.asarray(model.table.contact_origin, dtype=int)
        profile = sensor_profile(model, rlayout.points)
        phase = phase_spec(model, cal.settings)
        arrays = {}
        for s in [int(v) for v in args.seeds.split(",")]:
            data = synthesize(truth, layout, rng=np.random.default_rng(s))
            t = data.time
            win = (max(float(obs_cfg.drive.ramp_time), float(t[0])), float(t[-1]))
            sel = (t >= win[0]) & (t <= win[1])
            base = base_estimate(model, data, rlayout, cal.settings.base)
            phi = calibration_features(data, profile, phase=phase)
            margin = max(0.25, 5.0 / cal.settings.truth_band)
            act = truth_in_band(truth, pts, t[sel], cal.settings.truth_band,
                                margin=margin)[0]
            arrays[f"phi{s}"] = phi[sel]
            arrays[f"r{s}"] = act - base.tension[sel]
            arrays[f"ratio{s}"] = np.float64(cal.check_ratio(model, data))
            arrays["window"] = np.array(win)
            arrays["mean_tension"] = np.float64(act.mean())
            arrays[f"base_rms{s}"] = np.float64(np.sqrt(np.mean((act - base.tension[sel])
                                                                ** 2)))
        np.savez(out, contact_point=pts, seeds=np.array(args.seeds.split(","), dtype=int),
                 calibration=key, **arrays)
        print(f"# case {name} cached: {time.perf_counter() - t0:.0f} s wall", flush=True)


if __name__ == "__main__":
    main()
