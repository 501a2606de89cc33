"""Figures of result files: ``plot``."""

from __future__ import annotations

import argparse

from ..errors import ChaintensionError
from ._common import (
    int_list,
    save_figure,
    window,
)

__all__ = ["add_parsers"]


def _cmd_plot(args: argparse.Namespace) -> int:
    from ..io.output import check_output
    from ..simulation.run import read_result

    check_output(args.out, inputs=[args.file, args.truth], what="--out", probe=True)
    ds = read_result(args.file)
    valid = set(int(p) for p in ds["contact_point"].values)
    if args.points:
        bad = [p for p in args.points if p not in valid]
        if bad:
            raise ChaintensionError(f"--points: contact point {bad[0]} is not in {args.file} "
                                    f"(0..{max(valid)})")
    if args.face_at is not None:
        save_figure("face", args.out, ds, time=args.face_at)
        return 0
    if args.loop_at is not None:
        save_figure("loop", args.out, ds, time=args.loop_at)
        return 0
    if (args.window or args.baseline) and not args.truth:
        raise ChaintensionError("--window and --baseline judge an estimate against --truth: "
                                "give --truth RUN.nc")
    if args.truth or "tension_std" in ds:
        truth = read_result(args.truth) if args.truth else None
        base = read_result(args.baseline) if args.baseline else None
        save_figure("estimate", args.out, ds, truth, args.points,
                    window=tuple(args.window) if args.window else None, baseline=base)
    else:
        save_figure("simulation", args.out, ds, args.points)
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add this group's sub-commands to the ``chaintension`` parser."""
    p = sub.add_parser("plot", help="figure of a result file")
    p.add_argument("file", help="netCDF result")
    p.add_argument("--out", required=True, help="PNG file")
    p.add_argument("--points", type=int_list, default=None,
                   help="contact points for the trajectories, e.g. 10,40,90")
    p.add_argument("--truth", default=None,
                   help="a simulation to compare an estimate against (actual tension)")
    p.add_argument("--window", type=window, default=None,
                   help="START,END s of the RMS along the loop (default: steady running, "
                        "after the configured ramp)")
    p.add_argument("--baseline", default=None,
                   help="a baseline estimate (estimate --observer interpolate) whose RMS "
                        "along the loop is drawn beside the estimate's")
    p.add_argument("--face-at", type=float, default=None, metavar="T",
                   help="instead: the tension along the face at time T (s), both strands, "
                        "band, alarm levels, maximum and sensors (the live page's face view)")
    p.add_argument("--loop-at", type=float, default=None, metavar="T",
                   help="instead: the loop at time T (s) coloured by tension")
    p.set_defaults(handler=_cmd_plot)
