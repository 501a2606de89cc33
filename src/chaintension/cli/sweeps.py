"""Design sweeps: ``sweep SWEEP.toml --out sweep.nc`` on a local or an existing Dask cluster."""

from __future__ import annotations

import argparse
import sys

from ._common import positive_int

__all__ = ["add_parsers"]


def _cmd_sweep(args: argparse.Namespace) -> int:
    from ..study.sweep import run_sweep
    from ..study.sweep_spec import load_sweep

    spec = load_sweep(args.sweep)

    def say(msg: str) -> None:
        if not args.quiet:
            print(msg, file=sys.stderr, flush=True)

    run = run_sweep(spec, args.out, scheduler=args.scheduler, n_workers=args.workers,
                    progress=not args.quiet, say=say)
    failed = int((run.dataset["error"] != "").sum())
    print(f"wrote {args.out}: {len(spec.cells)} cells ({run.computed} computed, "
          f"{run.reused} stored before, {failed} failed) in {run.wall_s:.1f} s")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add this group's sub-commands to the ``chaintension`` parser."""
    p = sub.add_parser("sweep", help="a grid or list of cells (config keys, estimator "
                       "options): simulate, estimate, evaluate each, on Dask; resumable")
    p.add_argument("sweep", help="sweep TOML file")
    p.add_argument("--out", required=True, help="result netCDF (cells stored in OUT.cells/)")
    p.add_argument("--scheduler", default=None,
                   help="address of an existing Dask scheduler, tcp://HOST:8786 (default "
                        "$CHAINTENSION_SCHEDULER, else a local cluster on 127.0.0.1)")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="workers of the local cluster (default: CPU count, at most 8)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(handler=_cmd_sweep)
