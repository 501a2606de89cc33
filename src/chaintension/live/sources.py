"""Where the live samples come from: sources behind one protocol, chosen by the scheme.

A source yields :class:`SourceBlock`: a few consecutive samples as
:class:`chaintension.io.sensor_table.SensorData` (sample times from the source, in s) with the
wall-clock time each sample became available (``time.time()`` s), from which the service
measures the lag from a sample to its estimate. ``--source`` names one as
``SCHEME:WHERE`` and :data:`SOURCES` maps the scheme to its opener:

============  ============================================================================
``replay``    ``replay:FILE``: a sensor table (CSV or Parquet,
              :func:`chaintension.io.sensor_table.read_sensor_table`) played at its own pace
              times ``speed``; a sample is available at its time in the record over
              ``speed`` after the start
============  ============================================================================

``opcua:opc.tcp://HOST:PORT`` (:mod:`.opcua_source`) and ``mqtt://HOST:PORT/TOPIC``
(:mod:`.mqtt`) are imported when used.
"""

from __future__ import annotations

import asyncio
import importlib
import time as _time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ..errors import DataError
from ..io.sensor_table import SensorData, read_sensor_table

__all__ = ["SourceBlock", "Source", "SourceStats", "ReplaySource", "SOURCES", "open_source",
           "register_source", "slice_data"]


@dataclass(frozen=True, eq=False)
class SourceBlock:
    """Consecutive samples from a source.

    Attributes
    ----------
    data : SensorData
        ``b`` samples; ``data.time`` in s on the source's clock.
    wall : ndarray, (b,), s
        When each sample became available (``time.time()``; for a replay, when it was due).
    """

    data: SensorData
    wall: np.ndarray


@dataclass
class SourceStats:
    """What a source counts (the service reports it).

    Attributes
    ----------
    samples : int
    malformed : int
        Messages that could not be read (logged, skipped).
    reconnects : int
    gaps : list of (float, float)
        Stream time spans (s) with no samples, from a lost connection.
    """

    samples: int = 0
    malformed: int = 0
    reconnects: int = 0
    gaps: list = field(default_factory=list)


class Source(Protocol):
    """What the service needs from a source."""

    name: str
    stats: SourceStats
    points: tuple[int, ...]
    """Contact points of the tension channels, ascending (known before the first block)."""
    rate: float
    """Sample rate, Hz."""

    def blocks(self) -> AsyncIterator[SourceBlock]:
        """The samples, a block at a time, until the source ends or :meth:`close`."""
        ...

    async def close(self) -> None: ...


def slice_data(data: SensorData, a: int, b: int) -> SensorData:
    """Rows ``a .. b - 1`` of ``data`` (views, no copy: :meth:`SensorData.rows`)."""
    return data.rows(a, b)


class ReplaySource:
    """A sensor table played back at ``speed`` times its own pace.

    Parameters
    ----------
    data : SensorData
    speed : float
        ``inf``: as fast as the service takes the samples.
    block : float, s
        Stream time per block.
    name : str

    Raises
    ------
    DataError
        If ``speed`` or ``block`` is not > 0.
    """

    def __init__(self, data: SensorData, *, speed: float = 1.0, block: float = 0.02,
                 name: str = "replay") -> None:
        if not (isinstance(speed, (int, float)) and speed > 0):
            raise DataError(f"replay speed = {speed!r}: expected a number > 0")
        if not (isinstance(block, (int, float)) and np.isfinite(block) and block > 0):
            raise DataError(f"replay block = {block!r}: expected a number of s > 0")
        self.data = data
        self.speed = float(speed)
        self.block = float(block)
        self.name = name
        self.stats = SourceStats()
        self.points = tuple(int(p) for p in data.points)
        self.rate = 1.0 / data.dt
        self._closed = False

    async def blocks(self) -> AsyncIterator[SourceBlock]:
        t = self.data.time
        t0 = float(t[0])
        start = _time.time()
        # block k holds the samples of [t0 + k block, t0 + (k + 1) block), half a sample
        # interval early so that float steps do not move a sample across an edge
        half = 0.5 / self.rate
        count = int(np.floor((t[-1] - t0) / self.block)) + 2
        edges = np.searchsorted(t, t0 + np.arange(count) * self.block - half, side="left")
        edges = np.unique(np.append(edges, t.size))
        for a, b in zip(edges[:-1], edges[1:]):
            if self._closed:
                return
            due = start + (t[a:b] - t0) / self.speed
            wait = float(due[-1]) - _time.time()
            if wait > 0:
                await asyncio.sleep(wait)
            else:
                await asyncio.sleep(0)  # let the service run between blocks
            self.stats.samples += int(b - a)
            yield SourceBlock(data=slice_data(self.data, int(a), int(b)), wall=due)

    async def close(self) -> None:
        self._closed = True


def _open_replay(where: str, *, n_contacts: int, speed: float, block: float,
                 **_: object) -> ReplaySource:
    data = read_sensor_table(where, n_contacts=n_contacts)
    return ReplaySource(data, speed=speed, block=block, name=f"replay:{where}")


#: Scheme -> opener ``(where, *, n_contacts, speed, block, cfg) -> Source``, or where to
#: import it from (``"module:name"``, so that the optional OPC UA and MQTT clients load only
#: when their scheme is used).
SOURCES: dict[str, Callable[..., Source] | str] = {
    "replay": _open_replay,
    "opcua": "chaintension.live.opcua_source:open_opcua",
    "mqtt": "chaintension.live.mqtt:open_mqtt",
    "mqtts": "chaintension.live.mqtt:open_mqtt",
}


def register_source(scheme: str, opener: Callable[..., Source]) -> None:
    """Add a source scheme (its module calls this when imported)."""
    SOURCES[scheme] = opener


def open_source(spec: str, *, n_contacts: int, speed: float = 1.0, block: float = 0.02,
                cfg=None) -> Source:
    """Open the source that ``spec`` (``SCHEME:WHERE``) names.

    Raises
    ------
    DataError
        On an unknown scheme or a spec without one, or what the opener raises.
    """
    scheme, sep, where = spec.partition(":")
    if not sep or not where:
        raise DataError(f"source {spec!r}: expected SCHEME:WHERE with a scheme of "
                        f"{', '.join(SOURCES)}")
    if scheme not in SOURCES:
        raise DataError(f"source {spec!r}: unknown scheme {scheme!r}; expected one of "
                        f"{', '.join(SOURCES)}")
    opener = SOURCES[scheme]
    if isinstance(opener, str):
        module, _, attr = opener.partition(":")
        try:
            opener = getattr(importlib.import_module(module), attr)
        except ImportError as exc:
            raise DataError(f"source {spec!r} needs the live extra: pip install "
                            f"'chaintension[live]' ({exc})") from None
    return opener(where, n_contacts=n_contacts, speed=speed, block=block, cfg=cfg, spec=spec)
