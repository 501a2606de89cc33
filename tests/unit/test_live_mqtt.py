"""MQTT against a real mosquitto broker started here on a free localhost port: the source
(batches, malformed messages counted, never fatal), the published topics, and the broker
killed and restarted mid-run (reconnect, resubscribe, the gap reported, and on)."""

from __future__ import annotations

import asyncio
import json
import shutil
import socket
import subprocess
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

aiomqtt = pytest.importorskip("aiomqtt")

from livekit import short_conveyor  # noqa: E402

from chaintension.errors import DataError  # noqa: E402
from chaintension.io.sensors import layout_from_config, synthesize  # noqa: E402
from chaintension.live import Monitor  # noqa: E402
from chaintension.live.mqtt import (  # noqa: E402
    MqttOutput,
    MqttSource,
    decode_samples,
    parse_mqtt_url,
)
from chaintension.model.chain import build_model  # noqa: E402
from chaintension.simulation.run import simulate  # noqa: E402

MOSQUITTO = shutil.which("mosquitto") or (
    "/usr/sbin/mosquitto" if shutil.which("/usr/sbin/mosquitto") else None)
needs_broker = pytest.mark.skipif(MOSQUITTO is None,
                                  reason="mosquitto is not installed (.ci/run installs it)")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Broker:
    """A mosquitto on 127.0.0.1:port, started and stopped by the tests."""

    def __init__(self, tmp_path) -> None:
        self.port = free_port()
        self.conf = tmp_path / "mosquitto.conf"
        self.conf.write_text(f"listener {self.port} 127.0.0.1\nallow_anonymous true\n")
        self.proc = None

    def start(self) -> None:
        self.proc = subprocess.Popen([MOSQUITTO, "-c", str(self.conf)],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.time() + 10
        while time.time() < deadline:
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=0.2).close()
                return
            except OSError:
                time.sleep(0.05)
        raise RuntimeError("mosquitto did not start")

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)


@pytest.fixture
def broker(tmp_path):
    b = Broker(tmp_path)
    b.start()
    yield b
    b.kill()


@pytest.fixture(scope="module")
def small():
    cfg = short_conveyor(ramp_time=0.5)
    model = build_model(cfg)
    truth = simulate(model, duration=3.0, plant="lumped", sample_rate=500.0).to_xarray()
    return cfg, model, synthesize(truth, layout_from_config(cfg), rng=np.random.default_rng(5))


def batch(data, a, b) -> bytes:
    cols = {"time": data.time[a:b].tolist()}
    for j, p in enumerate(data.points):
        cols[f"tension_{p}"] = data.tension[a:b, j].tolist()
    for j, end in enumerate(("head", "tail")):
        cols[f"speed_{end}"] = data.speed[a:b, j].tolist()
        cols[f"torque_{end}"] = data.torque[a:b, j].tolist()
    return json.dumps(cols).encode()


async def publisher(port, data, *, per=10, speed=4.0, malformed=(), stop_after=None):
    """Publish ``data`` in batches at ``speed`` times real time, reconnecting when the
    broker is away (what it could not send is lost: the gap)."""
    k, n = 0, data.time.size
    start = time.time()
    sent = 0
    while k < n:
        try:
            async with aiomqtt.Client("127.0.0.1", port) as c:
                while k < n:
                    due = start + (data.time[min(k + per, n) - 1] - data.time[0]) / speed
                    await asyncio.sleep(max(0.0, due - time.time()))
                    if sent in malformed:
                        await c.publish("face/sensors", malformed[sent], qos=1)
                    await c.publish("face/sensors", batch(data, k, min(k + per, n)), qos=1)
                    k += per
                    sent += 1
                    if stop_after is not None and k >= stop_after:
                        return k
        except aiomqtt.MqttError:
            k += per  # lost while the broker is away
            await asyncio.sleep(0.05)
    return k


