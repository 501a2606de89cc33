"""MQTT login and TLS against a real mosquitto started here on free localhost ports, with a
password file made by ``mosquitto_passwd`` and a TLS listener whose certificate a test CA
signs: the right credentials work (source and publisher), wrong ones, no login and a CA
that does not sign the broker are refused with one line, and the password never shows."""

from __future__ import annotations

import asyncio
import json
import logging
import time
from types import SimpleNamespace

import pytest

aiomqtt = pytest.importorskip("aiomqtt")
from livekit import MOSQUITTO, MOSQUITTO_PASSWD, Pki, SecureBroker  # noqa: E402

from chaintension.config import config_from_dict, config_to_dict, load_preset  # noqa: E402
from chaintension.errors import ConfigError, DataError  # noqa: E402
from chaintension.live.mqtt import (  # noqa: E402
    MqttOutput,
    MqttSecurity,
    MqttSource,
    parse_mqtt_url,
)

needs_broker = pytest.mark.skipif(MOSQUITTO is None or MOSQUITTO_PASSWD is None,
                                  reason="mosquitto is not installed (.ci/run installs it)")
PASSWORD = "c0rrect-h0rse-livesec"
POINTS = (0, 5)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("mqtt")
    pki = Pki(root)
    broker = SecureBroker(root, {"op": PASSWORD}, pki)
    broker.start()
    (root / "pw").write_text(PASSWORD + "\n")
    (root / "wrong").write_text("nope\n")
    other = Pki(root / "other", name="another CA")
    yield SimpleNamespace(root=root, pki=pki, broker=broker, other=other)
    broker.kill()


def security(s, *, password="pw", tls=False, ca=None, cert=None) -> MqttSecurity:
    crt, key = cert or ("", "")
    return MqttSecurity(user="op" if password else "",
                        password_file=str(s.root / password) if password else "",
                        tls=tls, ca_file=str(ca or s.pki.ca_file) if tls else "",
                        certificate=str(crt), private_key=str(key))


def batch(t0: float) -> bytes:
    cols = {"time": [t0, t0 + 0.01], "speed_head": [1.0, 1.0], "speed_tail": [1.0, 1.0],
            "torque_head": [5.0, 5.0], "torque_tail": [5.0, 5.0]}
    cols.update({f"tension_{p}": [5e4, 5e4] for p in POINTS})
    return json.dumps(cols).encode()


async def _first_block(url: str, sec: MqttSecurity, publish_port: int, pub_sec) -> object:
    """Subscribe with ``sec``, publish one batch with ``pub_sec``; the block or the error."""
    src = MqttSource(url, points=POINTS, rate=100.0, security=sec)
    got = asyncio.get_running_loop().create_future()

    async def consume():
        try:
            async for blk in src.blocks():
                got.set_result(blk)
                return
        except DataError as exc:
            got.set_result(exc)

    task = asyncio.create_task(consume())
    try:
        for _ in range(200):
            if src.subscribed.is_set() or got.done():
                break
            await asyncio.sleep(0.02)
        if not got.done():
            async with aiomqtt.Client("127.0.0.1", publish_port,
                                      **pub_sec.client_args()) as pub:
                await pub.publish(url.rsplit("/", 1)[1], batch(0.0), qos=1)
        return await asyncio.wait_for(got, 10)
    finally:
        await src.close()
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)


@needs_broker
def test_right_credentials_work_plain_and_tls(setup):
    s, b = setup, setup.broker

    async def main():
        plain = await _first_block(f"mqtt://127.0.0.1:{b.port}/afc", security(s), b.port,
                                   security(s))
        tls = await _first_block(f"mqtts://127.0.0.1:{b.tls_port}/afc", security(s, tls=True),
                                 b.port, security(s))
        return plain, tls

    plain, tls = asyncio.run(asyncio.wait_for(main(), 60))
    for blk in (plain, tls):
        assert not isinstance(blk, Exception), blk
        assert blk.data.time.tolist() == [0.0, 0.01]
        assert blk.data.tension.shape == (2, len(POINTS))


