"""Source ``opcua:opc.tcp://HOST:PORT``: an asyncua client subscribed to a PLC's tags.

The tags are array variables holding a block of samples each (:mod:`.plc` serves them so);
a block is complete when every tag has a value with the same source time stamp, and its
sample times are the PLC's ``time`` tag: the source's clock, not the arrival. The tension
tags are those of the configured sensors (``[sensors] tension_points``), the rate the
configured one.

The client checks the connection every 0.25 s (asyncua's watchdog every 0.5 s); a lost
connection is retried with a doubling back-off (0.25 s to 8 s), the subscription made
again, and the stream time between the last sample before and the first after is
recorded as a gap (:attr:`SourceStats.gaps`). A value that cannot be read into a block
(wrong length, a time stamp missing, a group left incomplete by a newer one) is counted in
``stats.malformed`` and logged; it never stops the stream.
"""

from __future__ import annotations

import asyncio
import logging

import numpy as np
from asyncua import Client, ua

from ..errors import DataError
from ..io.sensors import SensorData, layout_from_config
from ._opcua import PLC_NAMESPACE, PLC_PREFIX, parse_endpoint, tags, to_wall
from .sources import SourceBlock, SourceStats

__all__ = ["OpcUaSource", "open_opcua"]

_log = logging.getLogger("chaintension.live.opcua")


class _Handler:
    def __init__(self, source: OpcUaSource) -> None:
        self.source = source

    def datachange_notification(self, node, val, data) -> None:
        self.source._take(node, val, data.monitored_item.Value.SourceTimestamp)


