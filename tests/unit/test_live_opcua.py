"""OPC UA end to end with real asyncua servers and clients on localhost: the PLC plays a
lumped run with a chain break, the monitor subscribes to it and serves the estimate; a
client reads the tension array and sees the break alarm in time."""

from __future__ import annotations

import asyncio
import dataclasses
import math
import socket

import numpy as np
import pytest

asyncua = pytest.importorskip("asyncua")
from asyncua import Client, ua  # noqa: E402

from chaintension.config import ScenarioSpec, load_preset  # noqa: E402
from chaintension.errors import DataError  # noqa: E402
from chaintension.live import Monitor  # noqa: E402
from chaintension.live._opcua import MONITOR_NAMESPACE, parse_endpoint  # noqa: E402
from chaintension.live.auth import Users, hash_password  # noqa: E402
from chaintension.live.opcua_server import OpcUaOutput  # noqa: E402
from chaintension.live.opcua_source import OpcUaSource  # noqa: E402
from chaintension.live.plc import PlcServer, plc_data  # noqa: E402

BREAK_AT = 1.0
BREAK_LINK = 30


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def broken():
    """A short conveyor (20 links per strand) whose carrying strand breaks at 1 s."""
    base = load_preset("paper")
    cfg = base.replace(
        conveyor=dataclasses.replace(base.conveyor, centre_distance=20 * base.chain.pitch),
        sensors=dataclasses.replace(base.sensors, tension_points=4, rate=500.0),
        drive=dataclasses.replace(base.drive, ramp_time=0.5))
    cfg = dataclasses.replace(cfg, scenarios=(ScenarioSpec("chain_break", BREAK_AT,
                                                           BREAK_LINK),))
    return cfg, plc_data(cfg, duration=1.6)


class Events:
    def __init__(self):
        self.got = []

    def event_notification(self, event):
        self.got.append(event.get_event_props_as_fields_dict())


def test_plc_to_monitor_to_client_sees_the_break(broken):
    cfg, data = broken
    users = Users({"op": hash_password("pw", iterations=1000)})

    async def main():
        plc = PlcServer(data, port=free_port(), block=cfg.monitor.block)
        await plc.start()
        src = OpcUaSource(plc.url, points=data.points, rate=500.0)
        out = OpcUaOutput(f"opc.tcp://127.0.0.1:{free_port()}")
        mon = Monitor(cfg, src, outputs=[out], users=users)
        run = asyncio.create_task(mon.run())
        for _ in range(600):
            if out._server is not None and src._client is not None:
                break
            await asyncio.sleep(0.05)
        client = Client(out.url)
        await client.connect()
        try:
            idx = await client.get_namespace_index(MONITOR_NAMESPACE)
            afc = client.get_node(ua.NodeId("ArmouredFaceConveyor", idx))
            handler = Events()
            sub = await client.create_subscription(20, handler)
            await sub.subscribe_events(afc, ua.ObjectIds.AlarmConditionType)
            play = asyncio.create_task(plc.play())
            seen, alarm, state = [], None, None
            method = client.get_node(ua.NodeId("AFC.Acknowledge", idx))
            while not run.done():
                try:
                    tension, t, st = await client.read_values([
                        client.get_node(ua.NodeId(f"AFC.{key}", idx)) for key in
                        ("Tension", "StreamTime", "Alarms.chain_break.State")])
                except ConnectionError:  # the monitor has ended and closed its server
                    break
                seen.append((t, len(tension), max(tension)))
                if alarm is None and st != "NORMAL":
                    alarm = {"State": st}
                    for key in ("Time", "Value", "Position"):
                        alarm[key] = await client.get_node(
                            ua.NodeId(f"AFC.Alarms.chain_break.{key}", idx)).read_value()
                    # acknowledge: refused without the right password, done with it
                    with pytest.raises(ua.UaStatusCodeError, match="BadUserAccessDenied"):
                        await afc.call_method(method, "chain_break", "op", "wrong")
                    state = await afc.call_method(method, "chain_break", "op", "pw")
                await asyncio.sleep(0.05)
            report = await asyncio.wait_for(run, 60)
            await play
            return report, seen, alarm, handler.got, state, mon
        finally:
            await client.disconnect()
            await plc.stop()

    report, seen, alarm, events, state, mon = asyncio.run(asyncio.wait_for(main(), 120))
    n = mon.model.n
    assert alarm is not None, (report.line(), mon.alarms.as_list())
    print("chain break alarm", alarm, report.line())
    assert report.samples == data.time.size  # the whole run came through, in order
    assert report.malformed == 0
    assert {length for _, length, _ in seen if length} == {n}  # one array, every point
    assert max(m for _, _, m in seen) > 0.5 * cfg.conveyor.pretension
    # the break alarm, raised within 0.5 s of the event in stream time, located
    assert alarm["State"] in ("UNACK", "RTNUN")
    assert BREAK_AT <= alarm["Time"] <= BREAK_AT + 0.5
    assert math.isfinite(alarm["Position"])
    fields = [{k: getattr(v, "Value", v) for k, v in e.items()} for e in events]
    raised = [e for e in fields if e.get("ConditionName") == "chain_break"]
    assert raised and raised[0]["Severity"] == 1000 and raised[0]["ActiveState/Id"] is True
    assert "chain break" in raised[0]["Message"].Text
    assert state in ("ACKED", "NORMAL")
    assert mon.alarms.states["chain_break"].acked_by == "op"
    # the estimate before the break tracked the readings
    assert np.isfinite(mon.snapshot().tension).all()


