"""MQTT: source ``mqtt://HOST:PORT/TOPIC`` and the published topics (aiomqtt, paho-mqtt 2).

**Source.** Each message on ``TOPIC`` is JSON with the sensor table's columns
(:mod:`chaintension.io.sensors`): one sample (``{"time": 0.001, "tension_0": 50172.8, ...,
"torque_tail": 94.85}``) or a compact batch of samples, every column a list of the same
length (``{"time": [...], "tension_0": [...], ...}``); ``null`` is a missing sample. The
tension columns are those of the configured sensors; sample times are the message's
``time``, the availability its arrival. A message that cannot be read (not JSON, a
column missing or of another length, a time not after the last) is counted in
``stats.malformed`` and logged, never fatal. A lost broker is retried with a doubling
back-off (0.25 s to 8 s), the topic subscribed again, and the stream time between the last
sample before and the first after is recorded as a gap.

**Output.** ``--publish mqtt://HOST:PORT/PREFIX`` publishes, at ``[monitor] publish_rate``,
``PREFIX/estimate`` (the snapshot: tension and 1 sigma at every contact point, maxima and
minima with positions, pretension, resistances, sensor health, lag) and ``PREFIX/alarms``
(every alarm's state), as JSON; it reconnects the same way and skips snapshots while the
broker is away (the history keeps them all).
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import time as _time
from urllib.parse import urlsplit

import aiomqtt
import numpy as np

from ..errors import DataError
from ..io.sensors import SensorData, layout_from_config
from .sources import SourceBlock, SourceStats

__all__ = ["MqttOutput", "MqttSource", "open_mqtt", "parse_mqtt_url", "decode_samples"]

_log = logging.getLogger("chaintension.live.mqtt")
_MIN_BACKOFF, _MAX_BACKOFF = 0.25, 8.0


def parse_mqtt_url(url: str) -> tuple[str, int, str]:
    """``mqtt://HOST:PORT/TOPIC`` -> ``(host, port, topic)``.

    Raises
    ------
    DataError
        Another scheme, no host or topic, or a bad port.
    """
    parts = urlsplit(url)
    try:
        port = parts.port or 1883
    except ValueError:
        port = -1
    topic = parts.path.lstrip("/")
    if parts.scheme != "mqtt" or not parts.hostname or not topic or not 0 < port < 65536:
        raise DataError(f"MQTT {url!r}: expected mqtt://HOST:PORT/TOPIC")
    return parts.hostname, port, topic


def decode_samples(payload: bytes, points) -> dict:
    """The columns of one message as float arrays of equal length.

    Raises
    ------
    DataError
        Not JSON, not an object, a column missing, or columns of different lengths.
    """
    try:
        doc = json.loads(payload)
    except (ValueError, UnicodeDecodeError) as exc:
        raise DataError(f"not JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise DataError("expected a JSON object of columns")
    names = ["time", *[f"tension_{p}" for p in points], "speed_head", "speed_tail",
             "torque_head", "torque_tail"]
    cols = {}
    for name in names:
        if name not in doc:
            raise DataError(f"column {name!r} is missing")
        try:
            cols[name] = np.atleast_1d(np.asarray(
                [math.nan if v is None else v for v in np.atleast_1d(doc[name]).tolist()],
                dtype=float))
        except (TypeError, ValueError):
            raise DataError(f"column {name!r} is not numbers") from None
    if len({c.size for c in cols.values()}) != 1:
        raise DataError("columns of different lengths")
    t = cols["time"]
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise DataError("time must be finite and increasing")
    return cols


class MqttSource:
    """Samples from an MQTT topic (see the module docstring).

    Parameters
    ----------
    url : str
        ``mqtt://HOST:PORT/TOPIC``.
    points : sequence of int
    rate : float, Hz
    username, password : str, optional
    """

    def __init__(self, url: str, *, points, rate: float, username: str | None = None,
                 password: str | None = None) -> None:
        self.host, self.port, self.topic = parse_mqtt_url(url)
        self.name = url
        self.points = tuple(int(p) for p in points)
        self.rate = float(rate)
        self.stats = SourceStats()
        self._auth = {"username": username, "password": password}
        self._closed = False
        self._last: float | None = None
        self._lost_at: float | None = None
        #: Set while subscribed to the topic.
        self.subscribed = asyncio.Event()

    def _block(self, payload: bytes, wall: float) -> SourceBlock | None:
        try:
            c = decode_samples(payload, self.points)
        except DataError as exc:
            self.stats.malformed += 1
            _log.warning("MQTT %s: malformed message skipped: %s", self.topic, exc)
            return None
        t = c["time"]
        if self._last is not None and t[0] <= self._last:
            self.stats.malformed += 1
            _log.warning("MQTT %s: time %.6g s not after %.6g s: skipped", self.topic,
                         float(t[0]), self._last)
            return None
        if self._lost_at is not None:
            self.stats.gaps.append((self._lost_at, float(t[0])))
            self._lost_at = None
        self._last = float(t[-1])
        self.stats.samples += t.size
        tension = np.column_stack([c[f"tension_{p}"] for p in self.points])
        data = SensorData(time=t, points=np.array(self.points), tension=tension,
                          speed=np.column_stack([c["speed_head"], c["speed_tail"]]),
                          torque=np.column_stack([c["torque_head"], c["torque_tail"]]))
        return SourceBlock(data=data, wall=np.full(t.size, wall))

    async def blocks(self):
        backoff = _MIN_BACKOFF
        while not self._closed:
            try:
                async with aiomqtt.Client(self.host, self.port, **self._auth) as client:
                    await client.subscribe(self.topic, qos=1)
                    self.subscribed.set()
                    backoff = _MIN_BACKOFF
                    async for message in client.messages:
                        blk = self._block(message.payload, _time.time())
                        if blk is not None:
                            yield blk
                        if self._closed:
                            return
            except aiomqtt.MqttError as exc:
                self.subscribed.clear()
                if self._closed:
                    return
                if self._lost_at is None:
                    self._lost_at = self._last if self._last is not None else math.nan
                self.stats.reconnects += 1
                _log.warning("MQTT %s:%d: %s; retry in %.2g s", self.host, self.port, exc,
                             backoff)
                await asyncio.sleep(backoff)
                backoff = min(_MAX_BACKOFF, 2 * backoff)

    async def close(self) -> None:
        self._closed = True


def open_mqtt(where: str, *, cfg=None, spec: str = "", **_: object) -> MqttSource:
    if cfg is None:
        raise DataError("the mqtt source needs the conveyor configuration (its sensors)")
    layout = layout_from_config(cfg)
    return MqttSource(spec or f"mqtt:{where}", points=layout.points, rate=layout.rate)


class MqttOutput:
    """Publish snapshots and alarms as JSON under ``PREFIX/`` (see the module docstring)."""

    name = "mqtt"

    def __init__(self, url: str, *, username: str | None = None,
                 password: str | None = None) -> None:
        self.host, self.port, self.prefix = parse_mqtt_url(url)
        self._auth = {"username": username, "password": password}
        self._client: aiomqtt.Client | None = None
        self._task = None
        self._latest = None
        self._wake = asyncio.Event()
        self._closed = False
        self.published = 0
        self.reconnects = 0

    async def start(self, monitor) -> None:
        self.monitor = monitor
        self._task = asyncio.create_task(self._run())

    async def _run(self) -> None:
        backoff = _MIN_BACKOFF
        while not self._closed:
            try:
                async with aiomqtt.Client(self.host, self.port, **self._auth) as client:
                    backoff = _MIN_BACKOFF
                    while not self._closed:
                        await self._wake.wait()
                        self._wake.clear()
                        snap, self._latest = self._latest, None
                        if snap is None:
                            continue
                        await client.publish(f"{self.prefix}/estimate",
                                             json.dumps(snap.as_dict()), qos=0)
                        await client.publish(f"{self.prefix}/alarms",
                                             json.dumps(self.monitor.alarms.as_list()), qos=0)
                        self.published += 1
            except aiomqtt.MqttError as exc:
                self.reconnects += 1
                _log.warning("MQTT output %s:%d: %s; retry in %.2g s", self.host, self.port,
                             exc, backoff)
                await asyncio.sleep(backoff)
                backoff = min(_MAX_BACKOFF, 2 * backoff)

    async def publish(self, snap) -> None:
        self._latest = snap  # the newest wins: the output is decimated, never a backlog
        self._wake.set()

    async def stop(self) -> None:
        # the last snapshot goes out before the connection closes
        for _ in range(50):
            if self._latest is None:
                break
            await asyncio.sleep(0.02)
        self._closed = True
        self._wake.set()
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
