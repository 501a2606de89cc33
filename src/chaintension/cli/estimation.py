"""Estimate every link's tension, judge it, and ask what the sensors can see.

``estimate``, ``evaluate``, ``observability``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..errors import ChaintensionError
from ..observe.design import OBSERVERS
from ._common import (
    add_source,
    conveyor_config,
    int_list,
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
    from ..io.sensors import read_sensor_table
    from ..observe import streaming as estimate_stream
    from ..observe.estimator import estimate
    from ..observe.pipeline import design_for_data

    if args.tuning_plot and not args.tune_noise:
        raise ChaintensionError("--tuning-plot needs --tune-noise")
    cfg, model = _observer_model(args)
    data = read_sensor_table(args.data, n_contacts=cfg.n_elements)
    noise = None
    if args.force_noise is not None:
        from ..observe import ObserverNoise

        noise = ObserverNoise(force=args.force_noise)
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
        if args.tuning_plot:
            save_figure("tuning", args.tuning_plot, tn)
    full = None
    if model.table.I0 != 1:  # every link, interpolated on the full model's steady slope
        from ..model.chain import build_model

        full = build_model(cfg)
    n_out = cfg.n_elements
    size = estimate_stream.in_memory_bytes(design, data.time.size, n_out)
    how = ""
    if size > estimate_stream.STREAM_ABOVE_BYTES:
        how = f" (block by block: {size / 1e9:.1f} GB would not be kept in memory)"
        res = estimate_stream.estimate_to_file(design, data, args.out, full=full,
                                               progress=not args.quiet)
        samples, run_s, rt, fault = res.samples, res.run_s, res.realtime_factor, \
            res.sensor_fault
    else:
        from ..observe.resolution import to_full_resolution

        res = estimate(design, data, progress=not args.quiet)
        ds = res.to_xarray()
        if full is not None:
            ds = to_full_resolution(ds, full)
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        ds.to_netcdf(args.out, engine="netcdf4")
        samples, run_s, rt, fault = res.time.size, res.run_s, res.realtime_factor, \
            res.sensor_fault
    faults = [n for n, f in zip(design.system.names, fault, strict=True) if f]
    print(f"wrote {args.out}: {samples} samples x {n_out} contact points{how}, observer "
          f"{design.name} ({design.system.kind}, {design.system.n_states} states, "
          f"I0 = {args.I0}); design {design.design_s:.2f} s, estimation {run_s:.2f} s = "
          f"{rt:.3g}x real time")
    if faults:
        print(f"flagged sensor faults: {', '.join(faults)}", file=sys.stderr)
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from ..simulation.run import read_result
    from ..study.evaluate import rms_error

    est, truth = read_result(args.estimate), read_result(args.truth)
    summary = rms_error(est, truth, window=tuple(args.window))
    d = summary.as_dict()
    if args.json:
        print(json.dumps(d))
        return 0
    print(f"window {args.window[0]:g}-{args.window[1]:g} s, {len(summary.rms)} contact points, "
          f"mean actual tension {d['mean_tension_N'] / 1e3:.2f} kN")
    print(f"RMS error overall {d['rms_N']:.1f} N ({100 * d['rms_relative']:.3f} %), worst point "
          f"{d['max_rms_point']}: {d['max_rms_N']:.1f} N ({100 * d['max_rms_relative']:.3f} %), "
          f"max |error| {d['max_error_N']:.1f} N, "
          f"within 2 sigma {100 * d['coverage_2sigma']:.1f} %")
    return 0


def _cmd_observability(args: argparse.Namespace) -> int:
    from ..io.sensors import equal_interval_layout, layout_from_config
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
    rep = observability(model, layout)
    qm = q_min(model, layout, q_max=args.q_max)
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
    p.add_argument("--observer", choices=list(OBSERVERS), default="kalman")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--force-noise", type=positive_float, default=None, metavar="F",
                   help="process force noise, N/sqrt(Hz) per element (default 20)")
    g.add_argument("--tune-noise", action="store_true",
                   help="fit the force noise to the record first (innovations consistent: "
                        "mean NIS 1); about 10 observer designs")
    p.add_argument("--tuning-plot", default=None, metavar="PNG",
                   help="with --tune-noise: the NIS against the force noise (PNG)")
    p.add_argument("--I0", type=positive_int, default=1,
                   help="observer model lumps I0 links per element")
    p.add_argument("--modes", type=int, default=None,
                   help="large-scale modal observer keeping this many modes (0: the nodal "
                        "observer; default: nodal up to 1000 states, modal beyond)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(handler=_cmd_estimate)

    p = sub.add_parser("evaluate", help="RMS error of an estimate against a truth run")
    p.add_argument("estimate", help="estimate netCDF")
    p.add_argument("--truth", required=True, help="simulation netCDF (actual tension)")
    p.add_argument("--window", type=window, default=[1.0, 4.1], help="START,END s")
    p.add_argument("--json", action="store_true")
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
