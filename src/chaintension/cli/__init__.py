"""The ``chaintension`` command line: thin (parse, build, call, write).

``main(argv)`` returns an exit code: 0 on success, 2 on bad input (one line on stderr, no
traceback). One module per command group, each adding its sub-commands with
``add_parsers(sub)`` and setting each one's ``handler``; a new command group is a new
module listed in :data:`GROUPS`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from .._version import __version__
from ..errors import ChaintensionError
from ..memory import avoid_hugepage_stalls
from . import conveyor, estimation, figures, live, page, simulation, studies
from ._common import Parser

__all__ = ["GROUPS", "build_parser", "main"]

#: The command groups, in the order of ``chaintension --help``.
GROUPS = (conveyor, simulation, figures, estimation, studies, live, page)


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
    try:
        return args.handler(args)
    except ChaintensionError as exc:
        print(f"chaintension: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("chaintension: interrupted", file=sys.stderr)
        return 130
