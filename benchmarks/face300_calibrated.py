"""The calibrated estimator on a whole 300 m face (face-300 preset), against the Kalman
observer and the interpolation baseline, on prototype truths the configuration does not
describe.

face-300 (3950 contact points, 16 equal-interval tension sensors at 1 kHz, a 5 s drive
ramp): the default calibration's 7 virtual runs (``CalibrationSettings(plant=...)``: the
configured conveyor and coal, pretension and speed at 0.75 and 1.25 x, each the ramp plus
4 s) and two truths of the same length, 30 % less coal and 20 % less pretension than
configured (sensors with the configured noise, seed 1). Each row is judged at every
contact point against the truth low-pass filtered at 20 Hz, in the steady window (after
the ramp) and in the start-up (from 1 s to the ramp's end): RMS and worst point (% of the
mean tension), the 2-sigma coverage and its range over the points. ``stream`` is the
calibrated estimator over 20 ms blocks (the live service's,
:class:`chaintension.observe.calibration_stream.CalibratedStream`).

The simulations are long (the prototype plant: about 18 s of wall per simulated second on
this face, so about 3 minutes a run): ``--stage truths`` and ``--stage runs`` make them
into ``--cache`` (netCDF, one file a run; run the two stages in two processes to use two
cores, and a second ``--stage runs --reverse`` when the truths are done), ``--stage
eval`` (the default) fits and judges from the cache.

Run ``python benchmarks/face300_calibrated.py --stage truths --cache DIR &
python benchmarks/face300_calibrated.py --stage runs --cache DIR; python
benchmarks/face300_calibrated.py --cache DIR``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numpy as np
import xarray as xr

from chaintension import build_model, layout_from_config, load_preset, simulate, synthesize
from chaintension.memory import avoid_hugepage_stalls
from chaintension.observe import CalibrationSettings, estimate_from_data, fit_calibration
from chaintension.observe.calibration_runs import (
    TRUTH_VARIABLES,
    calibration_configs,
    check_run,
    sample_runs,
)
from chaintension.observe.calibration_stream import CalibratedStream
from chaintension.observe.pipeline import record_layout
from chaintension.study.evaluate import rms_error


def _with(cfg, section, **kw):
    return cfg.replace(**{section: dataclasses.replace(getattr(cfg, section), **kw)})


def _truth_configs(cfg):
    return {"coal-30%-off": _with(cfg, "load", coal_per_metre=0.7 * cfg.load.coal_per_metre),
            "pretension-20%-off": _with(cfg, "conveyor",
                                        pretension=0.8 * cfg.conveyor.pretension)}


def _simulated(path, cfg, duration, plant, say):
    """The truth of ``cfg`` from ``path``, simulated and written there first if absent."""
    if not os.path.exists(path):
        t0 = time.perf_counter()
        truth = simulate(build_model(cfg), duration=duration, plant=plant, solver="rk4",
                         sample_rate=cfg.sensors.rate).to_xarray()
        truth.to_netcdf(path + ".partial")
        os.replace(path + ".partial", path)
        say(f"{os.path.basename(path)}: {time.perf_counter() - t0:.0f} s wall")
    with xr.open_dataset(path) as ds:  # what a calibration and its judge read of a truth
        return ds[list(TRUTH_VARIABLES)].load()


def _sprocket_points(model):
    """Each kind of element (strands, wraps) with its first and last index."""
    kinds = np.asarray(model.table.kind)
    out = []
    for k in np.unique(kinds):
        idx = np.flatnonzero(kinds == k)
        out.append(f"{k}: {idx.min()}-{idx.max()}")
    return "; ".join(out)


def _row(label, res, truth, window):
    e = rms_error(res if isinstance(res, xr.Dataset) else res.to_xarray(), truth,
                  window=window)
    cp = e.coverage_points
    worst = int(e.contact_point[np.argmax(e.rms)])
    return (f"| {label} | {window[0]:.1f}-{window[1]:.1f} | {100 * e.rms_relative:.3f} | "
            f"{100 * e.max_rms / e.mean_tension:.3f} (point {worst}) | "
            f"{e.coverage_2sigma:.3f} ({cp.min():.3f} point "
            f"{int(e.contact_point[np.argmin(cp)])} - {cp.max():.3f}) |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stage", default="eval", choices=("truths", "runs", "eval"))
    ap.add_argument("--cache", required=True)
    ap.add_argument("--plant", default="prototype", choices=("prototype", "multibody"))
    ap.add_argument("--q", type=int, default=16)
    ap.add_argument("--reverse", action="store_true",
                    help="--stage runs: the runs in reverse order (a second process)")
    args = ap.parse_args()
    avoid_hugepage_stalls()
    os.makedirs(args.cache, exist_ok=True)

    def say(line):
        print(f"# {line}", flush=True)

    cfg = load_preset("face-300")
    settings = CalibrationSettings(plant=args.plant)
    duration = float(cfg.drive.ramp_time) + 4.0
    tcfgs = _truth_configs(cfg)
    if args.stage == "truths":
        for name, tcfg in tcfgs.items():
            _simulated(os.path.join(args.cache, f"truth-{name}.nc"), tcfg, duration,
                       args.plant, say)
        return
    confs = list(calibration_configs(cfg, settings.spread, settings.vary).items())
    paths = [os.path.join(args.cache, f"run-{k}.nc") for k in range(len(confs))]
    if args.stage == "runs":
        order = list(zip(confs, paths, strict=True))
        for (name, c), path in (order[::-1] if args.reverse else order):
            say(f"virtual run {name}")
            _simulated(path, c, duration, args.plant, say)
        return
    model = build_model(cfg)
    layout = layout_from_config(cfg, q=args.q)
    truths = [(name, _simulated(p, c, duration, args.plant, say))
              for (name, c), p in zip(confs, paths, strict=True)]
    for (name, c), (_, truth) in zip(confs, truths, strict=True):
        check_run(name, truth, c, args.plant)
    runs = sample_runs(truths, layout, settings)
    del truths
    ramp = float(cfg.drive.ramp_time)
    print(f"# face-300, {model.n} contact points, q = {args.q}, {args.plant} plant; the "
          f"sensors at {list(layout.points)}; the sprockets' contact points "
          f"{_sprocket_points(model)}")
    print("| truth: estimate | window, s | RMS % | worst point % | 2-sigma coverage "
          "(min-max over points) |")
    print("|---|---|---|---|---|")
    cal = None
    for name, tcfg in tcfgs.items():
        truth = _simulated(os.path.join(args.cache, f"truth-{name}.nc"), tcfg, duration,
                           args.plant, say)
        data = synthesize(truth, layout, rng=np.random.default_rng(1))
        rlayout = record_layout(model, data)
        if cal is None:
            t0 = time.perf_counter()
            cal = fit_calibration(model, rlayout, settings=settings, runs=runs)
            say(f"calibration fitted in {time.perf_counter() - t0:.0f} s wall")
        end = float(data.time[-1])
        t0 = time.perf_counter()
        est = cal.apply(model, data, rlayout)
        say(f"{name}: calibrated estimate {time.perf_counter() - t0:.1f} s wall "
            f"({end / (time.perf_counter() - t0):.1f}x real time), flagged "
            f"{est.attrs['calibration_flagged']}")
        base = estimate_from_data(model, data, method="interpolate")
        kal = estimate_from_data(model, data)
        stream = CalibratedStream(cal, model, rlayout)
        outs = []
        t0 = time.perf_counter()
        for a in range(0, data.time.size, 20):
            outs.append(stream.step(data.rows(a, a + 20)))
        wall = time.perf_counter() - t0
        live = dataclasses.replace(est, tension=np.vstack([o.tension for o in outs]),
                                   tension_std=np.vstack([o.tension_std for o in outs]))
        say(f"{name}: stream {wall:.1f} s wall ({end / wall:.1f}x real time)")
        for window in ((1.0, ramp), (ramp, end)):
            for label, res in (("Kalman", kal), ("interpolation", base), ("calibrated", est),
                               ("stream", live)):
                print(_row(f"{name}: {label}", res, truth, window), flush=True)


if __name__ == "__main__":
    main()
