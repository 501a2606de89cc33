"""OPC UA security against real asyncua servers and clients on localhost: Basic256Sha256
SignAndEncrypt with certificates made by a test CA (the ``cryptography`` package), users
of a users file; the right credentials connect and the data flow, wrong ones, anonymous
sessions, the None policy and an untrusted certificate are refused with one line, and no
password reaches a log or a message."""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import time

import numpy as np
import pytest

asyncua = pytest.importorskip("asyncua")
from asyncua import Client, ua  # noqa: E402
from livekit import Pki, free_port  # noqa: E402

from chaintension.config import config_from_dict, config_to_dict, load_preset  # noqa: E402
from chaintension.errors import ConfigError, DataError  # noqa: E402
from chaintension.live import Monitor  # noqa: E402
from chaintension.live._opcua import MONITOR_NAMESPACE  # noqa: E402
from chaintension.live.auth import Users, hash_password  # noqa: E402
from chaintension.live.opcua_security import (  # noqa: E402
    OpcUaSecurity,
    new_server,
    secure_client,
)
from chaintension.live.opcua_server import OpcUaOutput  # noqa: E402
from chaintension.live.opcua_source import OpcUaSource  # noqa: E402
from chaintension.live.plc import PlcServer, plc_data  # noqa: E402

PASSWORD = "Tr0ub4dor&3-livesec"  # what must never show in a log or a message


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    """A CA; certificates of the PLC, the monitor and a client; password files."""
    root = tmp_path_factory.mktemp("pki")
    ca = Pki(root)
    files = {"ca": ca, "root": root}
    for name in ("plc", "monitor", "client"):
        files[name] = ca.leaf(name, uri=f"urn:chaintension:test:{name}")
    outsider = Pki(root / "outsider", name="another CA")
    files["outsider"] = outsider.leaf("intruder", uri="urn:chaintension:test:client")
    (root / "pw").write_text(PASSWORD + "\n")
    (root / "wrong").write_text("not-the-password\n")
    return files


@pytest.fixture(scope="module")
def users():
    return Users({"op": hash_password(PASSWORD, iterations=1000)})


def sec(pki, who: str, *, password: str | None = "pw", policy: str = "Basic256Sha256",
        trusted: bool = True) -> OpcUaSecurity:
    crt, key = pki[who]
    return OpcUaSecurity(policy=policy, certificate=str(crt) if policy != "none" else "",
                         private_key=str(key) if policy != "none" else "",
                         trusted=str(pki["ca"].ca_dir) if trusted else "",
                         user="op" if password else "",
                         password_file=str(pki["root"] / password) if password else "")


@pytest.fixture(scope="module")
def small():
    """A short conveyor (20 links per strand, 4 sensors at 500 Hz) and 0.4 s of its run."""
    base = load_preset("paper")
    cfg = base.replace(
        conveyor=dataclasses.replace(base.conveyor, centre_distance=20 * base.chain.pitch),
        sensors=dataclasses.replace(base.sensors, tension_points=4, rate=500.0),
        drive=dataclasses.replace(base.drive, ramp_time=0.2))
    return cfg, plc_data(cfg, duration=0.4)


def _loud_asyncua():
    """asyncua's loggers at DEBUG for a test (the package quiets them to ERROR)."""
    names = ("asyncua", "asyncua.server", "asyncua.client")
    before = {n: logging.getLogger(n).level for n in names}
    for n in names:
        logging.getLogger(n).setLevel(logging.DEBUG)
    return before


def _restore(levels):
    for n, level in levels.items():
        logging.getLogger(n).setLevel(level)


