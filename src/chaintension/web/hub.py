"""Fan-out of frames to the page's clients, with memory bounded whatever the clients do.

The producer (the monitor, or a history playback) calls :meth:`Hub.publish` with every
estimate sample; the hub builds at most ``rate_hz`` frames per second of wall time (server-
side decimation in time; :func:`chaintension.web.frames.face_frame` decimates along the
face) and offers each to every client's bounded queue. A slow client's queue drops its
oldest frame (the client sees fewer updates, the count is kept) and a client whose queue has
stayed full for ``stall_s`` is disconnected. The server's memory is therefore at most
``clients x queue_size`` frames, however slow or stuck a client is.

Written by hand because what it does (latest-value fan-out with per-client drop-oldest
queues) is a few lines over :class:`asyncio.Queue`; a message broker would add a process.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..errors import DataError
from .frames import FaceLayout, Sample, face_frame

__all__ = ["Client", "Hub", "MAX_WATCHED"]

#: Links a client may follow in its trend view at once.
MAX_WATCHED = 12


@dataclass(eq=False)
class Client:
    """One connected page: its bounded queue, the links it watches, what it missed."""

    id: int
    queue: asyncio.Queue
    watch: tuple = ()
    dropped: int = 0
    sent: int = 0
    full_since: float | None = None
    closed: asyncio.Event = field(default_factory=asyncio.Event)

    def offer(self, item, now: float, stall_s: float) -> None:
        """Queue ``item``; when full, drop the oldest. Close after ``stall_s`` full."""
        if self.queue.full():
            try:
                self.queue.get_nowait()
            except asyncio.QueueEmpty:  # pragma: no cover - raced by the sender
                pass
            self.dropped += 1
            if self.full_since is None:
                self.full_since = now
            elif now - self.full_since > stall_s:
                self.closed.set()
        else:
            self.full_since = None
        self.queue.put_nowait(item)


class Hub:
    """Latest-frame fan-out to clients (see the module docstring).

    Parameters
    ----------
    layout : FaceLayout
    rate_hz : float
        Frames per second of wall time, at most (at least 10 for the page's face view).
    queue_size : int
        Frames kept per client before the oldest is dropped.
    stall_s : float
        A client whose queue stays full this long is disconnected.
    alarms : callable, optional
        ``alarms() -> list[dict]``: the current alarm list, sent with every frame.
    clock : callable
        Wall clock, s (``time.monotonic``; tests pass their own).
    """

    def __init__(self, layout: FaceLayout, *, rate_hz: float = 10.0, queue_size: int = 4,
                 stall_s: float = 10.0, alarms: Callable[[], list] | None = None,
                 clock: Callable[[], float] = time.monotonic):
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise DataError(f"rate_hz = {rate_hz}: expected a positive number")
        if int(queue_size) < 1:
            raise DataError(f"queue_size = {queue_size}: expected at least 1")
        self.layout = layout
        self.rate_hz = float(rate_hz)
        self.queue_size = int(queue_size)
        self.stall_s = float(stall_s)
        self.alarms = alarms or (lambda: [])
        self.clock = clock
        self.clients: dict[int, Client] = {}
        self.closing = False
        self.frames = 0
        self.latest: tuple | None = None
        self._next = -math.inf
        self._ids = itertools.count(1)

    # ------------------------------------------------------------------ clients
    def connect(self) -> Client:
        """A new client, sent the latest frame at once when there is one."""
        c = Client(id=next(self._ids), queue=asyncio.Queue(maxsize=self.queue_size))
        if self.closing:
            c.closed.set()
            return c
        self.clients[c.id] = c
        if self.latest is not None:
            c.offer(self.latest, self.clock(), self.stall_s)
        return c

    def close(self) -> None:
        """End every client's feed (before the server shuts down: no handler is left
        waiting on a queue)."""
        self.closing = True
        for c in list(self.clients.values()):
            c.closed.set()

    def disconnect(self, client: Client) -> None:
        self.clients.pop(client.id, None)
        client.closed.set()

    def set_watch(self, client: Client, points) -> tuple:
        """Links the client's trend view follows (contact points in the layout)."""
        try:
            pts = [int(p) for p in points]
        except (TypeError, ValueError):
            raise DataError("watch: expected a list of contact points") from None
        known = [p for p in dict.fromkeys(pts) if self.layout.column_of(p) is not None]
        client.watch = tuple(known[:MAX_WATCHED])
        return client.watch

    # ------------------------------------------------------------------ producer
    def publish(self, sample: Sample, *, force: bool = False) -> bool:
        """Offer a sample; a frame is built at most ``rate_hz`` times per second.

        Returns True when a frame was built and queued for the clients.
        """
        now = self.clock()
        if not force and now < self._next - 1e-9:  # (clock rounding)
            return False
        self._next = now + 1.0 / self.rate_hz
        frame = face_frame(self.layout, sample)
        frame["alarms"] = list(self.alarms())
        item = (frame, np.asarray(sample.tension), np.asarray(sample.tension_std))
        self.latest = item
        self.frames += 1
        for c in list(self.clients.values()):
            c.offer(item, now, self.stall_s)
        return True

    def personalise(self, client: Client, item) -> dict:
        """The frame for one client: the shared frame plus the links it watches."""
        frame, tension, std = item
        if not client.watch:
            return frame
        watch = {}
        for p in client.watch:
            j = self.layout.column_of(p)
            v, s = float(tension[j]), float(std[j])
            watch[str(p)] = [round(v / 1e3, 3) if math.isfinite(v) else None,
                             round(s / 1e3, 3) if math.isfinite(s) else None]
        return {**frame, "watch": watch, "dropped": client.dropped}

    def stats(self) -> dict:
        """Clients, frames built, and per client frames sent and dropped."""
        return {"clients": len(self.clients), "frames": self.frames,
                "per_client": {c.id: {"sent": c.sent, "dropped": c.dropped,
                                      "queued": c.queue.qsize()}
                               for c in self.clients.values()}}