@needs_broker
@pytest.mark.parametrize("case, expect", [
    ("wrong password", "refused: not authorised"),
    ("no login", "refused: not authorised"),
    ("CA that did not sign the broker", "refused: TLS: the broker's certificate does not "
                                        "verify"),
])
def test_source_refused_with_one_line(setup, caplog, case, expect):
    s, b = setup, setup.broker
    caplog.set_level(logging.DEBUG)
    url, sec = {
        "wrong password": (f"mqtt://127.0.0.1:{b.port}/afc", security(s, password="wrong")),
        "no login": (f"mqtt://127.0.0.1:{b.port}/afc", security(s, password=None)),
        "CA that did not sign the broker": (f"mqtt://127.0.0.1:{b.tls_port}/afc",
                                            security(s, tls=True, ca=s.other.ca_file)),
    }[case]

    async def main():
        src = MqttSource(url, points=POINTS, rate=100.0, security=sec)
        t0 = time.perf_counter()
        with pytest.raises(DataError) as info:
            async for _ in src.blocks():
                pass
        return str(info.value), time.perf_counter() - t0

    msg, took = asyncio.run(asyncio.wait_for(main(), 30))
    assert expect in msg and f"127.0.0.1:{url.split(':')[2].split('/')[0]}" in msg
    assert "\n" not in msg and took < 5  # at once, not after retries
    assert PASSWORD not in msg and PASSWORD not in caplog.text


@needs_broker
def test_broker_requiring_a_client_certificate(setup, caplog):
    """A TLS listener with ``require_certificate true``: the source and the publisher
    connect with a client certificate the broker's CA signs; without one, or with one of
    another CA, both are refused at once with one line (not after aiomqtt's 10 s connect
    timeout, nor retried)."""
    s, b = setup, setup.broker
    caplog.set_level(logging.DEBUG)
    mine = s.pki.leaf("monitor client", server=False)
    theirs = s.other.leaf("stranger", server=False)
    url = f"mqtts://127.0.0.1:{b.mtls_port}/afc"
    monitor = SimpleNamespace(alarms=SimpleNamespace(as_list=lambda: []))
    snap = SimpleNamespace(as_dict=lambda: {"time": 2.5, "max_tension": 7e4})

    async def refused_source(sec):
        t0 = time.perf_counter()
        with pytest.raises(DataError) as info:
            async for _ in MqttSource(url, points=POINTS, rate=100.0,
                                      security=sec).blocks():
                pass
        return str(info.value), time.perf_counter() - t0

    async def refused_output(sec):
        out = MqttOutput(f"mqtts://127.0.0.1:{b.mtls_port}/out", security=sec)
        t0 = time.perf_counter()
        try:
            with pytest.raises(DataError) as info:
                await out.start(monitor)
        finally:
            await out.stop()
        return str(info.value), time.perf_counter() - t0

    async def main():
        with_cert = security(s, tls=True, cert=mine)
        blk = await _first_block(url, with_cert, b.port, security(s))
        received = []
        async with aiomqtt.Client("127.0.0.1", b.tls_port,
                                  **security(s, tls=True).client_args()) as sub:
            await sub.subscribe("out/estimate", qos=1)
            out = MqttOutput(f"mqtts://127.0.0.1:{b.mtls_port}/out", security=with_cert)
            await out.start(monitor)
            await out.publish(snap)
            async for message in sub.messages:
                received.append(json.loads(message.payload))
                break
            await out.stop()
        lines = {}
        for case, sec in [("none", security(s, tls=True)),
                          ("other CA", security(s, tls=True, cert=theirs))]:
            lines[case, "source"] = await refused_source(sec)
            lines[case, "output"] = await refused_output(sec)
        return blk, received, lines

    blk, received, lines = asyncio.run(asyncio.wait_for(main(), 90))
    assert not isinstance(blk, Exception), blk
    assert blk.data.time.tolist() == [0.0, 0.01]
    assert received == [{"time": 2.5, "max_tension": 7e4}]
    expect = {"none": "refused: TLS: the broker requires a client certificate",
              "other CA": "refused: TLS: the broker does not trust the client certificate's "
                          "CA"}
    for (case, who), (line, took) in lines.items():
        assert expect[case] in line, (case, who, line)
        assert f"127.0.0.1:{b.mtls_port}" in line and "\n" not in line
        assert took < 5, (case, who, took)  # at once
    assert PASSWORD not in caplog.text
    for _, key in (mine, theirs):
        assert "".join(key.read_text().splitlines()[1:3]) not in caplog.text