def test_endpoint_parsing():
    assert parse_endpoint("opc.tcp://127.0.0.1:4841/x") == ("127.0.0.1", 4841)
    assert parse_endpoint("opc.tcp://plc") == ("plc", 4840)
    for bad in ["tcp://x:1", "opc.tcp://:1", "opc.tcp://x:0", "opc.tcp://x:port"]:
        with pytest.raises(DataError, match="expected opc.tcp://HOST:PORT"):
            parse_endpoint(bad)


def test_unreachable_plc_is_one_error():
    async def main():
        src = OpcUaSource(f"opc.tcp://127.0.0.1:{free_port()}", points=[0], rate=100.0,
                          connect_within=0.5)
        async for _ in src.blocks():
            pass

    with pytest.raises(DataError, match="cannot connect"):
        asyncio.run(main())


def test_plc_killed_and_restarted_mid_run(broken):
    cfg, data = broken
    cfg = dataclasses.replace(cfg, scenarios=())
    from chaintension.live.sources import slice_data

    first, second = slice_data(data, 0, 300), slice_data(data, 400, data.time.size)
    port = free_port()

    async def main():
        plc = PlcServer(first, port=port, block=cfg.monitor.block)
        await plc.start()
        src = OpcUaSource(plc.url, points=data.points, rate=500.0)
        mon = Monitor(cfg, src)
        run = asyncio.create_task(mon.run())
        for _ in range(600):
            if src._client is not None:
                break
            await asyncio.sleep(0.05)
        await plc.play(end=False)
        # a condition, not a clock: under load the subscription's notifications trail the
        # PLC's clock; the server goes away once the source has what it published
        for _ in range(1200):
            if src.stats.samples and src._last_time >= first.time[-1] - 1e-9:
                break
            await asyncio.sleep(0.05)
        await plc.stop()  # the PLC goes away mid-run ...
        await asyncio.sleep(1.0)
        plc2 = PlcServer(second, port=port, block=cfg.monitor.block)
        await plc2.start()  # ... and comes back on the same port with the rest of the run
        for _ in range(600):  # the source notices, reconnects, resubscribes
            if src.stats.reconnects >= 1 and src._client is not None:
                break
            await asyncio.sleep(0.05)
        await asyncio.sleep(0.3)
        await plc2.play()
        report = await asyncio.wait_for(run, 60)
        await plc2.stop()
        return report

    report = asyncio.run(asyncio.wait_for(main(), 120))
    print("opcua restart:", report.line(), report.gaps)
    assert report.reconnects >= 1
    assert len(report.gaps) == 1
    a, b = report.gaps[0]
    # the gap runs from the last sample that came through before (a stopped server loses
    # what it had not yet published) to the first after; everything after it came through
    assert first.time[-1] - 0.1 <= a <= first.time[-1] and b == pytest.approx(second.time[0])
    assert report.samples == np.count_nonzero(first.time <= a + 1e-9) + second.time.size
    assert report.stream_end == pytest.approx(second.time[-1])
