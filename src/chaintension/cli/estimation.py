"""Estimate every link's tension, judge it, and ask what the sensors can see.

``estimate``, ``calibrate``, ``evaluate``, ``observability``.
"""

from __future__ import annotations

import argparse
import json
import sys

from ..errors import ChaintensionError
from ..io.ncappend import COMPRESSIONS, DEFAULT_COMPRESSION
from ..observe.baseline import BASELINES
from ..observe.calibration_runs import BANDS
from ..observe.design import OBSERVERS
from ..simulation.band import TRUTH_BAND
from ..simulation.plants import PLANTS
from ._common import (
    add_source,
    conveyor_config,
    int_list,
    non_negative_float,
    nonnegative_int,
    positive_float,
    positive_int,
    save_figure,
    window,
)

__all__ = ["add_parsers"]


def _observer_model(args: argparse.Namespace):
    from ..model.chain import build_model

    cfg = conveyor_config(args)
    return cfg, build_model(cfg, I0=args.I0)


def _cmd_estimate(args: argparse.Namespace) -> int:
    from ..io.output import AtomicOutput, check_output

    if args.tuning_plot is not None and not args.tune_noise:
        raise ChaintensionError("--tuning-plot needs --tune-noise")
    if args.calibrate_band and args.observer in BASELINES:
        raise ChaintensionError(f"--calibrate-band calibrates an observer's band: not the "
                                f"{args.observer} estimator's (drop it, or use --observer "
                                "kalman)")
    if args.observer != "calibrated" and (args.calibration is not None
                                          or args.calibration_plant is not None):
        raise ChaintensionError("--calibration and --calibration-plant need --observer "
                                "calibrated")
    if args.calibration is not None and args.calibration_plant is not None:
        raise ChaintensionError("give either --calibration FILE (its plant is in the file) "
                                "or --calibration-plant, not both")
    inputs = [args.data, args.config, args.calibration]
    if args.tuning_plot is not None:
        check_output(args.tuning_plot, inputs=[*inputs, args.out], what="--tuning-plot",
                     probe=True)
    # checked, locked and moved aside before the work; renamed into place at the end
    with AtomicOutput(args.out, inputs=inputs, what="--out") as out:
        wrote, faults = _estimate_into(args, out)
    print(wrote)
    if faults:
        print(f"flagged sensor faults: {', '.join(faults)}", file=sys.stderr)
    return 0