@needs_broker
def test_mqtt_source_and_topics(broker, small):
    cfg, model, data = small
    n_samples = 1000  # 2 s
    bad = {3: b"not json", 7: b'{"time": [9.0]}', 11: batch(data, 0, 10)}  # last: old time

    async def main():
        src = MqttSource(f"mqtt://127.0.0.1:{broker.port}/face/sensors", points=data.points,
                         rate=500.0)
        out = MqttOutput(f"mqtt://127.0.0.1:{broker.port}/ct")
        mon = Monitor(cfg, src, outputs=[out], model=model, duration=1.99)
        got = []

        async def listen():
            async with aiomqtt.Client("127.0.0.1", broker.port) as c:
                await c.subscribe("ct/#")
                async for m in c.messages:
                    got.append((str(m.topic), time.time(), json.loads(m.payload)))

        listener = asyncio.create_task(listen())
        run = asyncio.create_task(mon.run())
        await asyncio.wait_for(src.subscribed.wait(), 60)  # the design, the subscription
        await asyncio.sleep(0.3)  # the listener's and the output's connections
        pub = asyncio.create_task(publisher(broker.port, data, malformed=bad,
                                            stop_after=n_samples))
        report = await asyncio.wait_for(run, 60)
        await pub
        await asyncio.sleep(0.3)
        listener.cancel()
        await asyncio.gather(listener, return_exceptions=True)
        return report, got, mon

    report, got, mon = asyncio.run(asyncio.wait_for(main(), 120))
    assert report.samples == n_samples  # every good batch, in order
    assert report.malformed == 3  # counted, not fatal
    est = [(t, d) for topic, t, d in got if topic == "ct/estimate"]
    alarms = [d for topic, _, d in got if topic == "ct/alarms"]
    assert len(est) >= 3 and alarms
    assert len(est[-1][1]["tension"]) == model.n
    assert {a["name"] for a in alarms[-1]} == set(mon.alarms.states)
    # decimated to publish_rate (10 Hz): 2 s of stream at 4x speed -> a few messages
    gaps = np.diff([t for t, _ in est])
    assert np.median(gaps) >= 0.8 / cfg.monitor.publish_rate


@needs_broker
def test_broker_killed_and_restarted_mid_run(broker, small):
    cfg, model, data = small

    async def main():
        src = MqttSource(f"mqtt://127.0.0.1:{broker.port}/face/sensors", points=data.points,
                         rate=500.0)
        mon = Monitor(cfg, src, model=model, duration=2.9)
        run = asyncio.create_task(mon.run())
        await asyncio.wait_for(src.subscribed.wait(), 60)
        pub = asyncio.create_task(publisher(broker.port, data, speed=2.0))
        await asyncio.sleep(0.5)  # 1 s of stream
        broker.kill()
        t_kill = time.time()
        await asyncio.sleep(0.6)
        broker.start()
        t_back = time.time()
        report = await asyncio.wait_for(run, 60)
        await asyncio.wait_for(pub, 30)
        return report, t_back - t_kill, mon

    report, outage, mon = asyncio.run(asyncio.wait_for(main(), 120))
    assert report.reconnects >= 1
    assert len(report.gaps) == 1
    a, b = report.gaps[0]
    # the gap is the stream time the broker was away (2x speed: outage x 2), give or take
    # the reconnection back-off
    print(f"broker outage {outage:.2f} s wall; gap in stream {a:.3f} .. {b:.3f} s "
          f"({b - a:.3f} s); samples {report.samples}; reconnects {report.reconnects}")
    assert 0 < b - a < 2 * outage + 2 * 8.0
    assert report.stream_end >= 2.8  # and it went on after the gap
    assert report.samples < data.time.size


def test_decode_and_url_errors():
    pts = [0]
    ok = json.dumps({"time": 0.1, "tension_0": 1.0, "speed_head": None, "speed_tail": 2,
                     "torque_head": 3, "torque_tail": 4}).encode()
    cols = decode_samples(ok, pts)
    assert cols["time"].shape == (1,) and np.isnan(cols["speed_head"][0])
    for payload, match in [(b"{", "not JSON"), (b"[1]", "JSON object"),
                           (b'{"time": 1}', "'tension_0' is missing"),
                           (json.dumps({**json.loads(ok), "time": [0.1, 0.2]}).encode(),
                            "different lengths"),
                           (json.dumps({**json.loads(ok), "tension_0": "x"}).encode(),
                            "not numbers")]:
        with pytest.raises(DataError, match=match):
            decode_samples(payload, pts)
    assert parse_mqtt_url("mqtt://127.0.0.1:1884/a/b") == ("127.0.0.1", 1884, "a/b")
    for bad in ["mqtt://host", "tcp://h:1/t", "mqtt://:1/t", "mqtt://h:99999/t"]:
        with pytest.raises(DataError, match="expected mqtt://HOST:PORT/TOPIC"):
            parse_mqtt_url(bad)


_JSON = st.recursive(st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=5),
                     lambda kids: st.lists(kids, max_size=4)
                     | st.dictionaries(st.text(max_size=12), kids, max_size=4), max_leaves=12)
_COLS = ["time", "tension_0", "speed_head", "speed_tail", "torque_head", "torque_tail"]


@settings(max_examples=150, deadline=None)
@given(st.one_of(st.binary(max_size=64), _JSON.map(lambda d: json.dumps(d).encode()),
                 st.dictionaries(st.sampled_from(_COLS), _JSON, max_size=6).map(
                     lambda d: json.dumps(d).encode())))
def test_any_message_is_a_block_or_a_data_error(payload):
    try:
        cols = decode_samples(payload, [0])
    except DataError:
        return
    sizes = {c.size for c in cols.values()}
    assert len(sizes) == 1 and set(cols) == set(_COLS)
    assert np.all(np.diff(cols["time"]) > 0)
