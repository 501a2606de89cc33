"""Live monitoring: ``monitor`` (the service), ``plc`` (a simulated PLC to test it on) and
``ack`` (acknowledge an alarm on a running monitor over OPC UA, as an operator).

Thin: ``monitor`` reads the conveyor, opens the source, the history and the outputs, and
runs :class:`chaintension.live.Monitor` until the source ends, ``--duration`` is reached,
or SIGTERM / SIGINT (both close the history files cleanly, exit code 0). ``plc``
simulates a run and serves it over OPC UA (:class:`chaintension.live.plc.PlcServer`).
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
    outputs = [_output(url, cfg, users) for url in args.publish]
    source = open_source(args.source, n_contacts=cfg.n_elements, speed=args.speed,
                         block=cfg.monitor.block, cfg=cfg)
    if args.http:
        from ..web.output import WebOutput
        from ..web.server import parse_bind

        host, port = parse_bind(args.http)
        outputs.append(WebOutput(host, port))
        _say(f"page on http://{host}:{port}/")
    calibration = None
    if args.calibration:
        from ..observe.calibration_file import read_calibration

        calibration = read_calibration(args.calibration)
    monitor = Monitor(cfg, source, history=args.history, users=users, outputs=outputs,
                      duration=args.duration, say=_say, calibration=calibration)
    report = asyncio.run(_run(monitor, args.status_every))
    print(f"monitor: {report.line()}")
    for a in monitor.alarms.states.values():
        if math.isfinite(a.time):
            print(f"alarm {a.name}: {a.state}, raised at {a.time:.3f} s, value {a.value:.4g}, "
                  f"limit {a.limit:.4g}, position {a.position:.2f} m")
    for path in report.history:
        print(f"wrote {path}")
    return 0


def _output(url: str, cfg, users):
    """The output a ``--publish`` URL names (``opc.tcp://HOST:PORT``, ``mqtt://...``), with
    the ``[monitor]`` security settings (the users file's users may log in to OPC UA)."""
    if url.startswith("opc.tcp://"):
        from ..live.opcua_security import OpcUaSecurity
        from ..live.opcua_server import OpcUaOutput

        return OpcUaOutput(url, security=OpcUaSecurity.from_config(cfg), users=users)
    if url.startswith(("mqtt://", "mqtts://")):
        from ..live.mqtt import MqttOutput, MqttSecurity

        return MqttOutput(url, security=MqttSecurity.from_config(cfg))
    raise ChaintensionError(f"--publish {url!r}: expected opc.tcp://HOST:PORT or "
                            "mqtt://HOST:PORT/PREFIX")


def _cmd_plc(args: argparse.Namespace) -> int:
    from ..live import load_users
    from ..live.opcua_security import OpcUaSecurity
    from ..live.plc import PlcServer, plc_data

    cfg = conveyor_config(args)
    security = OpcUaSecurity.from_config(cfg)
    users = load_users(cfg.monitor.users_file)
    _say(f"simulating {args.duration:g} s of the {args.plant} plant ...")
    data = plc_data(cfg, duration=args.duration, plant=args.plant, seed=args.seed)
    host = args.host or cfg.monitor.host
    plc = PlcServer(data, host=host, port=args.port, block=cfg.monitor.block,
                    speed=args.speed, security=security, users=users,
                    nodes=dict(cfg.monitor.opcua_nodes))

    async def run():
        loop = asyncio.get_running_loop()
        stop = asyncio.Event()
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, stop.set)
        await plc.start()
        print(f"plc: serving {plc.url} (namespace urn:chaintension:plc, object PLC)",
              flush=True)
        await asyncio.sleep(args.wait)
        play = asyncio.create_task(plc.play())
        stopper = asyncio.create_task(stop.wait())
        await asyncio.wait({play, stopper}, return_when="FIRST_COMPLETED")
        if play.done():
            await asyncio.wait({stopper}, timeout=args.linger)
        play.cancel()
        stopper.cancel()
        await plc.stop()

    asyncio.run(run())
    print(f"plc: sent {plc.blocks_sent} blocks ({data.time.size} samples)")
    return 0


def _cmd_ack(args: argparse.Namespace) -> int:
    from ..live.opcua_security import OpcUaSecurity
    from ..live.opcua_server import acknowledge_remote

    security = OpcUaSecurity()
    if args.config or args.preset:
        # the [monitor] policy and certificate of the conveyor file, the login given here
        base = OpcUaSecurity.from_config(conveyor_config(args))
        security = OpcUaSecurity(policy=base.policy, certificate=base.certificate,
                                 private_key=base.private_key, trusted=base.trusted)
    password = _password(args)
    state = asyncio.run(acknowledge_remote(args.server, args.alarm, user=args.user,
                                           password=password, security=security))
    print(f"ack: {args.alarm}: {state} (by {args.user})")
    return 0


def _password(args: argparse.Namespace) -> str:
    """The operator's password: the first line of --password-file, else asked on the
    terminal, else the first line of stdin (never an argument: a command line is public)."""
    if args.password_file:
        from ..live.opcua_security import read_secret

        return read_secret(args.password_file, "--password-file")
    pw = getpass.getpass("password: ") if sys.stdin.isatty() else sys.stdin.readline()
    pw = pw.rstrip("\n")
    if not pw:
        raise ChaintensionError("ack: no password given (stdin or --password-file)")
    return pw


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add this group's sub-commands to the ``chaintension`` parser."""
    p = sub.add_parser("monitor", help="live: estimate every link from a stream, raise "
                                       "alarms, keep history")
    add_source(p)
    p.add_argument("--source", help="replay:FILE (.csv/.parquet sensor table), "
                                    "opcua:opc.tcp://HOST:PORT (a PLC's tags) or "
                                    "mqtt://HOST:PORT/TOPIC")
    p.add_argument("--publish", action="append", default=[], metavar="URL",
                   help="serve the estimate and alarms: opc.tcp://HOST:PORT or "
                        "mqtt://HOST:PORT/PREFIX (repeatable)")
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
    p.add_argument("--calibration", default=None, metavar="FILE",
                   help="estimate with the calibrated estimator of this calibration "
                        "(chaintension calibrate), over the stream: the tension, its band "
                        "and the alarms from it")
    p.add_argument("--hash-password", action="store_true",
                   help="read a password and print its hash for the [monitor] users_file")
    p.set_defaults(handler=_cmd_monitor)

    p = sub.add_parser("plc", help="serve a simulated run as an OPC UA PLC at real-time pace")
    add_source(p)
    p.add_argument("--duration", type=positive_float, required=True, metavar="S")
    p.add_argument("--plant", default="lumped", help="truth plant (default lumped)")
    p.add_argument("--port", type=int, default=4840)
    p.add_argument("--host", default=None, help="default: [monitor] host (localhost)")
    p.add_argument("--speed", type=positive_float, default=1.0, metavar="N")
    p.add_argument("--seed", type=int, default=0, help="sensor noise seed")
    p.add_argument("--wait", type=float, default=0.0, metavar="S",
                   help="serve S s before playing (time for the monitor to subscribe)")
    p.add_argument("--linger", type=float, default=2.0, metavar="S",
                   help="keep serving S s after the run")
    p.set_defaults(handler=_cmd_plc)

    p = sub.add_parser("ack", help="acknowledge an alarm on a running monitor (OPC UA), "
                                   "as a user of its users file")
    add_source(p)
    p.add_argument("--server", required=True, metavar="URL",
                   help="the monitor's OPC UA server, opc.tcp://HOST:PORT (its --publish)")
    p.add_argument("--alarm", default="all",
                   help="alarm name, e.g. chain_break, or all for every one waiting "
                        "(default: all)")
    p.add_argument("--user", required=True, help="a user of the monitor's users_file")
    p.add_argument("--password-file", default=None, metavar="FILE",
                   help="read the password from FILE's first line (default: the terminal "
                        "or stdin)")
    p.set_defaults(handler=_cmd_ack)