def _estimate_into(args: argparse.Namespace, out) -> tuple[str, list[str]]:
    """Estimate into ``out.partial``; the lines to print once the file is in place."""
    from ..io.ncappend import nc_encoding
    from ..io.sensor_table import read_sensor_table
    from ..observe import streaming as estimate_stream
    from ..observe.estimator import estimate
    from ..observe.pipeline import checked_record, design_for_data

    cfg, model = _observer_model(args)
    data = read_sensor_table(args.data, n_contacts=cfg.n_elements)
    data = checked_record(model, data,
                          reading_check="warn" if args.no_reading_check else "strict")
    if args.observer in BASELINES:
        return _baseline_estimate(args, cfg, model, data, out)
    noise = None
    given = {k: v for k, v in (("force", args.force_noise),
                               ("pretension", args.pretension_noise),
                               ("strand", args.strand_noise)) if v is not None}
    if given:
        from ..observe import ObserverNoise

        noise = ObserverNoise(**given)
    design, tn = design_for_data(
        model, data, sensors=cfg.sensors, method=args.observer, noise=noise,
        modes="auto" if args.modes is None else (args.modes or None),
        tune_noise=args.tune_noise,
        say=None if args.quiet else (lambda m: print(m, file=sys.stderr)))
    if design.name != args.observer:
        print(f"rows are absent from the record (gaps in time): used the time-varying "
              f"Kalman filter ({design.name})", file=sys.stderr)
    if tn is not None:
        edge = f" (the grid's {tn.bounded} end: NIS does not cross 1)" if tn.bounded else ""
        print(f"tuned process noise: force {tn.noise.force:.3g} N/sqrt(Hz) per element{edge}, "
              f"mean NIS {tn.nis_tuned:.3g}")
        if args.tuning_plot is not None:
            save_figure("tuning", args.tuning_plot, tn)
    full = None
    if model.table.I0 != 1:  # every link, interpolated on the full model's steady slope
        from ..model.chain import build_model

        full = build_model(cfg)
    n_out = cfg.n_elements
    size = estimate_stream.in_memory_bytes(design, data.time.size, n_out)
    how = ""
    band = None
    if args.calibrate_band:
        from ..observe.band_regimes import fit_regime_band

        band = fit_regime_band(design, say=lambda m: print(m, file=sys.stderr))
    if size > estimate_stream.STREAM_ABOVE_BYTES:
        how = f" (block by block: {size / 1e9:.1f} GB would not be kept in memory)"
        res = estimate_stream.estimate_to_file(design, data, out, full=full,
                                               progress=not args.quiet,
                                               compression=args.compression, band=band)
        if band is not None:
            how = how[:-1] + "; the band calibrated per regime, block by block)"
        samples, run_s, rt, fault = res.samples, res.run_s, res.realtime_factor, \
            res.sensor_fault
    else:
        from ..observe.resolution import to_full_resolution

        res = estimate(design, data, progress=not args.quiet)
        _check_estimate(res.tension, cfg)
        if band is None:
            ds = res.to_xarray()
        else:
            ds = band.calibrated_dataset(res)
            brk = int(ds["band_regime"].sum())
            wide = ds.attrs["band_record_widening_max"]
            how = (f" (band calibrated per regime: {brk} samples in break-away, "
                   f"{res.time.size - brk} running; the record's innovations widen it up to "
                   f"{wide[0]:.3g}x in the break-away and {wide[1]:.3g}x running)")
        if full is not None:
            ds = to_full_resolution(ds, full)
        ds.to_netcdf(out.partial, engine="netcdf4",
                     encoding=nc_encoding(ds, compression=args.compression))
        samples, run_s, rt, fault = res.time.size, res.run_s, res.realtime_factor, \
            res.sensor_fault
    faults = [n for n, f in zip(design.system.names, fault, strict=True) if f]
    wrote = (f"wrote {args.out}: {samples} samples x {n_out} contact points{how}, observer "
             f"{design.name} ({design.system.kind}, {design.system.n_states} states, "
             f"I0 = {args.I0}); design {design.design_s:.2f} s, estimation {run_s:.2f} s = "
             f"{rt:.3g}x real time")
    return wrote, faults


def _check_estimate(tension, cfg) -> None:
    """Say so when an estimate leaves what the chain can carry (it should not, once the
    readings are checked; if it does, the readings or the configuration are wrong)."""
    import warnings

    import numpy as np

    from ..errors import DataWarning

    peak = float(np.nanmax(np.abs(tension))) if np.size(tension) else 0.0
    if not np.isfinite(peak) or peak > cfg.chain.breaking_force:
        warnings.warn(f"the estimate reaches {peak:.4g} N, beyond the breaking force "
                      f"{cfg.chain.breaking_force:.4g} N: the readings do not fit this "
                      "conveyor's model", DataWarning, stacklevel=2)