@needs_broker
def test_publisher_logs_in_and_a_wrong_login_stops_it(setup, caplog):
    s, b = setup, setup.broker
    caplog.set_level(logging.DEBUG)
    monitor = SimpleNamespace(alarms=SimpleNamespace(as_list=lambda: []))
    snap = SimpleNamespace(as_dict=lambda: {"time": 1.5, "max_tension": 6e4})

    async def main():
        received = []
        async with aiomqtt.Client("127.0.0.1", b.tls_port,
                                  **security(s, tls=True).client_args()) as sub:
            await sub.subscribe("out/estimate", qos=1)
            out = MqttOutput(f"mqtts://127.0.0.1:{b.tls_port}/out",
                             security=security(s, tls=True))
            await out.start(monitor)
            await out.publish(snap)
            async for message in sub.messages:
                received.append(json.loads(message.payload))
                break
            await out.stop()
        bad = MqttOutput(f"mqtt://127.0.0.1:{b.port}/out",
                         security=security(s, password="wrong"))
        with pytest.raises(DataError, match="MQTT output 127.0.0.1:.*refused: not "
                                            "authorised") as info:
            await bad.start(monitor)
        await bad.stop()
        return received, str(info.value)

    received, msg = asyncio.run(asyncio.wait_for(main(), 60))
    assert received == [{"time": 1.5, "max_tension": 6e4}]
    assert PASSWORD not in msg and PASSWORD not in caplog.text


def test_urls_and_files(tmp_path):
    assert parse_mqtt_url("mqtts://broker/afc") == ("broker", 8883, "afc")
    assert parse_mqtt_url("mqtt://broker/afc") == ("broker", 1883, "afc")
    with pytest.raises(DataError, match="expected mqtt://HOST:PORT/TOPIC or mqtts://"):
        parse_mqtt_url("tcp://broker/afc")
    missing = str(tmp_path / "missing")
    (tmp_path / "empty").write_text("")
    (tmp_path / "junk.pem").write_text("not a certificate")
    for sec, match in [
        (MqttSecurity(user="op", password_file=missing), "mqtt_password_file .*cannot read"),
        (MqttSecurity(user="op", password_file=str(tmp_path / "empty")),
         "expected the password on its first line"),
        (MqttSecurity(tls=True, ca_file=missing), "mqtt_ca_file .*cannot read"),
        (MqttSecurity(tls=True, certificate=str(tmp_path / "junk.pem"),
                      private_key=str(tmp_path / "junk.pem")), "mqtt_certificate .*cannot load"),
    ]:
        with pytest.raises(DataError, match=match) as info:
            sec.client_args()
        assert "\n" not in str(info.value)


@pytest.mark.parametrize("edit, match", [
    ({"mqtt_user": "op"}, "mqtt_user and monitor.mqtt_password_file: expected both"),
    ({"mqtt_ca_file": "ca.pem"}, "mqtt_ca_file is set but monitor.mqtt_tls = false"),
    ({"mqtt_tls": True, "mqtt_certificate": "c.pem"},
     "mqtt_certificate and monitor.mqtt_private_key: expected both"),
    ({"mqtt_tls": "yes"}, "monitor.mqtt_tls = 'yes': expected true or false"),
])
def test_mqtt_settings_are_validated(edit, match):
    doc = config_to_dict(load_preset("paper"))
    doc["monitor"].update(edit)
    with pytest.raises(ConfigError, match=match) as info:
        config_from_dict(doc)
    assert "\n" not in str(info.value)


@needs_broker
def test_monitor_with_a_refused_publisher_is_one_line_exit_2(setup, tmp_path, capsys):
    """``chaintension monitor --publish mqtt://...`` with a wrong MQTT password in the
    conveyor file: one line naming the broker, exit code 2, no password anywhere."""
    import dataclasses

    from chaintension.cli import main
    from chaintension.config import config_to_toml
    from chaintension.io.sensors import write_sensor_table
    from chaintension.live.plc import plc_data

    s, b = setup, setup.broker
    base = load_preset("paper")
    cfg = base.replace(
        conveyor=dataclasses.replace(base.conveyor, centre_distance=20 * base.chain.pitch),
        sensors=dataclasses.replace(base.sensors, tension_points=3, rate=500.0),
        monitor=dataclasses.replace(base.monitor, mqtt_user="op",
                                    mqtt_password_file=str(s.root / "wrong")))
    conf = tmp_path / "c.toml"
    conf.write_text(config_to_toml(cfg))
    table = write_sensor_table(plc_data(cfg, duration=0.1), tmp_path / "s.csv")
    rc = main(["monitor", str(conf), "--source", f"replay:{table}", "--status-every", "0",
               "--publish", f"mqtt://127.0.0.1:{b.port}/face1"])
    out, err = capsys.readouterr()
    assert rc == 2, err
    last = err.strip().splitlines()[-1]  # after the monitor's "observer ..." line
    assert "Traceback" not in err and err.count("error") == 1
    assert f"MQTT output 127.0.0.1:{b.port}: refused: not authorised" in last
    assert PASSWORD not in out + err
