"""The page without a monitor: ``chaintension page`` serves history files for review.

``chaintension page --history DIR [--http HOST:PORT] [--play START,END] [--speed N]``:
the live page over a folder of history files (the monitor's ``--history`` folder, or any
``chaintension estimate`` outputs): pick a window and play it back; ``--play`` also plays a
window into the live views in a loop (a demonstration, or a load test, with no source).
For the page of a running monitor use ``chaintension monitor ... --http HOST:PORT``.
"""

from __future__ import annotations

import argparse
import asyncio
import signal
import sys

from ..errors import ChaintensionError
from ._common import positive_float, window

__all__ = ["add_parsers"]


async def _serve_history(args: argparse.Namespace) -> None:
    import xarray as xr

    from ..config import config_from_toml
    from ..live.auth import load_users
    from ..web import (
        Hub,
        Sessions,
        create_app,
        face_layout,
        history_files,
        parse_bind,
        publish_history,
        serve,
    )

    host, port = parse_bind(args.http)
    files = history_files(args.history)
    if not files:
        raise ChaintensionError(f"{args.history}: no history files (*.nc in the estimate "
                                f"layout)")
    with xr.open_dataset(files[0].path, engine="netcdf4") as ds:
        cfg = config_from_toml(ds.attrs["config"], source=f"{files[0].path} (config attribute)")
        pts = [int(p) for p in ds["sensor_point"].values if p >= 0] \
            if "sensor_point" in ds else []
        layout = face_layout(ds["position"].values, ds["strand"].values,
                             ds["contact_point"].values, sensor_points=pts,
                             breaking_force=cfg.chain.breaking_force,
                             levels={"warning": cfg.monitor.over_tension_warning,
                                     "alarm": cfg.monitor.over_tension_alarm},
                             name=cfg.name)
    hub = Hub(layout, rate_hz=12.0)
    users = load_users(cfg.monitor.users_file)
    app = create_app(hub, sessions=Sessions(users), history=args.history)
    tasks = [asyncio.create_task(serve(app, host, port))]
    if args.play:
        tasks.append(asyncio.create_task(publish_history(
            hub, files, args.play[0], args.play[1], speed=args.speed, loop=True)))
    print(f"page on http://{host}:{port}/ over {len(files)} history file(s)", file=sys.stderr,
          flush=True)
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    waiter = asyncio.create_task(stop.wait())
    done, _ = await asyncio.wait({waiter, *tasks}, return_when=asyncio.FIRST_COMPLETED)
    for t in (waiter, *tasks):
        t.cancel()
    for t in done:
        if t is not waiter and not t.cancelled() and t.exception() is not None:
            raise t.exception()


def _cmd_page(args: argparse.Namespace) -> int:
    asyncio.run(_serve_history(args))
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add this group's sub-commands to the ``chaintension`` parser."""
    p = sub.add_parser("page", help="serve the live page over history files (review, "
                                    "playback; no monitor needed)")
    p.add_argument("--history", required=True, metavar="DIR",
                   help="folder of history files (estimate layout)")
    p.add_argument("--http", default="127.0.0.1:8000", metavar="HOST:PORT",
                   help="where to listen (localhost unless told otherwise)")
    p.add_argument("--play", type=window, default=None, metavar="START,END",
                   help="also play this window (s) into the live views, in a loop")
    p.add_argument("--speed", type=positive_float, default=1.0, metavar="N",
                   help="playback speed for --play")
    p.set_defaults(handler=_cmd_page)