def _baseline_estimate(args: argparse.Namespace, cfg, model, data, out) -> tuple[str, list]:
    """A baseline estimate into ``out.partial``; the lines to print once it is in place."""
    from ..io.ncappend import nc_encoding
    from ..model.chain import build_model
    from ..observe import streaming as estimate_stream
    from ..observe.pipeline import estimate_from_data
    from ..observe.resolution import to_full_resolution

    if (args.tune_noise or args.modes is not None
            or any(v is not None for v in (args.force_noise, args.pretension_noise,
                                           args.strand_noise))):
        raise ChaintensionError(f"--observer {args.observer} has no process noise or modes: "
                                "drop --tune-noise, the --*-noise options and --modes")
    size = 16 * data.time.size * cfg.n_elements  # tension and its 1-sigma, float64
    if size > estimate_stream.STREAM_ABOVE_BYTES:
        raise ChaintensionError(f"--observer {args.observer} keeps the whole estimate in "
                                f"memory ({size / 1e9:.1f} GB here): give it a shorter "
                                "stretch of the record")
    say = None if args.quiet else (lambda m: print(m, file=sys.stderr))
    if args.observer == "calibrated":
        res = _calibrated(args, cfg, model, data, say)
    else:
        res = estimate_from_data(model, data, sensors=cfg.sensors, method=args.observer,
                                 reading_check="off",  # checked by _estimate_into
                                 say=say)
    ds = res.to_xarray()
    if model.table.I0 != 1:
        ds = to_full_resolution(ds, build_model(cfg))
    ds.to_netcdf(out.partial, engine="netcdf4",
                 encoding=nc_encoding(ds, compression=args.compression))
    wrote = (f"wrote {args.out}: {res.time.size} samples x {cfg.n_elements} contact points, "
             f"baseline {args.observer} (no model states, I0 = {args.I0}); estimation "
             f"{res.run_s:.2f} s = {res.realtime_factor:.3g}x real time")
    if res.attrs.get("calibration_plant"):
        a = res.attrs
        ratio = a.get("calibration_check_ratio")
        wrote += (f"; calibrated on {a['calibration_plant']} runs, band "
                  f"x{a['calibration_band_factor']:.3g}"
                  + (f" (held-out-sensor check {ratio:.3g} of the virtual runs')"
                     if ratio is not None else ""))
    return wrote, []


def _calibrated(args: argparse.Namespace, cfg, model, data, say):
    """The calibrated estimate: with the calibration of ``--calibration``, or fitted here."""
    from ..observe.calibration import calibrated_estimate
    from ..observe.calibration_file import read_calibration
    from ..observe.calibration_runs import CalibrationSettings
    from ..observe.pipeline import record_layout

    layout = record_layout(model, data, sensors=cfg.sensors)
    if args.calibration is not None:
        return calibrated_estimate(model, data, layout,
                                   calibration=read_calibration(args.calibration))
    settings = CalibrationSettings(plant=args.calibration_plant or "prototype")
    if say is not None:
        say(_calibration_plan(cfg, settings))
    return calibrated_estimate(model, data, layout, settings=settings, say=say)


