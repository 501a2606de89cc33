"""The PLC's node map (``[monitor] opcua_nodes``) with real asyncua servers and clients:
a PLC that serves its tags at a vendor's node ids (numeric, string, by namespace index
and by URI) is read through the map; without it, or with a node the server lacks, the
source stops with one line naming the tag and the node."""

from __future__ import annotations

import asyncio
import dataclasses

import numpy as np
import pytest

pytest.importorskip("asyncua")
from livekit import free_port  # noqa: E402

from chaintension.config import load_preset  # noqa: E402
from chaintension.errors import DataError  # noqa: E402
from chaintension.live import Monitor  # noqa: E402
from chaintension.live._opcua import split_node_id  # noqa: E402
from chaintension.live.opcua_source import OpcUaSource, open_opcua  # noqa: E402
from chaintension.live.plc import PlcServer, plc_data  # noqa: E402


@pytest.fixture(scope="module")
def mapped():
    base = load_preset("paper")
    cfg = base.replace(
        conveyor=dataclasses.replace(base.conveyor, centre_distance=20 * base.chain.pitch),
        sensors=dataclasses.replace(base.sensors, tension_points=[3, 20], rate=500.0),
        drive=dataclasses.replace(base.drive, ramp_time=0.2))
    nodes = {"time": "ns=3;i=5001", "tension_3": "ns=3;s=Chain.Tension[0]",
             "tension_20": "nsu=urn:vendor:afc;s=Chain.Tension[1]",
             "speed_head": "nsu=urn:vendor:afc;s=Drive.Head.Speed",
             "torque_tail": "ns=3;i=6002", "end_of_run": "ns=3;s=Run.Done"}
    cfg = cfg.replace(monitor=dataclasses.replace(cfg.monitor,
                                                  opcua_nodes=tuple(sorted(nodes.items()))))
    return cfg, nodes, plc_data(cfg, duration=0.3)


def test_split_node_id():
    assert split_node_id("nsu=urn:x:y;s=A;B") == ("urn:x:y", 0, "s=A;B")
    assert split_node_id("ns=3;i=7") == (None, 3, "i=7")
    assert split_node_id("s=A") == (None, 0, "s=A")


def test_source_reads_a_vendor_plc_through_the_map(mapped):
    cfg, nodes, data = mapped

    async def main():
        plc = PlcServer(data, port=free_port(), block=cfg.monitor.block, nodes=nodes)
        await plc.start()
        try:
            # without the map the PLC's time tag is not where chaintension plc puts it
            bare = OpcUaSource(plc.url, points=data.points, rate=500.0, connect_within=3)
            with pytest.raises(DataError, match=r"tag time at node 'ns=2;s=PLC\.time': "
                                                "BadNodeIdUnknown") as info:
                await bare.connect()
            await bare.close()
            assert "\n" not in str(info.value)
            src = open_opcua(plc.url, cfg=cfg)  # the map from [monitor] opcua_nodes
            assert src.nodes == nodes
            mon = Monitor(cfg, src)
            run = asyncio.create_task(mon.run())
            for _ in range(600):
                if src._client is not None:
                    break
                await asyncio.sleep(0.05)
            await plc.play()
            return await asyncio.wait_for(run, 60), mon
        finally:
            await plc.stop()

    report, mon = asyncio.run(asyncio.wait_for(main(), 120))
    assert report.samples == data.time.size and report.malformed == 0
    assert np.isfinite(mon.snapshot().tension).all()


def test_map_names_a_tag_these_sensors_lack(mapped):
    cfg, nodes, data = mapped
    with pytest.raises(DataError, match=r"monitor\.opcua_nodes\.tension_7: no such tag for "
                                        "these sensors"):
        OpcUaSource("opc.tcp://127.0.0.1:4840", points=[3, 20], rate=500.0,
                    nodes={**nodes, "tension_7": "ns=3;i=1"})


def test_plc_refuses_a_node_it_cannot_make(mapped):
    cfg, nodes, data = mapped

    async def main():
        plc = PlcServer(data, port=free_port(), nodes={"time": "ns=0;i=85"})  # Objects
        try:
            await plc.start()
        finally:
            await plc.stop()

    with pytest.raises(DataError, match="plc: tag time at node 'i=85': BadNodeIdExists"):
        asyncio.run(main())