def test_secure_plc_to_secure_monitor_to_secure_client(pki, users, small, caplog):
    """The whole chain with Basic256Sha256 and logins: PLC -> source -> monitor -> output
    server -> a client reading the tension array; nothing of the password in the logs."""
    cfg, data = small
    caplog.set_level(logging.DEBUG)
    levels = _loud_asyncua()

    async def main():
        plc = PlcServer(data, port=free_port(), block=cfg.monitor.block,
                        security=sec(pki, "plc", password=None), users=users)
        await plc.start()
        src = OpcUaSource(plc.url, points=data.points, rate=500.0,
                          security=sec(pki, "monitor"), connect_within=10)
        out = OpcUaOutput(f"opc.tcp://127.0.0.1:{free_port()}",
                          security=sec(pki, "monitor", password=None), users=users)
        mon = Monitor(cfg, src, outputs=[out], users=users)
        run = asyncio.create_task(mon.run())
        for _ in range(600):
            if out._server is not None and src._client is not None:
                break
            await asyncio.sleep(0.05)
        client = Client(out.url, timeout=4)
        await secure_client(client, sec(pki, "client"))
        await client.connect()
        try:
            idx = await client.get_namespace_index(MONITOR_NAMESPACE)
            play = asyncio.create_task(plc.play())
            lengths = set()
            while not run.done():
                try:
                    tension = await client.get_node(ua.NodeId("AFC.Tension", idx)).read_value()
                except ConnectionError:
                    break
                lengths.add(len(tension))
                await asyncio.sleep(0.05)
            report = await asyncio.wait_for(run, 60)
            await play
            return report, lengths, mon
        finally:
            await client.disconnect()
            await plc.stop()

    try:
        report, lengths, mon = asyncio.run(asyncio.wait_for(main(), 120))
    finally:
        _restore(levels)
    assert report.samples == data.time.size and report.malformed == 0
    assert mon.model.n in lengths
    assert np.isfinite(mon.snapshot().tension).all()
    assert PASSWORD not in caplog.text


async def _attempt(url: str, security: OpcUaSecurity | None) -> str:
    """``"ok"`` or the refusal's line, connecting as the service's source does."""
    src = OpcUaSource(url, points=[0], rate=100.0, security=security, connect_within=5)
    try:
        await src.connect()
    except DataError as exc:
        return str(exc)
    finally:
        await src.close()
    return "ok"


CASES = [
    ("right", "ok"),
    ("wrong password", "refused: wrong user name or password"),
    ("anonymous", "refused: this kind of login is not accepted"),
    ("None policy", "refused: the server offers no endpoint with this security policy"),
    ("untrusted certificate", "refused: the certificate is not trusted"),
]


def test_secure_server_refuses_what_it_should(pki, users, small, caplog):
    """One secure PLC, a client per case (one server: its start is most of the cost)."""
    cfg, data = small
    clients = {
        "right": sec(pki, "client"),
        "wrong password": sec(pki, "client", password="wrong"),
        "anonymous": sec(pki, "client", password=None),
        "None policy": sec(pki, "client", policy="none"),
        "untrusted certificate": sec(pki, "outsider"),
    }
    caplog.set_level(logging.DEBUG)
    levels = _loud_asyncua()

    async def main():
        plc = PlcServer(data, port=free_port(), security=sec(pki, "plc", password=None),
                        users=users)
        await plc.start()
        out = {}
        try:
            for case, _ in CASES:
                t0 = time.perf_counter()
                got = await _attempt(plc.url, clients[case])
                out[case] = got, time.perf_counter() - t0
            return out
        finally:
            await plc.stop()

    try:
        got = asyncio.run(asyncio.wait_for(main(), 60))
    finally:
        _restore(levels)
    for case, expect in CASES:
        line, took = got[case]
        assert line == expect or expect in line, (case, line)
        assert "\n" not in line
        assert took < 5, (case, took)  # refused at once, not retried until connect_within
        assert PASSWORD not in line
    assert PASSWORD not in caplog.text


