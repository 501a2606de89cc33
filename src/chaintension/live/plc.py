"""A PLC to test against: a simulated run served as an OPC UA server at real-time pace.

:func:`plc_data` simulates any plant of the registry (the configuration's
``[[scenario]]`` events included) and samples it as the configured sensors would;
:class:`PlcServer` serves it: every channel (``tension_<i>``, ``speed_head``, ...,
``torque_tail``, and ``time``) is one array variable of the ``PLC`` object holding the
latest block of samples, all written with the same source time stamp (when the block's
last sample was due); ``end_of_run`` becomes true after the last block. A node map
(``[monitor] opcua_nodes``) puts tags at other node ids, as a vendor's PLC would. With it the
whole product runs on one machine: ``chaintension plc`` -> ``chaintension monitor
--source opcua:...``.
"""

from __future__ import annotations

import asyncio
import time as _time

import numpy as np
from asyncua import Server, ua

from ..config import ConveyorConfig
from ..errors import DataError
from ..io.layout import layout_from_config
from ..io.sensor_table import SensorData
from ..io.sensors import synthesize
from ..model.chain import build_model
from ..simulation.run import simulate
from ._opcua import PLC_NAMESPACE, PLC_PREFIX, split_node_id, tags, to_datetime
from .auth import Users
from .opcua_security import OpcUaSecurity, new_server

__all__ = ["PlcServer", "plc_data"]


def plc_data(cfg: ConveyorConfig, *, duration: float, plant: str = "lumped",
             seed: int = 0) -> SensorData:
    """The sensor readings of a simulated run of ``cfg`` (its sensors, rate and noise).

    Parameters
    ----------
    cfg : ConveyorConfig
    duration : float, s
    plant : str
        A key of :data:`chaintension.simulation.plants.PLANTS`.
    seed : int
        Of the sensor noise.
    """
    model = build_model(cfg)
    truth = simulate(model, duration=duration, plant=plant,
                     sample_rate=cfg.sensors.rate).to_xarray()
    return synthesize(truth, layout_from_config(cfg), rng=np.random.default_rng(seed))


class PlcServer:
    """Serve ``data`` over OPC UA at ``speed`` times real time.

    Parameters
    ----------
    data : SensorData
    host : str
    port : int
    block : float, s
        Stream time per update of the tags.
    speed : float
    security : OpcUaSecurity, optional
        Security policy and certificates (default: none).
    users : Users, optional
        Who may open a session; with users, anonymous sessions are refused.
    nodes : mapping of str to str, optional
        Node ids by tag (``[monitor] opcua_nodes``); the others are ``PLC.<tag>``.
    """

    def __init__(self, data: SensorData, *, host: str = "127.0.0.1", port: int = 4840,
                 block: float = 0.02, speed: float = 1.0,
                 security: OpcUaSecurity | None = None, users: Users | None = None,
                 nodes=None) -> None:
        if not speed > 0 or not block > 0:
            raise DataError(f"plc: speed = {speed!r} and block = {block!r} must be > 0")
        self.data, self.host, self.port = data, host, int(port)
        self.block, self.speed = float(block), float(speed)
        self.url = f"opc.tcp://{host}:{self.port}"
        self.security, self.users = security, users
        self.nodes = dict(nodes or {})
        self.blocks_sent = 0
        self._server: Server | None = None
        self._nodes: dict = {}

    async def start(self) -> None:
        """Bind the port and build the address space (no samples yet)."""
        server = await new_server(self.url, "chaintension PLC", self.security, self.users)
        idx = await server.register_namespace(PLC_NAMESPACE)
        obj = await server.nodes.objects.add_object(ua.NodeId("PLC", idx), "PLC")

        async def node_id(tag: str) -> ua.NodeId:
            text = self.nodes.get(tag)
            if text is None:
                return ua.NodeId(PLC_PREFIX + tag, idx)
            uri, ns, rest = split_node_id(text)
            if uri is not None:
                ns = await server.register_namespace(uri)
            while len(await server.get_namespace_array()) <= ns:  # ns=N of a vendor's PLC
                await server.register_namespace(
                    f"{PLC_NAMESPACE}:{len(await server.get_namespace_array())}")
            return ua.NodeId.from_string(f"ns={ns};{rest}")

        for tag in [*tags(self.data.points), "end_of_run"]:
            value = False if tag == "end_of_run" else ua.Variant([], ua.VariantType.Double)
            nid = await node_id(tag)
            try:
                self._nodes[tag] = await obj.add_variable(nid, tag, value)
            except ua.UaStatusCodeError as exc:
                raise DataError(f"plc: tag {tag} at node {nid.to_string()!r}: "
                                f"{type(exc).__name__}") from None
        self._nodes["rate"] = await obj.add_variable(
            ua.NodeId(PLC_PREFIX + "rate", idx), "rate", 1.0 / self.data.dt)
        try:
            await server.start()
        except OSError as exc:
            raise DataError(f"plc: cannot listen on {self.url}: {exc.strerror or exc}") \
                from None
        self._server = server

    async def play(self, *, end: bool = True) -> None:
        """Play the record once, block by block, at its pace over ``speed``; then set
        ``end_of_run`` (unless ``end`` is false: another server goes on with the run)."""
        d = self.data
        t = d.time
        columns = [d.time[:, None], d.tension, d.speed, d.torque]
        table = np.hstack(columns)  # (T, tags)
        names = tags(d.points)
        n_per = max(1, int(round(self.block / d.dt)))
        start = _time.time()
        for a in range(0, t.size, n_per):
            b = min(t.size, a + n_per)
            due = start + (t[b - 1] - t[0]) / self.speed
            wait = due - _time.time()
            if wait > 0:
                await asyncio.sleep(wait)
            stamp = to_datetime(due)
            for j, tag in enumerate(names):
                dv = ua.DataValue(ua.Variant(table[a:b, j].tolist(), ua.VariantType.Double),
                                  SourceTimestamp=stamp, ServerTimestamp=stamp)
                await self._server.write_attribute_value(self._nodes[tag].nodeid, dv)
            self.blocks_sent += 1
        if end:
            await self._nodes["end_of_run"].write_value(True)

    async def stop(self) -> None:
        if self._server is not None:
            await self._server.stop()
            self._server = None
