"""The ``chaintension`` command line: thin (parse, build, call, write).

``main(argv)`` returns an exit code: 0 on success, 2 on bad input (one line on stderr, no
traceback).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from . import __version__
from .config import PRESETS, ConveyorConfig, config_to_toml, load_config, load_preset, preset_text
from .errors import ChaintensionError
from .integrate import INTEGRATORS
from .memory import avoid_hugepage_stalls
from .observe import OBSERVERS
from .plants import PLANTS
from .stream import PRECISIONS

__all__ = ["main", "build_parser"]

COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {}


def command(name: str):
    """Register a sub-command handler in :data:`COMMANDS`."""

    def deco(fn):
        COMMANDS[name] = fn
        return fn

    return deco


def _add_source(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", nargs="?", help="conveyor TOML file")
    p.add_argument("--preset", choices=PRESETS, help="an embedded preset instead of a file")


def _config(args: argparse.Namespace) -> ConveyorConfig:
    if args.config and args.preset:
        raise ChaintensionError("give either a CONFIG file or --preset, not both")
    if args.preset:
        return load_preset(args.preset)
    if args.config:
        return load_config(args.config)
    raise ChaintensionError(f"no conveyor given: pass a CONFIG file or --preset "
                            f"({', '.join(PRESETS)})")


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {v}")
    return v


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {v:g}")
    return v


def _int_list(text: str) -> list[int]:
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}") from None


# --------------------------------------------------------------------------- commands
@command("config")
def _cmd_config(args: argparse.Namespace) -> int:
    if args.action == "show":
        cfg = _config(args)
        if args.preset and not args.full:
            # the preset as shipped, comments included, then nothing is hidden: the
            # defaults it leaves out are printed by --full
            print(preset_text(args.preset), end="")
        else:
            print(config_to_toml(cfg), end="")
        return 0
    cfg = _config(args)
    from .model import build_model

    model = build_model(cfg)
    ss = model.steady_state()
    shafts = zip(("head", "tail"), ss.torque)
    slip = 1 - ss.sprocket_speed / cfg.drive.speed
    print(f"{cfg.name}: valid. Ns = {cfg.links_per_strand} links per strand, "
          f"n = {model.n} elements, loop {model.table.loop_length:.2f} m")
    print(f"steady state: chain speed {ss.chain_speed:.4f} m/s, torque per shaft "
          f"{', '.join(f'{d} {t * cfg.chain.strands / 1e3:.1f} kN m' for d, t in shafts)}"
          f" (rated {cfg.drive.rated_torque / 1e3:.1f}), slip {slip.max():.4f} "
          f"(rated {cfg.drive.rated_slip})")
    print(f"tension {ss.tension.min() / 1e3:.1f} .. {ss.tension.max() / 1e3:.1f} kN "
          f"(breaking force {cfg.chain.breaking_force / 1e3:.0f} kN)")
    if ss.tension.min() <= 0:
        print("warning: the steady state has slack links (tension <= 0): raise the pretension",
              file=sys.stderr)
    return 0


@command("modes")
def _cmd_modes(args: argparse.Namespace) -> int:
    from .model import build_model
    from .modes import natural_frequencies

    model = build_model(_config(args), I0=args.I0)
    f = natural_frequencies(model, args.count)
    if args.json:
        print(json.dumps({"frequencies": [float(x) for x in f]}))
    else:
        print(f"lowest {len(f)} undamped natural frequencies (Hz), n = {model.n} elements:")
        for j, x in enumerate(f, 1):
            print(f"{j:4d}  {x:12.4f}")
    return 0


@command("simulate")
def _cmd_simulate(args: argparse.Namespace) -> int:
    from .model import build_model
    from .simulate import read_result
    from .stream import simulate_to_file

    cfg = _config(args)
    model = build_model(cfg, I0=args.I0)
    res = simulate_to_file(model, args.out, duration=args.duration, plant=args.plant,
                           solver=args.solver, sample_rate=args.sample_rate, step=args.step,
                           progress=not args.quiet, precision=args.precision)
    print(f"wrote {res.path}: {res.samples} samples x {res.n_contact_points} contact points, "
          f"{args.plant}/{res.solver}, {res.wall_time:.2f} s wall "
          f"({res.wall_time / args.duration:.3g} s per simulated s, writing included); "
          f"tension {res.tension_min.min() / 1e3:.1f} to {res.tension_max.max() / 1e3:.1f} kN")
    if args.plot:
        _save_figure("simulation", args.plot, read_result(res.path), None)
    return 0


def _save_figure(kind: str, out: str, *args, **kwargs) -> None:
    """Draw with :mod:`chaintension.plot` (``simulation``, ``estimate`` or ``loop``) and save."""
    import matplotlib

    matplotlib.use("Agg")
    from . import plot

    drawn = getattr(plot, "plot_loop" if kind == "loop" else f"{kind}_figure")(*args, **kwargs)
    fig = getattr(drawn, "figure", drawn)  # plot_loop returns its axes
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")


@command("plot")
def _cmd_plot(args: argparse.Namespace) -> int:
    from .simulate import read_result

    ds = read_result(args.file)
    valid = set(int(p) for p in ds["contact_point"].values)
    if args.points:
        bad = [p for p in args.points if p not in valid]
        if bad:
            raise ChaintensionError(f"--points: contact point {bad[0]} is not in {args.file} "
                                    f"(0..{max(valid)})")
    if args.loop_at is not None:
        _save_figure("loop", args.out, ds, time=args.loop_at)
        return 0
    if args.truth or "tension_std" in ds:
        truth = read_result(args.truth) if args.truth else None
        _save_figure("estimate", args.out, ds, truth, args.points)
    else:
        _save_figure("simulation", args.out, ds, args.points)
    return 0


@command("sensors")
def _cmd_sensors(args: argparse.Namespace) -> int:
    import numpy as np

    from .config import config_from_toml
    from .sensors import layout_from_config, synthesize, write_sensor_table
    from .simulate import read_result

    ds = read_result(args.run)
    if "config" not in ds.attrs:
        raise ChaintensionError(f"{args.run}: the result has no stored configuration")
    cfg = config_from_toml(ds.attrs["config"], source=f"{args.run} (config attribute)")
    layout = layout_from_config(cfg, q=args.q, points=args.points, rate=args.rate)
    data = synthesize(ds, layout, rng=np.random.default_rng(args.seed),
                      torque_noise=args.torque_noise)
    if args.drop > 0:
        rng = np.random.default_rng(None if args.seed is None else args.seed + 1)
        drop = rng.random(data.tension.shape) < args.drop
        data.tension[drop] = np.nan
        sdrop = rng.random(data.speed.shape) < args.drop
        data.speed[sdrop] = np.nan
    path = write_sensor_table(data, args.out)
    print(f"wrote {path}: {data.time.size} samples at {layout.rate:g} Hz, tension sensors at "
          f"contact points {', '.join(str(p) for p in layout.points)}")
    return 0


def _observer_model(args: argparse.Namespace):
    from .model import build_model

    cfg = _config(args)
    return cfg, build_model(cfg, I0=args.I0)


@command("estimate")
def _cmd_estimate(args: argparse.Namespace) -> int:
    from . import estimate_stream
    from .estimate import design_for_data, estimate
    from .sensors import read_sensor_table

    if args.tuning_plot and not args.tune_noise:
        raise ChaintensionError("--tuning-plot needs --tune-noise")
    cfg, model = _observer_model(args)
    data = read_sensor_table(args.data, n_contacts=cfg.n_elements)
    noise = None
    if args.force_noise is not None:
        from .observe import ObserverNoise

        noise = ObserverNoise(force=args.force_noise)
    design, tn = design_for_data(
        model, data, layout_noise=cfg.sensors, method=args.observer, noise=noise,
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
            _save_figure("tuning", args.tuning_plot, tn)
    full = None
    if model.table.I0 != 1:  # every link, interpolated on the full model's steady slope
        from .model import build_model

        full = build_model(cfg)
    n_out = cfg.n_elements
    size = 16 * data.time.size * n_out  # tension and its 1-sigma, float64
    how = ""
    if size > estimate_stream.STREAM_ABOVE_BYTES:
        how = f" (block by block: {size / 1e9:.1f} GB would not be kept in memory)"
        res = estimate_stream.estimate_to_file(design, data, args.out, full=full,
                                               progress=not args.quiet)
        samples, run_s, rt, fault = res.samples, res.run_s, res.realtime_factor, \
            res.sensor_fault
    else:
        from .resolution import to_full_resolution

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


@command("observability")
def _cmd_observability(args: argparse.Namespace) -> int:
    from .observability import observability, q_min
    from .sensors import equal_interval_layout, layout_from_config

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


@command("evaluate")
def _cmd_evaluate(args: argparse.Namespace) -> int:
    from .evaluate import rms_error
    from .simulate import read_result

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


@command("reproduce")
def _cmd_reproduce(args: argparse.Namespace) -> int:
    from .model import build_model
    from .report import write_report
    from .study import StudySettings, run_study

    if args.config is None and args.preset is None:
        args.preset = "paper"
    cfg = _config(args)
    settings = StudySettings(truth=args.truth, q=args.q or 8, duration=args.duration,
                             seed=args.seed, I0s=tuple(args.I0s))
    model = build_model(cfg)

    def say(msg: str) -> None:
        if not args.quiet:
            print(msg, file=sys.stderr, flush=True)

    result = run_study(model, settings, progress=say)
    source = f"--preset {args.preset}" if args.preset else args.config
    cmd = (f"chaintension reproduce {source} --truth {args.truth} --q {settings.q} "
           f"--out {args.out}")
    path = write_report(result, args.out, command=cmd)
    from .report import markdown_table

    print(markdown_table(result.table[["I0", "N_prime", "M0", "q", "method", "rms_N",
                                       "rms_relative", "max_error_N", "design_s",
                                       "run_s_per_sim_s"]]))
    print(f"wrote {path} (figures, table.csv, table.md, truth.nc) in {result.wall_s:.1f} s")
    return 0


@command("bench")
def _cmd_bench(args: argparse.Namespace) -> int:
    from .bench import run_bench, scaling

    if args.config is None and args.preset is None:
        args.preset = "face-300"
    cfg = _config(args)

    def say(msg: str) -> None:
        if not args.quiet:
            print(msg, file=sys.stderr, flush=True)

    out = run_bench(cfg, q=args.q, duration=args.duration, budget_s=args.budget_s,
                    baseline_sizes=tuple(args.baseline_sizes), say=say)
    if args.scaling:
        out["scaling"] = scaling(cfg, sizes=tuple(args.scaling), modes=out["modes"], say=say)
    if args.json:
        print(json.dumps(out, default=float))
    else:
        print(json.dumps(out, indent=2, default=float))
    return 0


def _window(text: str) -> list[float]:
    try:
        a, b = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected START,END in seconds, got {text!r}") from None
    if not b > a:
        raise argparse.ArgumentTypeError(f"expected END > START, got {text!r}")
    return [a, b]


# --------------------------------------------------------------------------- parser
class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``chaintension: error: ...``), exit code 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"chaintension: error: {message} (see `{self.prog} --help`)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="chaintension",
        description="Tension in every link of a scraper-conveyor chain: model, simulate, "
                    "estimate.")
    parser.add_argument("--version", action="version", version=f"chaintension {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=_Parser)

    p = sub.add_parser("config", help="show a preset's TOML or check a conveyor file")
    p.add_argument("action", choices=["show", "check"])
    _add_source(p)
    p.add_argument("--full", action="store_true",
                   help="show: print every key with its value (defaults included)")

    p = sub.add_parser("modes", help="lowest undamped natural frequencies (Hz)")
    _add_source(p)
    p.add_argument("--count", type=_positive_int, default=20)
    p.add_argument("--I0", type=_positive_int, default=1, help="lump I0 links per element")
    p.add_argument("--json", action="store_true", help='print {"frequencies": [...]}')

    p = sub.add_parser("simulate", help="simulate a conveyor and write netCDF (block by "
                                        "block: memory bounded for any duration)")
    _add_source(p)
    p.add_argument("--duration", type=_positive_float, required=True, help="seconds")
    p.add_argument("--out", required=True, help="output netCDF file")
    p.add_argument("--plant", choices=list(PLANTS), default="lumped")
    p.add_argument("--solver", choices=list(INTEGRATORS), default="rk4")
    p.add_argument("--sample-rate", type=_positive_float, default=1000.0, help="Hz")
    p.add_argument("--step", type=_positive_float, default=None, help="integrator step, s")
    p.add_argument("--I0", type=_positive_int, default=1, help="lump I0 links per element")
    p.add_argument("--plot", default=None, help="also write a figure (PNG)")
    p.add_argument("--precision", choices=list(PRECISIONS), default="double",
                   help="storage of the time series (single: float32, half the file)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = sub.add_parser("plot", help="figure of a result file")
    p.add_argument("file", help="netCDF result")
    p.add_argument("--out", required=True, help="PNG file")
    p.add_argument("--points", type=_int_list, default=None,
                   help="contact points for the trajectories, e.g. 10,40,90")
    p.add_argument("--truth", default=None,
                   help="a simulation to compare an estimate against (actual tension)")
    p.add_argument("--loop-at", type=float, default=None, metavar="T",
                   help="instead: the loop at time T (s) coloured by tension")

    p = sub.add_parser("sensors", help="synthesise sensor data from a simulation")
    p.add_argument("run", help="simulation netCDF")
    p.add_argument("--out", required=True, help="sensor table (.csv or .parquet)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--q", type=_positive_int, default=None,
                   help="that many tension sensors at equal intervals")
    g.add_argument("--points", type=_int_list, default=None, help="contact points, e.g. 0,18")
    p.add_argument("--rate", type=_positive_float, default=None, help="Hz (default: config)")
    p.add_argument("--seed", type=int, default=None, help="noise seed (default: random)")
    p.add_argument("--torque-noise", type=float, default=0.0,
                   help="1-sigma torque noise as a fraction of the reading")
    p.add_argument("--drop", type=float, default=0.0,
                   help="fraction of tension and speed samples dropped at random (missing)")

    p = sub.add_parser("estimate", help="estimate every link's tension from sensor data")
    _add_source(p)
    p.add_argument("--data", required=True, help="sensor table (.csv or .parquet)")
    p.add_argument("--out", required=True, help="output netCDF")
    p.add_argument("--observer", choices=list(OBSERVERS), default="kalman")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--force-noise", type=_positive_float, default=None, metavar="F",
                   help="process force noise, N/sqrt(Hz) per element (default 20)")
    g.add_argument("--tune-noise", action="store_true",
                   help="fit the force noise to the record first (innovations consistent: "
                        "mean NIS 1); about 10 observer designs")
    p.add_argument("--tuning-plot", default=None, metavar="PNG",
                   help="with --tune-noise: the NIS against the force noise (PNG)")
    p.add_argument("--I0", type=_positive_int, default=1,
                   help="observer model lumps I0 links per element")
    p.add_argument("--modes", type=int, default=None,
                   help="large-scale modal observer keeping this many modes (0: the nodal "
                        "observer; default: nodal up to 1000 states, modal beyond)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = sub.add_parser("reproduce", help="the paper's study: reduced observers for I0 = 1..9")
    _add_source(p)
    p.add_argument("--truth", default="lumped", help="truth plant: lumped (default), "
                   "prototype (the multibody virtual prototype) or linear")
    p.add_argument("--q", type=_positive_int, default=None, help="tension sensors (default 8)")
    p.add_argument("--out", default="results", help="output folder (default results/)")
    p.add_argument("--duration", type=_positive_float, default=5.0, help="s")
    p.add_argument("--seed", type=int, default=0, help="sensor noise seed")
    p.add_argument("--I0s", type=_int_list, default=[1, 2, 3, 4, 6, 8, 9],
                   help="lumping factors, e.g. 1,2,3,4,6,8,9")
    p.add_argument("--quiet", action="store_true")

    p = sub.add_parser("bench", help="whole-face estimation benchmark against the dense "
                       "baseline")
    _add_source(p)
    p.add_argument("--q", type=_positive_int, default=16)
    p.add_argument("--duration", type=_positive_float, default=None,
                   help="truth duration, s (default ramp + 2)")
    p.add_argument("--budget-s", type=_positive_float, default=300.0,
                   help="time limit per measured run, s")
    p.add_argument("--baseline-sizes", type=_int_list, default=[146, 246, 402],
                   help="loop sizes n for the dense baseline")
    p.add_argument("--scaling", type=_int_list, default=None,
                   help="also time a step at these n, e.g. 500,2000,8000,16000")
    p.add_argument("--json", action="store_true", help="one line of JSON")
    p.add_argument("--quiet", action="store_true")

    p = sub.add_parser("evaluate", help="RMS error of an estimate against a truth run")
    p.add_argument("estimate", help="estimate netCDF")
    p.add_argument("--truth", required=True, help="simulation netCDF (actual tension)")
    p.add_argument("--window", type=_window, default=[1.0, 4.1], help="START,END s")
    p.add_argument("--json", action="store_true")

    p = sub.add_parser("observability", help="is the model observable with these sensors")
    _add_source(p)
    p.add_argument("--I0", type=_positive_int, default=1)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--q", type=_positive_int, default=None,
                   help="that many equal-interval tension sensors (default: config)")
    g.add_argument("--points", type=_int_list, default=None, help="contact points")
    p.add_argument("--q-max", type=_positive_int, default=64,
                   help="largest q tried for q_min")
    p.add_argument("--json", action="store_true")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse has printed its one-line usage error
        return int(exc.code or 0)
    avoid_hugepage_stalls()  # process-wide: see chaintension.memory
    try:
        return COMMANDS[args.command](args)
    except ChaintensionError as exc:
        print(f"chaintension: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("chaintension: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