def test_unsecured_channel_gets_no_session_on_a_secure_server(pki):
    """asyncua keeps a None-policy channel open for discovery; a client that skips the
    endpoint check and asks for an anonymous session through it is refused."""
    async def main():
        url = f"opc.tcp://127.0.0.1:{free_port()}"
        server = await new_server(url, "t", sec(pki, "plc", password=None))
        await server.start()
        c = Client(url, timeout=4)
        try:
            await c.connect_socket()
            await c.send_hello()
            await c.open_secure_channel()
            params = ua.CreateSessionParameters()
            params.ClientNonce = bytes(32)
            params.ClientDescription = ua.ApplicationDescription()
            params.ClientDescription.ApplicationUri = "urn:intruder"
            params.ClientDescription.ApplicationType = ua.ApplicationType.Client
            params.EndpointUrl, params.SessionName = url, "raw"
            params.RequestedSessionTimeout = 60000
            await c.uaclient.create_session(params)
            act = ua.ActivateSessionParameters()
            act.UserIdentityToken = ua.AnonymousIdentityToken()
            act.UserIdentityToken.PolicyId = "anonymous"
            with pytest.raises(ua.UaStatusCodeError, match="BadUserAccessDenied"):
                await c.uaclient.activate_session(act)
        finally:
            c.disconnect_socket()
            await server.stop()

    asyncio.run(asyncio.wait_for(main(), 60))


def test_users_refuse_anonymous_without_a_policy_too(pki, users, small):
    """Credentials configured, no policy: a session needs a user; the right one works."""
    cfg, data = small

    async def main():
        plc = PlcServer(data, port=free_port(), users=users)
        await plc.start()
        try:
            return (await _attempt(plc.url, None),
                    await _attempt(plc.url, sec(pki, "client", policy="none")),
                    await _attempt(plc.url, sec(pki, "client", policy="none",
                                                password="wrong")))
        finally:
            await plc.stop()

    anon, right, wrong = asyncio.run(asyncio.wait_for(main(), 60))
    assert "refused: this kind of login is not accepted" in anon
    assert right == "ok"
    assert "refused: wrong user name or password" in wrong


def test_bad_security_files_are_one_line(pki, tmp_path):
    missing = str(tmp_path / "nope.pem")
    cases = [
        (OpcUaSecurity(policy="Basic256Sha256", certificate=missing,
                       private_key=str(pki["client"][1])), "opcua_certificate .*cannot read"),
        (OpcUaSecurity(policy="Basic256Sha256", certificate=str(pki["root"] / "pw"),
                       private_key=str(pki["client"][1])), "not a PEM or DER certificate"),
        (OpcUaSecurity(user="op", password_file=missing), "opcua_password_file .*cannot read"),
        (dataclasses.replace(sec(pki, "client"), trusted=missing),
         "opcua_trusted .*expected a directory"),
    ]
    (tmp_path / "empty").write_text("")
    cases.append((OpcUaSecurity(user="op", password_file=str(tmp_path / "empty")),
                  "expected the password on its first line"))

    async def main(security):
        await secure_client(Client(f"opc.tcp://127.0.0.1:{free_port()}"), security)

    for security, match in cases:
        with pytest.raises(DataError, match=match) as info:
            asyncio.run(main(security))
        assert "\n" not in str(info.value)
        assert PASSWORD not in str(info.value)


@pytest.mark.parametrize("edit, match", [
    ({"opcua_security": "Basic256Sha256"}, "needs monitor.opcua_certificate"),
    ({"opcua_security": "Basic256Sha256", "opcua_certificate": "c.pem"},
     "needs monitor.opcua_private_key"),
    ({"opcua_certificate": "c.pem"},
     "opcua_certificate and monitor.opcua_private_key: expected both"),
    ({"opcua_user": "op"}, "opcua_user and monitor.opcua_password_file: expected both"),
    ({"opcua_password_file": "pw"}, "opcua_user and monitor.opcua_password_file"),
    ({"opcua_security": "Basic128Rsa15"}, "monitor.opcua_security = 'Basic128Rsa15'"),
])
def test_security_settings_are_validated(edit, match):
    doc = config_to_dict(load_preset("paper"))
    doc["monitor"].update(edit)
    with pytest.raises(ConfigError, match=match) as info:
        config_from_dict(doc)
    assert "\n" not in str(info.value)
