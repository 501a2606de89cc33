"""Live monitoring: ``monitor`` (the service).

Thin: it reads the conveyor, opens the source, the history and the outputs, and runs
:class:`chaintension.live.Monitor` until the source ends, ``--duration`` is reached, or
SIGTERM / SIGINT (both close the history files cleanly, exit code 0).
"""

from __future__ import annotations

import argparse
import asyncio
import getpass
import math
import signal
import sys

from ..errors import ChaintensionError
from ._common import add_source, conveyor_config, positive_float

__all__ = ["add_parsers"]


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


async def _run(monitor, every: float) -> object:
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, monitor.stop)

    async def status():
        while True:
            await asyncio.sleep(every)
            _say("status: " + monitor.status().line())

    ticker = asyncio.create_task(status()) if every > 0 else None
    try:
        return await monitor.run()
    finally:
        if ticker is not None:
            ticker.cancel()
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.remove_signal_handler(sig)


def _cmd_monitor(args: argparse.Namespace) -> int:
    from ..live import Monitor, hash_password, load_users, open_source

    if args.hash_password:
        pw = getpass.getpass("password: ") if sys.stdin.isatty() else sys.stdin.readline()
        print(hash_password(pw.rstrip("\n")))
        return 0
    if not args.source:
        raise ChaintensionError("--source is required (replay:FILE, opcua:opc.tcp://HOST:PORT "
                                "or mqtt://HOST:PORT/TOPIC)")
    cfg = conveyor_config(args)
    users = load_users(cfg.monitor.users_file)
    source = open_source(args.source, n_contacts=cfg.n_elements, speed=args.speed,
                         block=cfg.monitor.block, cfg=cfg)
    outputs = []
    if args.http:
        from ..web.output import WebOutput
        from ..web.server import parse_bind

        host, port = parse_bind(args.http)
        outputs.append(WebOutput(host, port))
        _say(f"page on http://{host}:{port}/")
    monitor = Monitor(cfg, source, history=args.history, users=users, outputs=outputs,
                      duration=args.duration, say=_say)
    report = asyncio.run(_run(monitor, args.status_every))
    print(f"monitor: {report.line()}")
    for a in monitor.alarms.states.values():
        if math.isfinite(a.time):
            print(f"alarm {a.name}: {a.state}, raised at {a.time:.3f} s, value {a.value:.4g}, "
                  f"limit {a.limit:.4g}, position {a.position:.2f} m")
    for path in report.history:
        print(f"wrote {path}")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add this group's sub-commands to the ``chaintension`` parser."""
    p = sub.add_parser("monitor", help="live: estimate every link from a stream, raise "
                                       "alarms, keep history")
    add_source(p)
    p.add_argument("--source", help="replay:FILE (.csv/.parquet sensor table)")
    p.add_argument("--history", default=None, metavar="DIR",
                   help="rolling netCDF history files (estimate layout) in DIR")
    p.add_argument("--speed", type=positive_float, default=1.0, metavar="N",
                   help="replay at N times real time (default 1)")
    p.add_argument("--duration", type=positive_float, default=None, metavar="S",
                   help="stop after S seconds of stream")
    p.add_argument("--status-every", type=float, default=10.0, metavar="S",
                   help="a status line on stderr every S s of wall time (0: none)")
    p.add_argument("--http", default=None, metavar="HOST:PORT",
                   help="serve the live page (face view, trends, alarms, history) there, "
                        "e.g. 127.0.0.1:8000 (localhost unless told otherwise)")
    p.add_argument("--hash-password", action="store_true",
                   help="read a password and print its hash for the [monitor] users_file")
    p.set_defaults(handler=_cmd_monitor)
