"""The monitor's OPC UA server: an armoured face conveyor object with the tension map.

Under ``Objects`` the server has ``ArmouredFaceConveyor`` (namespace
``urn:chaintension:monitor``). Where OPC 40563-2 (OPC UA for Mining, armoured face
conveyor, 2022) applies, its names are used: ``State`` (``Running`` / ``Stopped``),
``Direction`` (1 forward, -1 reverse, 0 stopped), ``LoadPercent`` (drive load, % of the
rated torque). It is extended with (one array variable for the whole loop, not a node per
link):

=========================  ================================================================
``Tension``                Double[n], N, the estimate at every contact point
``TensionSigma``           Double[n], N, its 1 sigma
``ContactPosition``        Double[n], m along the loop from the head
``MaxTension``, ``MaxTensionPosition``, ``MaxTensionShare``   N, m, share of breaking force
``MinTension``, ``MinTensionPosition``                        N, m
``Pretension``             N
``StrandResistance``       Double[2], resistance factors of the return, carrying strands
``SensorNames``, ``SensorHealthy``   String[p], Boolean[p]
``StreamTime``, ``Lag``    s
=========================  ================================================================

Every alarm is an ``AlarmConditionType`` event emitted by the conveyor object on each
change of state (``ConditionName``, ``Message``, ``Severity``, ``ActiveState/Id``,
``AckedState/Id``, ``Retain``), and a folder ``Alarms/<name>`` of variables (``State``,
``Active``, ``Time``, ``Value``, ``Limit``, ``Position``) for clients without events. The
method ``Acknowledge(alarm, user, password)`` acknowledges (``all`` for every alarm) and
needs a user of the users file (:mod:`chaintension.live.auth`); a wrong one is refused
with ``BadUserAccessDenied``. The server listens on ``[monitor] host`` (localhost by
default); with ``[monitor] opcua_security`` it offers only a Basic256Sha256
SignAndEncrypt endpoint, and with users only they may open a session
(:mod:`chaintension.live.opcua_security`).
"""

from __future__ import annotations

import asyncio
import math

from asyncua import Server, ua

from ..errors import DataError
from ._opcua import MONITOR_NAMESPACE, parse_endpoint
from .alarms import AlarmError
from .auth import Users
from .opcua_security import OpcUaSecurity, new_server

__all__ = ["OpcUaOutput", "acknowledge_remote"]

_SCALARS = {"MaxTension": "max_tension", "MaxTensionPosition": "max_position",
            "MaxTensionShare": "max_share", "MinTension": "min_tension",
            "MinTensionPosition": "min_position", "Pretension": "pretension",
            "LoadPercent": "load_percent", "StreamTime": "time", "Lag": "lag"}


