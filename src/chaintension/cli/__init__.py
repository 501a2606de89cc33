"""The ``chaintension`` command line: thin (parse, build, call, write).

``main(argv)`` returns an exit code: 0 on success, 2 on bad input (one line on stderr, no
traceback). One module per command group, each adding its sub-commands with
``add_parsers(sub)`` and setting each one's ``handler``; a new command group is a new
module listed in :data:`GROUPS`.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import warnings
from collections.abc import Sequence

from .._version import __version__
from ..errors import ChaintensionError, DataWarning
from ..memory import avoid_hugepage_stalls
from . import conveyor, estimation, figures, live, page, placement, simulation, studies, sweeps
from ._common import Parser

__all__ = ["GROUPS", "build_parser", "main"]

#: The command groups, in the order of ``chaintension --help``.
GROUPS = (conveyor, simulation, figures, estimation, studies, placement, sweeps, live, page)


def build_parser() -> argparse.ArgumentParser:
    """The ``chaintension`` parser with every group's sub-commands."""
    parser = Parser(
        prog="chaintension",
        description="Tension in every link of a scraper-conveyor chain: model, simulate, "
                    "estimate.")
    parser.add_argument("--version", action="version", version=f"chaintension {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=Parser)
    for group in GROUPS:
        group.add_parsers(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse has printed its one-line usage error
        return int(exc.code or 0)
    avoid_hugepage_stalls()  # process-wide: see chaintension.memory
    # SIGTERM (kill, a service manager stopping us) unwinds like Ctrl-C, so outputs being
    # written are cleaned up (chaintension.io.output) instead of the process just dying
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", DataWarning)
            rc = args.handler(args)
        # one line each, once the command has succeeded (a failed one prints its error
        # alone: a library's numerical warnings would bury it)
        _print_warnings(caught)
        return rc
    except ChaintensionError as exc:
        print(f"chaintension: error: {exc}", file=sys.stderr)
        return 2
    except _Terminated:
        print("chaintension: terminated (SIGTERM): files not finished were not put in place",
              file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print("chaintension: interrupted", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _print_warnings(caught) -> None:
    seen = set()
    for w in caught:
        is_data = issubclass(w.category, DataWarning)
        text = str(w.message).splitlines()[0] if str(w.message) else w.category.__name__
        if not is_data:
            text = f"{w.category.__name__} from {w.filename.rsplit('/', 1)[-1]}: {text}"
        if text not in seen:
            seen.add(text)
            print(f"chaintension: warning: {text}", file=sys.stderr)


class _Terminated(BaseException):
    """Raised in the main thread by SIGTERM."""


def _terminate(signum, frame):
    raise _Terminated()
