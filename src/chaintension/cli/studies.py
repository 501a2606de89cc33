"""Studies and benchmarks: ``reproduce`` (the paper's study) and ``bench`` (a whole face)."""

from __future__ import annotations

import argparse
import json
import sys

from ..simulation.plants import PLANTS
from ._common import (
    add_source,
    conveyor_config,
    int_list,
    positive_float,
    positive_int,
)

__all__ = ["add_parsers"]


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from ..io.output import check_folder
    from ..model.chain import build_model
    from ..study.paper import StudySettings, run_study
    from ..study.report import write_report

    if args.config is None and args.preset is None:
        args.preset = "paper"
    check_folder(args.out, what="--out")
    cfg = conveyor_config(args)
    calibration = None
    if args.calibrate is not None:
        from ..observe.calibration_runs import CalibrationSettings
        calibration = CalibrationSettings(plant=args.calibrate)
    settings = StudySettings(truth=args.truth, q=args.q or 8, duration=args.duration,
                             seed=args.seed, I0s=tuple(args.I0s), calibration=calibration,
                             bias=args.bias)
    model = build_model(cfg)

    def say(msg: str) -> None:
        if not args.quiet:
            print(msg, file=sys.stderr, flush=True)

    result = run_study(model, settings, progress=say)
    source = f"--preset {args.preset}" if args.preset else args.config
    cmd = (f"chaintension reproduce {source} --truth {args.truth} --q {settings.q} "
           f"--I0s {','.join(str(i) for i in settings.I0s)}"
           + (f" --calibrate {args.calibrate}" if args.calibrate else "")
           + (f" --bias {args.bias:g}" if args.bias else "") + f" --out {args.out}")
    path = write_report(result, args.out, command=cmd)
    from ..study.report import markdown_table

    print(markdown_table(result.table[["I0", "N_prime", "M0", "q", "method", "rms_N",
                                       "rms_relative", "baseline_rms_N", "skill",
                                       "max_error_N", "design_s", "run_s_per_sim_s"]]))
    print(f"wrote {path} (figures, table.csv, table.md, truth.nc) in {result.wall_s:.1f} s")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from ..study.bench import bench_table, run_bench, scaling

    if args.config is None and args.preset is None:
        args.preset = "face-300"
    cfg = conveyor_config(args)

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
        print(bench_table(out))
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add this group's sub-commands to the ``chaintension`` parser."""
    p = sub.add_parser("reproduce", help="the paper's study: reduced observers for I0 = 1..9")
    add_source(p)
    p.add_argument("--truth", default="lumped", help="truth plant: lumped (default), "
                   "prototype (the multibody virtual prototype), multibody (rigid links) or "
                   "linear")
    p.add_argument("--q", type=positive_int, default=None, help="tension sensors (default 8)")
    p.add_argument("--out", default="results", help="output folder (default results/)")
    p.add_argument("--duration", type=positive_float, default=5.0, help="s")
    p.add_argument("--seed", type=int, default=0, help="sensor noise seed")
    p.add_argument("--I0s", type=int_list, default=[1, 2, 3, 4, 5, 6, 7, 8, 9],
                   help="lumping factors (default 1,2,...,9; the last element of a strand "
                        "takes the remainder where one does not divide Ns)")
    p.add_argument("--calibrate", choices=list(PLANTS), default=None, metavar="PLANT",
                   help="also the correction fitted on virtual runs of the configuration on "
                        "this plant on top of each observer (cal-lumped, cal-modal rows; "
                        "7 virtual runs and two fits per I0: minutes)")
    p.add_argument("--bias", type=positive_float, default=None, metavar="N",
                   help="also check on how many sensors a bias of N newtons is flagged "
                        "within 0.5 s (the bias_found column; one estimate per sensor)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(handler=_cmd_reproduce)

    p = sub.add_parser("bench", help="whole-face estimation benchmark against the dense "
                       "baseline")
    add_source(p)
    p.add_argument("--q", type=positive_int, default=16)
    p.add_argument("--duration", type=positive_float, default=None,
                   help="truth duration, s (default ramp + 2)")
    p.add_argument("--budget-s", type=positive_float, default=300.0,
                   help="time limit per measured run, s")
    p.add_argument("--baseline-sizes", type=int_list, default=[146, 246, 402],
                   help="loop sizes n for the dense baseline")
    p.add_argument("--scaling", type=int_list, default=None,
                   help="also time a step at these n, e.g. 500,2000,8000,16000")
    p.add_argument("--json", action="store_true",
                   help="one line of JSON instead of the table")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(handler=_cmd_bench)