class OpcUaSource:
    """Samples from a PLC's OPC UA tags.

    Parameters
    ----------
    url : str
        ``opc.tcp://HOST:PORT``.
    points : sequence of int
        Contact points of the tension tags.
    rate : float, Hz
    user, password : str, optional
    connect_within : float, s
        Keep trying to reach the PLC this long at the start (it may still be starting).
    """

    def __init__(self, url: str, *, points, rate: float, user: str | None = None,
                 password: str | None = None, connect_within: float = 30.0) -> None:
        self.connect_within = float(connect_within)
        parse_endpoint(url)
        self.url = url
        self.name = f"opcua:{url}"
        self.points = tuple(int(p) for p in points)
        self.rate = float(rate)
        self.stats = SourceStats()
        self.user, self.password = user, password
        self._tags = tags(self.points)
        self._pending: dict = {}
        self._queue: asyncio.Queue = asyncio.Queue()
        self._node_tag: dict = {}
        self._closed = False
        self._client: Client | None = None
        self.ended = False
        self._last_time: float | None = None
        self._gap_from: float | None = None

    # the subscription handler runs in the client's task: gather values by time stamp
    def _take(self, node, val, stamp) -> None:
        tag = self._node_tag.get(node.nodeid)
        if tag == "end_of_run":
            if val:
                self.ended = True
                self._queue.put_nowait(None)
            return
        if val is None or (hasattr(val, "__len__") and len(val) == 0):
            return  # a tag before the PLC's first block
        try:
            wall = to_wall(stamp)
            values = np.asarray(val, dtype=float)
            if values.ndim != 1 or values.size == 0:
                raise DataError(f"tag {tag}: expected a non-empty array of numbers")
        except (DataError, TypeError, ValueError) as exc:
            self.stats.malformed += 1
            _log.warning("malformed OPC UA value skipped: %s", exc)
            return
        group = self._pending.setdefault(wall, {})
        group[tag] = values
        if len(group) == len(self._tags):
            del self._pending[wall]
            for older in [w for w in self._pending if w < wall]:
                self.stats.malformed += 1
                _log.warning("incomplete OPC UA block at %.3f dropped", older)
                del self._pending[older]
            self._emit(wall, group)

    def _emit(self, wall: float, group: dict) -> None:
        lengths = {v.size for v in group.values()}
        if len(lengths) != 1:
            self.stats.malformed += 1
            _log.warning("OPC UA block with tags of different lengths %s skipped",
                         sorted(lengths))
            return
        t = group["time"]
        if self._last_time is not None and t[0] <= self._last_time:
            return  # the current value again, on a new subscription: already taken
        if self._gap_from is not None:
            self.stats.gaps.append((self._gap_from, float(t[0])))
            self._gap_from = None
        self._last_time = float(t[-1])
        q = len(self.points)
        tension = np.column_stack([group[f"tension_{p}"] for p in self.points]) if q else \
            np.empty((t.size, 0))
        data = SensorData(time=t, points=np.array(self.points), tension=tension,
                          speed=np.column_stack([group["speed_head"], group["speed_tail"]]),
                          torque=np.column_stack([group["torque_head"],
                                                  group["torque_tail"]]))
        # when each sample was available: the block's stamp is its last sample's
        wall_each = wall - (t[-1] - t) if t.size > 1 else np.array([wall])
        self.stats.samples += t.size
        self._queue.put_nowait(SourceBlock(data=data, wall=np.asarray(wall_each)))

    async def _connect(self) -> None:
        client = Client(self.url, timeout=4, watchdog_intervall=0.5)
        if self.user:
            client.set_user(self.user)
            client.set_password(self.password or "")
        await client.connect()
        idx = await client.get_namespace_index(PLC_NAMESPACE)
        nodes = [client.get_node(ua.NodeId(PLC_PREFIX + tag, idx))
                 for tag in [*self._tags, "end_of_run"]]
        self._node_tag = {n.nodeid: tag for n, tag in zip(nodes, [*self._tags, "end_of_run"])}
        sub = await client.create_subscription(5, _Handler(self))
        # every write is a new block, even where its values repeat the last block's (a
        # constant torque): trigger on the time stamp too, and queue what a slow publish
        # cycle would otherwise overwrite
        trigger = ua.DataChangeFilter(Trigger=ua.DataChangeTrigger.StatusValueTimestamp)
        await sub._subscribe(nodes, ua.AttributeIds.Value, mfilter=trigger, queuesize=1000,
                             sampling_interval=0.0)
        self._client = client

    async def _watch(self) -> None:
        backoff = 0.25
        while not self._closed:
            if self._client is None:
                try:
                    await self._connect()
                    backoff = 0.25
                except (TimeoutError, OSError, ua.UaError) as exc:
                    _log.warning("OPC UA %s: %s; retry in %.2g s", self.url, exc, backoff)
                    await asyncio.sleep(backoff)
                    backoff = min(8.0, 2 * backoff)
                    continue
            await asyncio.sleep(0.25)
            try:
                await self._client.check_connection()
            except Exception:  # noqa: BLE001 - any failure means: reconnect
                _log.warning("OPC UA %s: connection lost at stream time %s s; reconnecting",
                             self.url, self._last_time)
                self.stats.reconnects += 1
                self._gap_from = self._last_time
                try:
                    await self._client.disconnect()
                except Exception:  # noqa: BLE001 - the connection is gone already
                    pass
                self._client = None

    async def blocks(self):
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.connect_within
        backoff = 0.25
        while True:
            try:
                await self._connect()
                break
            except (TimeoutError, OSError, ua.UaError) as exc:
                if loop.time() + backoff > deadline:
                    raise DataError(f"OPC UA source {self.url}: cannot connect within "
                                    f"{self.connect_within:g} s ({exc})") from None
                await asyncio.sleep(backoff)
                backoff = min(8.0, 2 * backoff)
        watcher = asyncio.create_task(self._watch())
        try:
            while not self._closed:
                blk = await self._queue.get()
                if blk is None:
                    return
                yield blk
        finally:
            watcher.cancel()
            await asyncio.gather(watcher, return_exceptions=True)

    async def close(self) -> None:
        self._closed = True
        self._queue.put_nowait(None)
        if self._client is not None:
            try:
                await self._client.disconnect()
            except Exception:  # noqa: BLE001 - closing a lost connection
                pass
            self._client = None


def open_opcua(where: str, *, cfg=None, **_: object) -> OpcUaSource:
    if cfg is None:
        raise DataError("the opcua source needs the conveyor configuration (its sensors)")
    layout = layout_from_config(cfg)
    return OpcUaSource(where, points=layout.points, rate=layout.rate)