def _calibration_plan(cfg, settings) -> str:
    """The line said before a calibration's virtual runs."""
    from ..observe.calibration_runs import calibration_configs

    n = len(calibration_configs(cfg, settings.spread, settings.vary))
    dur = settings.duration or float(cfg.drive.ramp_time) + 4.0
    return (f"calibrating on {n} virtual {settings.plant} runs of {dur:g} s each "
            "(each a minute or more on the paper preset)")


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from ..config import config_to_toml
    from ..io.layout import layout_from_config
    from ..io.output import AtomicOutput
    from ..io.sensor_table import read_sensor_table
    from ..observe.calibration import fit_calibration
    from ..observe.calibration_file import write_calibration
    from ..observe.calibration_runs import CalibrationSettings
    from ..observe.pipeline import record_layout

    cfg, model = _observer_model(args)
    settings = CalibrationSettings(plant=args.plant, spread=args.spread,
                                   duration=args.duration, band=args.band,
                                   check=not args.no_check, base=args.base,
                                   base_modes=args.modes, base_state=args.base_state,
                                   phase_harmonics=args.phase_harmonics,
                                   truth_band=args.truth_band or None,
                                   vary=tuple(v.strip() for v in args.vary.split(",")
                                              if v.strip()))
    if args.data is not None:
        if args.rate is not None:
            raise ChaintensionError("--rate comes from the record with --data: drop one")
        data = read_sensor_table(args.data, n_contacts=cfg.n_elements)
        layout = record_layout(model, data, sensors=cfg.sensors)
    else:
        layout = layout_from_config(cfg, q=args.q, points=args.points, rate=args.rate)
    say = None if args.quiet else (lambda m: print(m, file=sys.stderr))
    with AtomicOutput(args.out, inputs=[args.config, args.data], what="--out") as out:
        if say is not None:
            say(_calibration_plan(cfg, settings))
        cal = fit_calibration(model, layout, settings=settings, say=say)
        write_calibration(cal, out.partial, config_toml=config_to_toml(cfg))
    print(f"wrote {args.out}: calibration of {cfg.name} (I0 = {args.I0}) for tension sensors "
          f"at {', '.join(str(p) for p in cal.points)}, {cal.rate:g} Hz; {len(cal.runs)} "
          f"virtual {settings.plant} runs, {cal.fit_s:.1f} s; band ({settings.band}) "
          f"{float(cal.sigma.min()) / 1e3:.3g}-{float(cal.sigma.max()) / 1e3:.3g} kN")
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from ..simulation.run import read_result
    from ..study.evaluate import baseline_estimate, compare_to_baseline, rms_error, run_windows

    est, truth = read_result(args.estimate), read_result(args.truth)
    base = None
    if args.baseline is not None:
        base = read_result(args.baseline)
    elif args.data is not None:
        from ..io.sensor_table import read_sensor_table

        data = read_sensor_table(args.data, n_contacts=truth.sizes["contact_point"])
        base = baseline_estimate(est, data)
    if args.window is not None:
        windows = {"window": tuple(args.window)}
    else:
        windows = run_windows(est)
        if not windows:
            raise ChaintensionError(f"{args.estimate} is too short for a steady window: "
                                    "give --window START,END")
    rows = {}
    for label, win in windows.items():
        band = args.truth_band or None
        d = rms_error(est, truth, window=win, band=band).as_dict()
        d["window_s"] = list(win)
        if base is not None:
            d.update(compare_to_baseline(est, base, truth, window=win, band=band).as_dict())
        rows[label] = d
    if args.json:
        print(json.dumps(rows["window"] if args.window is not None else rows))
        return 0
    for label, d in rows.items():
        a, b = d["window_s"]
        name = "" if label == "window" else f"{label}: "
        judged = (f"the truth low-pass filtered at {d['truth_band_Hz']:g} Hz"
                  if d["truth_band_Hz"] is not None else "the raw truth")
        print(f"{name}window {a:g}-{b:g} s, {est.sizes['contact_point']} contact points, "
              f"mean actual tension {d['mean_tension_N'] / 1e3:.2f} kN; judged against "
              f"{judged}")
        print(f"  RMS error overall {d['rms_N']:.1f} N ({100 * d['rms_relative']:.3f} %), "
              f"worst point {d['max_rms_point']}: {d['max_rms_N']:.1f} N "
              f"({100 * d['max_rms_relative']:.3f} %), max |error| {d['max_error_N']:.1f} N, "
              f"within 2 sigma {100 * d['coverage_2sigma']:.1f} %"
              + (f" (least at point {d['coverage_2sigma_min_point']}: "
                 f"{100 * d['coverage_2sigma_min']:.1f} %)" if "coverage_2sigma_min" in d
                 else ""))
        if "above_band_peak_N" in d:
            raw = d["coverage_2sigma_raw"]
            print(f"  above {d['truth_band_Hz']:g} Hz the truth peaks at "
                  f"{d['above_band_peak_N'] / 1e3:.2f} kN (point {d['above_band_peak_point']})"
                  + ("" if raw != raw else
                     f"; the raw truth within 2 sigma {100 * raw:.1f} %"))
        if base is not None:
            print(f"  baseline (interpolation) RMS {d['baseline_rms_N']:.1f} N "
                  f"({100 * d['baseline_rms_relative']:.3f} %), skill 1 - RMS/RMS_baseline "
                  f"{d['skill']:.3f}; the baseline is better at {d['baseline_wins']} of "
                  f"{est.sizes['contact_point']} contact points")
    return 0


