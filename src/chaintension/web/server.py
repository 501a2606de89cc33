"""Serving the page: uvicorn inside the caller's asyncio loop, localhost unless told otherwise.

:func:`parse_bind` reads ``HOST:PORT`` (the ``--http`` option); :func:`serve` runs the app
until cancelled; :func:`publish_history` is a producer that plays history files into a
:class:`~chaintension.web.hub.Hub` at a chosen pace (``chaintension page --history``).
"""

from __future__ import annotations

import asyncio
import ipaddress
import logging

import uvicorn

from ..errors import ConfigError
from .history import HistoryFile, window_samples
from .hub import Hub

__all__ = ["DEFAULT_BIND", "parse_bind", "publish_history", "serve"]

DEFAULT_BIND = ("127.0.0.1", 8000)


def parse_bind(text: str) -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port). ``HOST`` may be a name or an address.

    Raises
    ------
    ConfigError
        On a missing or bad port, or an empty host.
    """
    host, sep, port = str(text).rpartition(":")
    if not sep or not host:
        raise ConfigError(f"--http {text!r}: expected HOST:PORT, e.g. 127.0.0.1:8000")
    host = host.strip("[]")
    try:
        p = int(port)
    except ValueError:
        raise ConfigError(f"--http {text!r}: port {port!r} is not a number") from None
    if not 0 <= p <= 65535:
        raise ConfigError(f"--http {text!r}: port {p} is outside 0..65535")
    return host, p


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address or ``localhost``."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


async def serve(app, host: str = DEFAULT_BIND[0], port: int = DEFAULT_BIND[1], *,
                started: asyncio.Event | None = None) -> None:
    """Run ``app`` with uvicorn until cancelled; set ``started`` once it listens."""
    config = uvicorn.Config(app, host=host, port=port, log_level="warning", lifespan="off",
                            ws_ping_interval=20.0, ws_ping_timeout=20.0,
                            timeout_graceful_shutdown=2)
    server = uvicorn.Server(config)
    server.install_signal_handlers = lambda: None  # the caller owns the signals
    task = asyncio.create_task(server.serve())
    try:
        while not server.started:
            if task.done():
                task.result()  # raises the bind error
                raise ConfigError(f"the page's server did not start on {host}:{port}")
            await asyncio.sleep(0.02)
        logging.getLogger("chaintension.web").info("page on http://%s:%d/", host, port)
        if started is not None:
            started.set()
        await asyncio.shield(task)
    finally:
        # cancelled (or failed): a graceful shutdown closes the pages' connections first
        server.should_exit = True
        if not task.done():
            try:
                await asyncio.wait_for(asyncio.shield(task), timeout=5.0)
            except (TimeoutError, asyncio.CancelledError):
                task.cancel()


async def publish_history(hub: Hub, files: list[HistoryFile], start: float, end: float, *,
                          speed: float = 1.0, loop: bool = False) -> None:
    """Play the history window into ``hub`` at ``speed`` times real time (forever if loop)."""
    interval = speed / (2 * hub.rate_hz)  # twice the hub's rate: it decimates
    while True:
        for s in window_samples(files, start, end, interval=interval):
            hub.publish(s)
            await asyncio.sleep(interval / speed)
        if not loop:
            return
