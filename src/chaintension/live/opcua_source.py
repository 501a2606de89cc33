"""Source ``opcua:opc.tcp://HOST:PORT``: an asyncua client subscribed to a PLC's tags.

The tags are array variables holding a block of samples each (:mod:`.plc` serves them so);
a block is complete when every tag has a value with the same source time stamp, and its
sample times are the PLC's ``time`` tag: the source's clock, not the arrival. The tension
tags are those of the configured sensors (``[sensors] tension_points``), the rate the
configured one. Where each tag is on the PLC is the node map (``[monitor] opcua_nodes``,
tag -> node id); a tag it does not list is where ``chaintension plc`` serves it
(``nsu=urn:chaintension:plc;s=PLC.<tag>``). A node the server does not have is one error
line at the start; ``end_of_run`` is optional on a PLC that is not ``chaintension plc``.

With ``[monitor] opcua_security`` the client connects through the server's Basic256Sha256
SignAndEncrypt endpoint with the configured certificate, and logs in as ``opcua_user``
(:mod:`chaintension.live.opcua_security`). A server that refuses the login, the policy or
the certificate is one error line at once (retrying cannot help); no password is logged.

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
from ..io.layout import layout_from_config
from ..io.sensor_table import SensorData
from ._opcua import PLC_NAMESPACE, PLC_PREFIX, parse_endpoint, split_node_id, tags, to_wall
from .opcua_security import OpcUaSecurity, refusal, secure_client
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
    security : OpcUaSecurity, optional
        Policy, certificates and login (default: none, anonymous).
    nodes : mapping of str to str, optional
        Node ids (string form, ``ns=<index>`` or ``nsu=<uri>``) by tag; the others are
        where ``chaintension plc`` serves them.
    connect_within : float, s
        Keep trying to reach the PLC this long at the start (it may still be starting).
    """

    def __init__(self, url: str, *, points, rate: float,
                 security: OpcUaSecurity | None = None, nodes=None,
                 connect_within: float = 30.0) -> None:
        self.connect_within = float(connect_within)
        parse_endpoint(url)
        self.url = url
        self.name = f"opcua:{url}"
        self.points = tuple(int(p) for p in points)
        self.rate = float(rate)
        self.stats = SourceStats()
        self.security = security
        self.nodes = dict(nodes or {})
        self._tags = tags(self.points)
        unknown = sorted(set(self.nodes) - {*self._tags, "end_of_run"})
        if unknown:
            raise DataError(f"monitor.opcua_nodes.{unknown[0]}: no such tag for these sensors "
                            f"(tension tags: {', '.join(t for t in self._tags if 'tension' in t)})")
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

    async def _node_ids(self, client: Client) -> dict:
        """Each tag's node id on the server (``end_of_run`` left out where it has none)."""
        ns_index: dict[str, int] = {}

        async def index(uri: str) -> int:
            if uri not in ns_index:
                try:
                    ns_index[uri] = await client.get_namespace_index(uri)
                except ValueError:
                    raise DataError(f"OPC UA source {self.url}: the server has no namespace "
                                    f"{uri!r}") from None
            return ns_index[uri]

        out = {}
        for tag in [*self._tags, "end_of_run"]:
            text = self.nodes.get(tag)
            if text is None:
                try:
                    out[tag] = ua.NodeId(PLC_PREFIX + tag, await index(PLC_NAMESPACE))
                except DataError:
                    if tag == "end_of_run":
                        continue
                    raise
                continue
            uri, ns, rest = split_node_id(text)
            if uri is not None:
                ns = await index(uri)
            out[tag] = ua.NodeId.from_string(f"ns={ns};{rest}")
        # every node must be there: one line now rather than silent tags later
        results = await client.uaclient.read(ua.ReadParameters(NodesToRead=[
            ua.ReadValueId(NodeId=nid, AttributeId=ua.AttributeIds.NodeClass)
            for nid in out.values()]))
        for (tag, nid), res in zip(list(out.items()), results):
            if not res.StatusCode.is_good():
                if tag == "end_of_run" and tag not in self.nodes:
                    del out[tag]
                    continue
                raise DataError(f"OPC UA source {self.url}: tag {tag} at node "
                                f"{nid.to_string()!r}: {res.StatusCode.name}")
        return out

    async def _connect(self) -> None:
        client = Client(self.url, timeout=4, watchdog_intervall=0.5)
        await secure_client(client, self.security)
        await client.connect()
        try:
            ids = await self._node_ids(client)
        except BaseException:
            await client.disconnect()
            raise
        nodes = [client.get_node(nid) for nid in ids.values()]
        self._node_tag = {n.nodeid: tag for n, tag in zip(nodes, ids)}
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
                except (TimeoutError, OSError, ua.UaError, DataError) as exc:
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

    async def connect(self) -> None:
        """Connect and subscribe, trying for ``connect_within`` s (the PLC may be starting).

        Raises
        ------
        DataError
            The server refused the login, the policy or the certificate (at once), or could
            not be reached in time, or lacks a node of the map.
        """
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.connect_within
        backoff = 0.25
        while True:
            try:
                await self._connect()
                return
            except (TimeoutError, OSError, ua.UaError) as exc:
                why = refusal(exc)
                if why is not None:
                    raise DataError(f"OPC UA source {self.url}: refused: {why}") from None
                if loop.time() + backoff > deadline:
                    raise DataError(f"OPC UA source {self.url}: cannot connect within "
                                    f"{self.connect_within:g} s ({exc})") from None
                await asyncio.sleep(backoff)
                backoff = min(8.0, 2 * backoff)

    async def blocks(self):
        if self._client is None:
            await self.connect()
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
    return OpcUaSource(where, points=layout.points, rate=layout.rate,
                       security=OpcUaSecurity.from_config(cfg),
                       nodes=dict(cfg.monitor.opcua_nodes))