def _cmd_observability(args: argparse.Namespace) -> int:
    from ..io.layout import equal_interval_layout, layout_from_config
    from ..observe.pbh import observability, q_min

    cfg, model = _observer_model(args)
    if args.points is None and args.q is None:
        base = layout_from_config(cfg)
        if model.table.I0 != 1 or not set(base.points) <= set(model.table.contact_origin):
            args.q = base.q
    if args.points is None and args.q is not None:
        layout = equal_interval_layout(model, args.q, cfg.sensors)
    else:
        layout = layout_from_config(cfg, points=args.points)
    def say(msg: str) -> None:
        print(msg, file=sys.stderr)

    rep = observability(model, layout, say=say)
    qm = q_min(model, layout, q_max=args.q_max, say=say)
    if args.json:
        print(json.dumps({"observable": rep.observable, "n_states": rep.n_states,
                          "points": list(rep.points), "condition": rep.condition,
                          "min_mu": float(rep.mu.min()),
                          "weakest": [{"frequency_Hz": f, "relative_mu": m}
                                      for f, m in rep.weakest],
                          "q_min": qm}))
        return 0
    print(f"{cfg.name}, I0 = {args.I0}: {rep.n_states} states, tension sensors at "
          f"{', '.join(str(p) for p in rep.points)} + both sprocket encoders")
    print(f"observable: {'yes' if rep.observable else 'NO'}; modal observability spread "
          f"(max/min) {rep.condition:.3g}")
    print("weakest modes (frequency Hz, observability relative to the best):")
    for f, m in rep.weakest:
        print(f"  {f:12.3f}  {m:.3e}")
    print(f"q_min (fewest equal-interval tension sensors): "
          f"{qm if qm is not None else f'none up to {args.q_max}'}")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add this group's sub-commands to the ``chaintension`` parser."""
    p = sub.add_parser("estimate", help="estimate every link's tension from sensor data")
    add_source(p)
    p.add_argument("--data", required=True, help="sensor table (.csv or .parquet)")
    p.add_argument("--out", required=True, help="output netCDF")
    p.add_argument("--observer", choices=[*OBSERVERS, *BASELINES], default="kalman",
                   help="an observer, or the model-free baseline 'interpolate' (the steady "
                        "profile plus interpolation between sensors), or 'calibrated' (that "
                        "plus a model-error correction fitted first on 7 virtual-prototype "
                        "runs of the configuration: minutes)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--force-noise", type=positive_float, default=None, metavar="F",
                   help="process force noise, N/sqrt(Hz) per element (default 20)")
    g.add_argument("--tune-noise", action="store_true",
                   help="fit the force noise to the record first (innovations consistent: "
                        "mean NIS 1); about 10 observer designs")
    p.add_argument("--pretension-noise", type=non_negative_float, default=None, metavar="P",
                   help="random walk of the pretension (a uniform tension change of the "
                        "whole loop), N/sqrt(s) (default 200)")
    p.add_argument("--strand-noise", type=non_negative_float, default=None, metavar="S",
                   help="random walk of a uniform tension change along each strand, "
                        "N/sqrt(s), nodal observers (default 0; against the multibody "
                        "prototype --pretension-noise 2e4 --strand-noise 1e5 halves the "
                        "error, see docs/MODEL.md)")
    p.add_argument("--tuning-plot", default=None, metavar="PNG",
                   help="with --tune-noise: the NIS against the force noise (PNG)")
    p.add_argument("--I0", type=positive_int, default=1,
                   help="observer model lumps I0 links per element")
    p.add_argument("--modes", type=int, default=None,
                   help="large-scale modal observer keeping this many modes (0: the nodal "
                        "observer; default: nodal up to 1000 states, modal beyond)")
    p.add_argument("--calibration", default=None, metavar="FILE",
                   help="with --observer calibrated: a calibration written by `chaintension "
                        "calibrate` for this conveyor and sensor layout (default: fit one "
                        "first)")
    p.add_argument("--calibration-plant", choices=list(PLANTS), default=None,
                   help="with --observer calibrated and no --calibration: the plant of the "
                        "virtual runs (default prototype)")
    p.add_argument("--calibrate-band", action="store_true",
                   help="calibrate the 1 sigma per regime (break-away, running) on a virtual "
                        "run of the configured conveyor (lumped plant, the record's sensors; "
                        "its cost is printed); the file's band_* attributes give the factors")
    p.add_argument("--compression", choices=list(COMPRESSIONS), default=DEFAULT_COMPRESSION,
                   help="lossless storage filter of the estimate (see simulate --help)")
    p.add_argument("--no-reading-check", action="store_true",
                   help="estimate even when readings do not fit the configured conveyor "
                        "(units, another conveyor): warn instead of refusing; readings "
                        "beyond physics are still treated as missing")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(handler=_cmd_estimate)

    p = sub.add_parser("calibrate", help="fit the calibrated estimator's model-error "
                                         "correction on virtual runs and write it to a file")
    add_source(p)
    p.add_argument("--out", required=True, help="output netCDF (the calibration)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--q", type=positive_int, default=None,
                   help="that many equal-interval tension sensors (default: config)")
    g.add_argument("--points", type=int_list, default=None, help="contact points, e.g. 0,18")
    g.add_argument("--data", default=None,
                   help="take the sensors and the rate from this sensor table")
    p.add_argument("--rate", type=positive_float, default=None,
                   help="sample rate, Hz (default: config)")
    p.add_argument("--I0", type=positive_int, default=1,
                   help="for the observer model that lumps I0 links per element")
    p.add_argument("--plant", choices=list(PLANTS), default="prototype",
                   help="the plant of the virtual runs")
    p.add_argument("--spread", type=positive_float, default=0.25,
                   help="coal, pretension and speed at 1 -/+ SPREAD times the configured")
    p.add_argument("--duration", type=positive_float, default=None,
                   help="length of each virtual run, s (default: the drive ramp plus 4 s)")
    p.add_argument("--base", choices=["interpolate", *OBSERVERS], default="interpolate",
                   help="the estimate the correction is fitted on top of: the baseline, or "
                        "an observer of the --I0 model")
    p.add_argument("--modes", type=positive_int, default=None,
                   help="with an observer --base: its modal form keeping this many flexible "
                        "modes (the paper's other dimension-minimized observer)")
    p.add_argument("--base-state", type=nonnegative_int, default=64,
                   help="with an observer --base: this many leading components of its state "
                        "among the correction's features (0: none; default 64)")
    p.add_argument("--vary", default="coal,pretension,speed",
                   help="what the virtual runs move away from the configuration, "
                        "comma-separated (each adds two runs)")
    p.add_argument("--band", choices=list(BANDS), default=BANDS[0],
                   help="the 1 sigma: each run's own band read at the record's operating "
                        "point (operating-point, the default), the in-sample fit's with the "
                        "held-out runs' mean error (fit+bias), the held-out runs' whole "
                        "residual, or the fit's")
    p.add_argument("--no-check", action="store_true",
                   help="do not widen the band by the held-out-sensor check on each record")
    p.add_argument("--phase-harmonics", type=nonnegative_int, default=3,
                   help="harmonics of the pocket frequency in the sprocket-phase features "
                        "(0: none)")
    p.add_argument("--truth-band", type=non_negative_float, default=TRUTH_BAND,
                   help="fit to the virtual truths low-pass filtered at this band, Hz "
                        "(0: the raw truth)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(handler=_cmd_calibrate)

    p = sub.add_parser("evaluate", help="RMS error of an estimate against a truth run")
    p.add_argument("estimate", help="estimate netCDF")
    p.add_argument("--truth", required=True, help="simulation netCDF (actual tension)")
    p.add_argument("--window", type=window, default=None,
                   help="START,END s (default: start-up and steady running apart, split at "
                        "the end of the configured drive ramp)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--data", default=None,
                   help="the sensor table the estimate came from: also judge the model-free "
                        "baseline (interpolation between sensors) and print the skill")
    g.add_argument("--baseline", default=None,
                   help="a baseline estimate (estimate --observer interpolate) to judge beside")
    p.add_argument("--truth-band", type=non_negative_float, default=TRUTH_BAND,
                   help="judge against the truth low-pass filtered at this band, Hz, "
                        "zero-phase (0: the raw truth); what lies above it is reported apart")
    p.add_argument("--json", action="store_true",
                   help="JSON: the numbers of --window, or one object per window")
    p.set_defaults(handler=_cmd_evaluate)

    p = sub.add_parser("observability", help="is the model observable with these sensors")
    add_source(p)
    p.add_argument("--I0", type=positive_int, default=1)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--q", type=positive_int, default=None,
                   help="that many equal-interval tension sensors (default: config)")
    g.add_argument("--points", type=int_list, default=None, help="contact points")
    p.add_argument("--q-max", type=positive_int, default=64,
                   help="largest q tried for q_min")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=_cmd_observability)