class OpcUaOutput:
    """Serve the monitor's snapshots and alarms over OPC UA.

    Parameters
    ----------
    url : str
        ``opc.tcp://HOST:PORT`` to listen on.
    security : OpcUaSecurity, optional
        Security policy and certificates (default: none).
    users : Users, optional
        Who may open a session; when it has users, anonymous sessions are refused
        (default: anyone).
    """

    name = "opcua"

    def __init__(self, url: str, *, security: OpcUaSecurity | None = None,
                 users: Users | None = None) -> None:
        self.host, self.port = parse_endpoint(url)
        self.security, self.users = security, users
        self.url = f"opc.tcp://{self.host}:{self.port}"
        self._server: Server | None = None
        self._vars: dict = {}
        self._alarm_vars: dict = {}
        self._events: asyncio.Queue = asyncio.Queue()
        self._task = None
        self.published = 0

    async def start(self, monitor) -> None:
        self.monitor = monitor
        server = await new_server(self.url, "chaintension monitor", self.security, self.users)
        idx = await server.register_namespace(MONITOR_NAMESPACE)
        afc = await server.nodes.objects.add_object(ua.NodeId("ArmouredFaceConveyor", idx),
                                                    "ArmouredFaceConveyor")
        n = monitor.model.n
        p = len(monitor.design.system.names)

        async def var(name, value, vtype):
            node = await afc.add_variable(ua.NodeId(f"AFC.{name}", idx), name,
                                          ua.Variant(value, vtype))
            self._vars[name] = (node, vtype)
            return node

        await var("State", "Stopped", ua.VariantType.String)
        await var("Direction", 0, ua.VariantType.Int32)
        await var("Tension", [0.0] * n, ua.VariantType.Double)
        await var("TensionSigma", [0.0] * n, ua.VariantType.Double)
        pos = await var("ContactPosition",
                        [float(x) for x in monitor.model.table.contact_position],
                        ua.VariantType.Double)
        del pos
        for name in _SCALARS:
            await var(name, 0.0, ua.VariantType.Double)
        await var("StrandResistance", [1.0, 1.0], ua.VariantType.Double)
        await var("SensorNames", list(monitor.design.system.names), ua.VariantType.String)
        await var("SensorHealthy", [True] * p, ua.VariantType.Boolean)
        folder = await afc.add_folder(ua.NodeId("AFC.Alarms", idx), "Alarms")
        for name, spec in monitor.alarms.specs.items():
            obj = await folder.add_object(ua.NodeId(f"AFC.Alarms.{name}", idx), name)
            nodes = {}
            for key, value, vtype in [("State", "NORMAL", ua.VariantType.String),
                                      ("Active", False, ua.VariantType.Boolean),
                                      ("Time", math.nan, ua.VariantType.Double),
                                      ("Value", math.nan, ua.VariantType.Double),
                                      ("Limit", float(spec.limit), ua.VariantType.Double),
                                      ("Position", math.nan, ua.VariantType.Double)]:
                nodes[key] = (await obj.add_variable(
                    ua.NodeId(f"AFC.Alarms.{name}.{key}", idx), key,
                    ua.Variant(value, vtype)), vtype)
            self._alarm_vars[name] = nodes
        book = monitor.alarms

        def acknowledge(parent, alarm, user, password):
            # arguments arrive as Variants; a refusal is the call's status code
            try:
                st = book.acknowledge(str(alarm.Value), str(user.Value), str(password.Value))
            except AlarmError as exc:
                return ua.StatusCode(ua.StatusCodes.BadUserAccessDenied if "password" in str(exc)
                                     else ua.StatusCodes.BadInvalidArgument)
            return [ua.Variant(st.state if st is not None else "NORMAL",
                               ua.VariantType.String)]

        await afc.add_method(ua.NodeId("AFC.Acknowledge", idx), "Acknowledge", acknowledge,
                             [ua.VariantType.String] * 3, [ua.VariantType.String])
        await afc.set_event_notifier([ua.EventNotifier.SubscribeToEvents])
        self._evgen = await server.get_event_generator(ua.ObjectIds.AlarmConditionType, afc)
        loop = asyncio.get_running_loop()
        # state changes come from the estimator thread: hand them to this loop
        book.subscribe(lambda ev: loop.call_soon_threadsafe(self._events.put_nowait, ev))
        try:
            await server.start()
        except OSError as exc:
            raise DataError(f"OPC UA server: cannot listen on {self.url}: "
                            f"{exc.strerror or exc}") from None
        self._server = server
        self._task = asyncio.create_task(self._send_events())

    async def _write(self, node_vtype, value) -> None:
        node, vtype = node_vtype
        await self._server.write_attribute_value(node.nodeid, ua.DataValue(
            ua.Variant(value, vtype)))

    async def _send_events(self) -> None:
        while True:
            ev = await self._events.get()
            st = ev.state
            nodes = self._alarm_vars[ev.name]
            await self._write(nodes["State"], st.state)
            await self._write(nodes["Active"], bool(st.active))
            await self._write(nodes["Time"], float(st.time))
            await self._write(nodes["Value"], float(st.value))
            await self._write(nodes["Position"], float(st.position))
            spec = self.monitor.alarms.specs[ev.name]
            e = self._evgen.event
            e.ConditionName = ev.name
            e.SourceName = "ArmouredFaceConveyor"
            e.Message = ua.LocalizedText(
                f"{spec.message}: {st.state} at {ev.time:.3f} s, value {st.value:.4g} "
                f"(limit {st.limit:.4g}), position {st.position:.2f} m")
            e.Severity = int(spec.severity)
            e.Retain = st.state != "NORMAL"
            setattr(e, "ActiveState/Id", bool(st.active))
            setattr(e, "AckedState/Id", st.state not in ("UNACK", "RTNUN"))
            e.ActiveState = ua.LocalizedText("Active" if st.active else "Inactive")
            await self._evgen.trigger()

    async def publish(self, snap) -> None:
        if self._server is None:
            return
        v = self._vars
        await self._write(v["State"], "Running" if snap.running else "Stopped")
        await self._write(v["Direction"], int(snap.direction))
        await self._write(v["Tension"], [float(x) for x in snap.tension])
        await self._write(v["TensionSigma"], [float(x) for x in snap.tension_std])
        for name, attr in _SCALARS.items():
            await self._write(v[name], float(getattr(snap, attr)))
        await self._write(v["StrandResistance"], [float(x) for x in snap.resistance])
        await self._write(v["SensorHealthy"], [bool(x) for x in snap.sensor_ok])
        self.published += 1

    async def stop(self) -> None:
        if self._task is not None:
            # the last state changes still go out
            while not self._events.empty():
                await asyncio.sleep(0.01)
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
        if self._server is not None:
            await self._server.stop()
            self._server = None


