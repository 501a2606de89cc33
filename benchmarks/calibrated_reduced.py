"""The dimension-minimized observers (I0 = 2..9) with and without the calibrated correction,
on prototype truths the configuration does not describe (issue 12's reduced-observer rows).

The paper preset's 7 virtual-prototype runs (:func:`chaintension.observe.calibration.
virtual_runs`, ``q = 8`` equal-interval sensors, the default settings) are made once; for
each ``I0`` the observer model ``build_model(cfg, I0=I0)`` gets three estimators:

- ``kalman``: the Kalman observer of the lumped model alone (default noise);
- ``cal/interpolate``: the interpolation baseline at the lumped model's contact points
  plus the correction fitted on the virtual runs (``CalibrationSettings(base="interpolate")``);
- ``cal/kalman``: the Kalman observer's estimate plus the correction fitted on top of it
  (``base="kalman"``);
- with ``--bases ...,modal``: the paper's other dimension-minimized observer, the full
  model's modal Kalman observer keeping ``N' - 1`` flexible modes (``N'`` the lumped
  model's elements, as ``chaintension reproduce``'s ``modal`` rows), alone
  (``kalman-modal``) and with the correction on top (``cal/modal``: ``base="kalman",
  base_modes=N' - 1``), judged at every contact point of the full model.

The observer bases' corrections read the observer's posterior state too (its 64 leading
components, ``CalibrationSettings.base_state``; ``--base-state 0``: the readings' features
only, as before the state features).

The truths are ``prototype`` runs of the paper conveyor carrying 30 % less coal and at
20 % less pretension than configured (5 s, sensors with the configured 1 % noise, seed 1;
neither is a virtual run's conveyor). Each row is judged at every contact point of the full
model (146 on the paper conveyor): the lumped ``kalman`` observer's estimate carried there
on the steady slope (:func:`chaintension.observe.resolution.to_full_resolution`, as
``chaintension reproduce`` does), the corrections of a lumped base fitted at every link
(``CalibrationSettings.every_link``, the default; ``--own-points``: fitted at the lumped
model's points and carried on the steady slope, as before it). Each row: RMS over the
points and at the worst one (% of the mean tension) over the steady window (after the ramp), the
2-sigma coverage overall and its range over points, the interpolation baseline's RMS on the
same points, the skill and the issue's bars missed. An ``I0`` the model or an observer
refuses is printed with the reason.

``--plant multibody`` makes both the truths and the virtual runs with the rigid-link plant
instead of the point-mass ``prototype``. Errors are judged against the truth low-pass
filtered at 20 Hz (:mod:`chaintension.simulation.band`).

Run ``python benchmarks/calibrated_reduced.py [--I0 1,2,3,4,6,8,9] [--duration 5]
[--bases interpolate,kalman,modal] [--plant multibody] [--cache runs.pkl]`` (the 7
virtual runs and the 2 truths cost one calibration, about 2-8 minutes on 2 cores depending
on load; then about 10-30 s per I0).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import pickle
import time

import numpy as np

from chaintension import (
    build_model,
    estimate_from_data,
    layout_from_config,
    load_preset,
    simulate,
    synthesize,
)
from chaintension.errors import ChaintensionError
from chaintension.memory import avoid_hugepage_stalls
from chaintension.observe import CalibrationSettings, fit_calibration
from chaintension.observe.calibration_runs import virtual_runs
from chaintension.observe.pipeline import record_layout
from chaintension.observe.resolution import to_full_resolution
from chaintension.simulation.run import run_windows
from chaintension.study.evaluate import compare_to_baseline


def _with(cfg, section, **kw):
    return cfg.replace(**{section: dataclasses.replace(getattr(cfg, section), **kw)})


def _bars(c) -> str:
    e = c.estimate
    miss = []
    if e.rms_relative > 0.02:
        miss.append("rms>2%")
    if c.baseline_wins.size:
        miss.append(f"baseline-wins:{c.baseline_wins.size}")
    cp = e.coverage_points
    if cp is not None and (cp.min() < 0.90 or cp.max() > 0.99):
        miss.append("coverage")
    return ",".join(miss) or "ok"


def _runs_and_truths(cfg, layout, settings, args):
    """The virtual runs and the two truths (from ``args.cache`` when it holds them for
    the same plant, duration and layout)."""
    key = (args.plant, args.duration, tuple(int(p) for p in layout.points))
    if args.cache and os.path.exists(args.cache):
        with open(args.cache, "rb") as f:
            saved = pickle.load(f)
        if saved["key"] == key:
            print(f"# virtual runs and truths from {args.cache}", flush=True)
            return saved["runs"], saved["truths"]
    t0 = time.perf_counter()
    runs = virtual_runs(cfg, layout, settings, say=lambda m: print(f"# {m}", flush=True))
    print(f"# virtual runs: {time.perf_counter() - t0:.0f} s wall", flush=True)
    truths = {}
    for name, tcfg in (("coal-30%-off", _with(cfg, "load",
                                               coal_per_metre=0.7 * cfg.load.coal_per_metre)),
                       ("pretension-20%-off", _with(cfg, "conveyor",
                                                    pretension=0.8 * cfg.conveyor.pretension))):
        truth = simulate(build_model(tcfg), duration=args.duration, plant=args.plant,
                         solver="rk4", sample_rate=cfg.sensors.rate).to_xarray()
        truths[name] = (truth, synthesize(truth, layout, rng=np.random.default_rng(1)))
    if args.cache:
        with open(args.cache, "wb") as f:
            pickle.dump({"key": key, "runs": runs, "truths": truths}, f)
    return runs, truths


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--I0", default="1,2,3,4,6,8,9")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--q", type=int, default=8)
    ap.add_argument("--bases", default="interpolate,kalman",
                    help="comma-separated bases of the correction (cal/<base> rows)")
    ap.add_argument("--plant", default="prototype", choices=("prototype", "multibody"),
                    help="the plant of the truths and of the virtual runs")
    ap.add_argument("--base-state", type=int, default=CalibrationSettings.base_state,
                    help="with an observer base: state components among the features "
                         "(CalibrationSettings.base_state)")
    ap.add_argument("--own-points", action="store_true",
                    help="fit a lumped base's correction at the lumped model's points only "
                         "(every_link = false) and carry it on the steady slope")
    ap.add_argument("--cache", default=None,
                    help="a pickle file keeping the virtual runs and the truths (made if "
                         "missing; reused if its settings match)")
    args = ap.parse_args()
    avoid_hugepage_stalls()
    cfg = load_preset("paper")
    layout = layout_from_config(cfg, q=args.q)
    settings = CalibrationSettings(plant=args.plant, base_state=args.base_state,
                                   every_link=not args.own_points)
    print(f"# plant {args.plant}; base_state {args.base_state}; "
          f"every_link {settings.every_link}; "
          f"{time.strftime('%Y-%m-%d %H:%M')}", flush=True)
    runs, truths = _runs_and_truths(cfg, layout, settings, args)
    print("I0 | truth | estimator | RMS % | worst % | cover 2s (min-max over points) | "
          "baseline RMS % | skill | bars (rms<=2%, never worse than the baseline, 90-99 %)")
    for i0 in (int(x) for x in args.I0.split(",")):
        try:
            model = build_model(cfg, I0=i0)
            full = build_model(cfg)
            modes = model.n - 1
            t1 = time.perf_counter()
            cals = {b: fit_calibration(model, layout, runs=runs,
                                       settings=dataclasses.replace(settings, base=b))
                    for b in args.bases.split(",") if b != "modal"}
            modal = (fit_calibration(full, layout, runs=runs, settings=dataclasses.replace(
                settings, base="kalman", base_modes=modes))
                if "modal" in args.bases.split(",") else None)
            fit_s = time.perf_counter() - t1
        except ChaintensionError as exc:
            print(f"{i0} | - | - | refused: {exc}", flush=True)
            continue
        for tname, (truth, data) in truths.items():
            lay = record_layout(model, data)
            base_full = estimate_from_data(full, data, method="interpolate").to_xarray()
            ests = {"kalman": estimate_from_data(model, data).to_xarray()}
            for b, cal in cals.items():
                ests[f"cal/{b}"] = cal.apply(model, data, lay).to_xarray()
            rows = [(label, to_full_resolution(est, full), base_full)
                    for label, est in ests.items()]
            if modal is not None:
                lay_full = record_layout(full, data)
                rows += [("kalman-modal", estimate_from_data(full, data, modes=modes)
                          .to_xarray(), base_full),
                         ("cal/modal", modal.apply(full, data, lay_full).to_xarray(),
                          base_full)]
            for label, est, ref in rows:
                c = compare_to_baseline(est, ref, truth, window=run_windows(est)["steady"])
                e, cp = c.estimate, c.estimate.coverage_points
                print(f"{i0} | {tname} | {label} | {100 * e.rms_relative:.2f} | "
                      f"{100 * e.max_rms_relative:.2f} | {e.coverage_2sigma:.3f} "
                      f"({cp.min():.3f}-{cp.max():.3f}) | {100 * c.baseline.rms_relative:.2f} | "
                      f"{c.skill:.3f} | {_bars(c)}", flush=True)
        print(f"# I0 = {i0}: the lumped model has {model.table.n} contact points ({modes} "
              f"modes for the modal rows); every row judged at {full.table.n}; the fits "
              f"{fit_s:.0f} s wall", flush=True)


if __name__ == "__main__":
    main()
