"""The page as an output of the monitoring service (``chaintension monitor --http``).

:class:`WebOutput` follows :class:`chaintension.live.service.Output`: on ``start`` it lays
the face out from the monitor's model, serves the page (:func:`~chaintension.web.app.
create_app` with uvicorn, localhost unless told otherwise) and pumps the monitor's latest
snapshot into the :class:`~chaintension.web.hub.Hub` at its own rate (at least the page's 10
updates per second, whatever the monitor's ``publish_rate`` for OPC UA and MQTT).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging

from .alarms import BookBoard
from .app import create_app
from .auth import Sessions
from .frames import Sample, face_layout
from .hub import Hub
from .server import DEFAULT_BIND, is_loopback, serve

__all__ = ["WebOutput"]

log = logging.getLogger("chaintension.web")


class WebOutput:
    """Serve the live page for a :class:`chaintension.live.Monitor`.

    Parameters
    ----------
    host, port : str, int
        Where to listen (default 127.0.0.1:8000; a non-loopback host is logged).
    users : Users, optional
        Who may log in to acknowledge and shelve (default: the monitor's users).
    history : path, optional
        The history folder for playback (default: the monitor's).
    rate_hz : float
        Frames per second to the page.
    max_points : int
        Links per strand drawn (server-side decimation above it).
    """

    name = "http"

    def __init__(self, host: str = DEFAULT_BIND[0], port: int = DEFAULT_BIND[1], *,
                 users=None, history=None, rate_hz: float = 12.0, max_points: int = 800):
        self.host, self.port = host, int(port)
        self.users, self.history = users, history
        self.rate_hz, self.max_points = float(rate_hz), int(max_points)
        self.hub: Hub | None = None
        self._tasks: list[asyncio.Task] = []

    async def start(self, monitor) -> None:
        cfg, table = monitor.cfg, monitor.model.table
        m = cfg.monitor
        sensor_points = [int(s.split("_")[1]) for s in getattr(monitor.design.system, "names",
                                                                ()) if s.startswith("tension_")]
        layout = face_layout(table.contact_position, table.contact_strand, table.contact_origin,
                             sensor_points=sensor_points, breaking_force=cfg.chain.breaking_force,
                             levels={"warning": m.over_tension_warning,
                                     "alarm": m.over_tension_alarm},
                             name=cfg.name, max_points=self.max_points)
        self.hub = Hub(layout, rate_hz=self.rate_hz)
        board = BookBoard(monitor.alarms, layout, table.contact_position)
        users = self.users if self.users is not None else monitor.alarms.users
        history = self.history if self.history is not None else (
            monitor.history.directory if monitor.history is not None else None)
        app = create_app(self.hub, sessions=Sessions(users), alarms=board, history=history)
        if not is_loopback(self.host):
            log.warning("the page listens on %s, beyond this machine", self.host)
        started = asyncio.Event()
        self._tasks = [asyncio.create_task(serve(app, self.host, self.port, started=started)),
                       asyncio.create_task(self._pump(monitor))]
        waiter = asyncio.create_task(started.wait())
        done, _ = await asyncio.wait({waiter, self._tasks[0]},
                                     return_when=asyncio.FIRST_COMPLETED)
        if self._tasks[0] in done:  # the server failed to start (port taken, say)
            waiter.cancel()
            self._tasks[1].cancel()
            self._tasks[0].result()

    async def _pump(self, monitor) -> None:
        last = None
        while True:
            snap = monitor.snapshot()
            if snap is not None and snap.time != last:
                last = snap.time
                self.hub.publish(Sample(
                    time=snap.time, tension=snap.tension, tension_std=snap.tension_std,
                    sensor_fault={n: not bool(ok) for n, ok in zip(snap.sensors,
                                                                   snap.sensor_ok)},
                    speed=tuple(snap.speed), torque=tuple(snap.torque),
                    pretension=snap.pretension, resistance=tuple(snap.resistance)),
                    force=True)
            await asyncio.sleep(1.0 / self.rate_hz)

    async def publish(self, snap) -> None:
        """Nothing: the page pulls the latest snapshot at its own rate (:meth:`_pump`)."""

    async def stop(self) -> None:
        if self.hub is not None:
            self.hub.close()  # every page's feed ends before the server shuts down
            await asyncio.sleep(0.05)
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