async def acknowledge_remote(url: str, alarm: str, *, user: str, password: str,
                             security: OpcUaSecurity | None = None,
                             timeout: float = 10.0) -> str:
    """Acknowledge ``alarm`` (``"all"``: every one waiting) on a monitor's OPC UA server.

    Logs in as ``user`` (the server may refuse anonymous sessions) and calls the
    conveyor's ``Acknowledge(alarm, user, password)`` method.

    Returns
    -------
    str
        The alarm's state after it (``ACKED`` or ``NORMAL``).

    Raises
    ------
    DataError
        The server cannot be reached, refuses the login or the acknowledgement, or does
        not know the alarm; the message never holds the password.
    """
    from asyncua import Client

    from .opcua_security import refusal, secure_client

    host, port = parse_endpoint(url)
    security = security or OpcUaSecurity()
    client = Client(f"opc.tcp://{host}:{port}", timeout=timeout)
    # the session's login is the operator's too (read from the file the setting names)
    await secure_client(client, security)
    client.set_user(user)
    client.set_password(password)
    try:
        await client.connect()
    except (TimeoutError, OSError, ua.UaError) as exc:
        why = refusal(exc)
        raise DataError(f"ack: {url}: " + (f"refused: {why}" if why else
                                           f"cannot connect ({type(exc).__name__})")) from None
    try:
        try:
            idx = await client.get_namespace_index(MONITOR_NAMESPACE)
        except ValueError:
            raise DataError(f"ack: {url}: not a chaintension monitor (no namespace "
                            f"{MONITOR_NAMESPACE})") from None
        afc = client.get_node(ua.NodeId("ArmouredFaceConveyor", idx))
        method = client.get_node(ua.NodeId("AFC.Acknowledge", idx))
        try:
            return str(await afc.call_method(method, alarm, user, password))
        except ua.UaStatusCodeError as exc:
            if "BadUserAccessDenied" in str(exc):
                raise DataError(f"ack: {url}: refused: wrong user name or password for "
                                f"acknowledging") from None
            if "BadInvalidArgument" in str(exc):
                raise DataError(f"ack: {url}: unknown alarm {alarm!r}") from None
            raise DataError(f"ack: {url}: {type(exc).__name__}") from None
    finally:
        try:
            await client.disconnect()
        except Exception:  # noqa: BLE001 - closing a lost connection
            pass
