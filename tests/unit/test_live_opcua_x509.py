"""OPC UA login by certificate (X509 user identity tokens) and trust failures seen from the
client, against real asyncua servers and clients on localhost with certificates of a test
CA (the ``cryptography`` package): a trusted certificate logs in, beside user/password; an
untrusted, expired or unconfigured one is refused in one line; a client that does not
trust the server's certificate refuses it in one line (the ``opcua:`` source and ``ack``);
nothing secret reaches a log, asyncua at DEBUG included."""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import time
from pathlib import Path

import pytest

asyncua = pytest.importorskip("asyncua")
from livekit import SECURE_MONITOR, Pki, free_port, short_conveyor  # noqa: E402

from chaintension.config import config_from_dict, config_to_dict, load_preset  # noqa: E402
from chaintension.errors import ConfigError, DataError  # noqa: E402
from chaintension.live.auth import Users, hash_password  # noqa: E402
from chaintension.live.opcua_security import (  # noqa: E402
    CertificateLogins,
    OpcUaSecurity,
    new_server,
    secure_client,
)
from chaintension.live.opcua_server import acknowledge_remote  # noqa: E402
from chaintension.live.opcua_source import OpcUaSource  # noqa: E402
from chaintension.live.plc import PlcServer, plc_data  # noqa: E402

PASSWORD = "c0rrect-h0rse-x509"  # what must never show in a log or a message


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    """A CA; application certificates of the PLC, the monitor and a client; user
    certificates signed by it (one valid, one expired) and by another CA; a directory
    trusting the CA for logins and one trusting only the client's own certificate."""
    root = tmp_path_factory.mktemp("pki")
    ca = Pki(root)
    files = {"ca": ca, "root": root}
    for name in ("plc", "monitor", "client"):
        files[name] = ca.leaf(name, uri=f"urn:chaintension:test:{name}")
    files["operator"] = ca.leaf("operator")
    files["expired"] = ca.leaf("retired operator", expired=True)
    files["stranger"] = Pki(root / "other", name="another CA").leaf("stranger")
    # a server that nobody here trusts: its own CA, not in the clients' trust directory
    files["rogue"] = Pki(root / "rogue", name="rogue CA").leaf(
        "rogue plc", uri="urn:chaintension:test:plc")
    only = root / "only-operator"
    only.mkdir()
    (only / "operator.pem").write_bytes(files["operator"][0].read_bytes())
    (only / "README").write_text("certificates allowed to log in\n")
    files["only"] = only
    (root / "pw").write_text(PASSWORD + "\n")
    return files


@pytest.fixture(scope="module")
def users():
    return Users({"op": hash_password(PASSWORD, iterations=1000)})


@pytest.fixture(scope="module")
def data():
    return plc_data(short_conveyor(ramp_time=0.2), duration=0.2)


def app(pki, who: str, *, trusted: bool = True) -> OpcUaSecurity:
    """Basic256Sha256 with ``who``'s application certificate, trusting the test CA."""
    crt, key = pki[who]
    return OpcUaSecurity(policy="Basic256Sha256", certificate=str(crt), private_key=str(key),
                         trusted=str(pki["ca"].ca_dir) if trusted else "")


def login(pki, security: OpcUaSecurity, user_cert: str | None = None, *,
          password: bool = False) -> OpcUaSecurity:
    if user_cert is not None:
        crt, key = pki[user_cert]
        security = dataclasses.replace(security, user_certificate=str(crt),
                                       user_private_key=str(key))
    if password:
        security = dataclasses.replace(security, user="op",
                                       password_file=str(pki["root"] / "pw"))
    return security


async def _attempt(url: str, security: OpcUaSecurity) -> tuple[str, float]:
    """``"ok"`` or the refusal's line, connecting as the service's source does; seconds."""
    t0 = time.perf_counter()
    src = OpcUaSource(url, points=[0], rate=100.0, security=security, connect_within=5)
    try:
        await src.connect()
    except DataError as exc:
        return str(exc), time.perf_counter() - t0
    finally:
        await src.close()
    return "ok", time.perf_counter() - t0


@pytest.fixture
def loud(caplog):
    """asyncua's loggers at DEBUG (the package quiets them to ERROR), captured."""
    caplog.set_level(logging.DEBUG)
    names = ("asyncua", "asyncua.server", "asyncua.client")
    before = {n: logging.getLogger(n).level for n in names}
    for n in names:
        logging.getLogger(n).setLevel(logging.DEBUG)
    yield caplog
    for n, level in before.items():
        logging.getLogger(n).setLevel(level)


def _secret_free(text: str, pki) -> None:
    assert PASSWORD not in text
    for who in ("operator", "client", "plc"):
        key = pki[who][1].read_text()
        body = "".join(key.splitlines()[1:-1])
        assert body[:64] not in text.replace("\n", "")


def test_certificate_login_beside_password(pki, users, data, loud):
    """A secure PLC with users and logins by certificates of the test CA: a trusted user
    certificate logs in, as does the password; an expired one, one of another CA and
    anonymous are refused at once, in one line."""
    server = dataclasses.replace(app(pki, "plc"), user_trusted=str(pki["ca"].ca_dir))
    client = app(pki, "client")
    cases = {
        "certificate": (login(pki, client, "operator"), "ok"),
        "application certificate": (login(pki, client, "client"), "ok"),
        "password": (login(pki, client, password=True), "ok"),
        "expired": (login(pki, client, "expired"),
                    "refused: the certificate has expired or is not yet valid"),
        "other CA": (login(pki, client, "stranger"), "refused: the certificate is not trusted"),
        "anonymous": (client, "refused: this kind of login is not accepted"),
    }

    async def main():
        plc = PlcServer(data, port=free_port(), security=server, users=users)
        await plc.start()
        try:
            return {case: await _attempt(plc.url, sec) for case, (sec, _) in cases.items()}
        finally:
            await plc.stop()

    got = asyncio.run(asyncio.wait_for(main(), 90))
    for case, (_, expect) in cases.items():
        line, took = got[case]
        assert expect in line, (case, line)
        assert "\n" not in line and took < 5, (case, line, took)
    text = loud.text
    assert "certificate CN=retired operator" in text  # the server says whom it refused
    _secret_free(text, pki)


def test_certificate_only_server(pki, data):
    """No users file, logins by the certificates of one directory (one certificate, not
    the CA): that certificate logs in; a certificate the CA signed but the directory does
    not hold, a user name and anonymous sessions are refused."""
    server = dataclasses.replace(app(pki, "plc"), user_trusted=str(pki["only"]))
    client = app(pki, "client")

    async def main():
        plc = PlcServer(data, port=free_port(), security=server)
        await plc.start()
        try:
            return [(await _attempt(plc.url, s))[0] for s in (
                login(pki, client, "operator"), login(pki, client, "client"),
                login(pki, client, password=True), client)]
        finally:
            await plc.stop()

    ok, other, password, anonymous = asyncio.run(asyncio.wait_for(main(), 60))
    assert ok == "ok"
    assert "refused: the certificate is not trusted" in other
    assert "refused: this kind of login is not accepted" in password
    assert "refused: this kind of login is not accepted" in anonymous


def test_client_refuses_a_server_it_does_not_trust(pki, users, data, loud):
    """The PLC's certificate is of a CA the source does not trust: the ``opcua:`` source
    refuses at once in one line; so does ``ack`` (it connects the same way, before it looks
    for the monitor's namespace)."""
    rogue = app(pki, "rogue", trusted=False)

    async def main():
        plc = PlcServer(data, port=free_port(), security=rogue, users=users)
        await plc.start()
        try:
            src = await _attempt(plc.url, login(pki, app(pki, "client"), "operator"))
            t0 = time.perf_counter()
            try:
                await acknowledge_remote(plc.url, "all", user="op", password=PASSWORD,
                                         security=app(pki, "client"), timeout=5)
                ack = "ok", 0.0
            except DataError as exc:
                ack = str(exc), time.perf_counter() - t0
            return src, ack
        finally:
            await plc.stop()

    (src, took), (ack, ack_took) = asyncio.run(asyncio.wait_for(main(), 90))
    expect = "refused: the server's certificate is not trusted"
    assert expect in src and "\n" not in src and took < 5, (src, took)
    assert expect in ack and "\n" not in ack and ack_took < 5, (ack, ack_took)
    _secret_free(loud.text, pki)


def test_bad_user_certificate_files_are_one_line(pki, tmp_path):
    missing = str(tmp_path / "nope.pem")
    (tmp_path / "empty").mkdir()
    (tmp_path / "junk").write_text("not a key\n")
    crt, key = pki["operator"]
    policy = app(pki, "client")
    cases = [
        (OpcUaSecurity(user_certificate=str(crt), user_private_key=str(key)),
         "opcua_user_certificate needs a security policy"),
        (OpcUaSecurity(user_certificate=missing, user_private_key=str(key)),
         "opcua_user_certificate .*cannot read"),
        (OpcUaSecurity(user_certificate=str(pki["root"] / "pw"), user_private_key=str(key)),
         "opcua_user_certificate .*not a PEM or DER certificate"),
        (OpcUaSecurity(user_certificate=str(crt), user_private_key=missing),
         "opcua_user_private_key .*cannot read"),
        (OpcUaSecurity(user_certificate=str(crt), user_private_key=str(tmp_path / "junk")),
         "opcua_user_private_key .*not a PEM or DER private key"),
    ]

    async def client(security):
        from asyncua import Client
        await secure_client(Client(f"opc.tcp://127.0.0.1:{free_port()}"), security)

    for security, match in cases:
        if security.user_certificate and "policy" not in match:
            security = dataclasses.replace(policy, user_certificate=security.user_certificate,
                                           user_private_key=security.user_private_key)
        with pytest.raises(DataError, match=match) as info:
            asyncio.run(client(security))
        assert "\n" not in str(info.value)
    server = app(pki, "plc")
    for security, match in [
            (OpcUaSecurity(user_trusted=str(pki["only"])), "needs a security policy"),
            (dataclasses.replace(server, user_trusted=missing), "expected a directory"),
            (dataclasses.replace(server, user_trusted=str(tmp_path / "empty")),
             "holds no PEM or DER certificate")]:
        with pytest.raises(DataError, match=f"opcua_user_trusted .*{match}") as info:
            asyncio.run(new_server(f"opc.tcp://127.0.0.1:{free_port()}", "t", security))
        assert "\n" not in str(info.value)


def test_certificate_check_without_a_server(pki):
    """:class:`CertificateLogins` on its own: trusted, expired, other CA, garbage."""
    from cryptography import x509
    from cryptography.hazmat.primitives import serialization

    def der(who):
        cert = x509.load_pem_x509_certificate(Path(pki[who][0]).read_bytes())
        return cert.public_bytes(serialization.Encoding.DER)

    check = CertificateLogins([pki["ca"].cert]).check
    assert check(der("operator")) == (None, "CN=operator")
    assert check(der("expired"))[0] == "BadCertificateTimeInvalid"
    assert check(der("stranger"))[0] == "BadCertificateUntrusted"
    assert check(b"\x30\x03junk")[0] == "BadCertificateInvalid"
    assert check(der("operator") + der("client"))[0] is None  # a chain after it


SECURE = SECURE_MONITOR


@pytest.mark.parametrize("edit, match", [
    ({"opcua_user_certificate": "u.pem", "opcua_user_private_key": "k.pem",
      "opcua_security": "none"}, "opcua_user_certificate needs monitor.opcua_security"),
    ({"opcua_user_trusted": "dir", "opcua_security": "none"},
     "opcua_user_trusted needs monitor.opcua_security = 'Basic256Sha256'"),
    ({"opcua_user_certificate": "u.pem"},
     "opcua_user_certificate and monitor.opcua_user_private_key: expected both"),
    ({"opcua_user_private_key": "u-key.pem"}, "opcua_user_certificate and monitor"),
    ({"opcua_user_certificate": "u.pem", "opcua_user_private_key": "k.pem",
      "opcua_user": "op", "opcua_password_file": "pw"}, "expected one login"),
    ({"opcua_user_trusted": 3}, "monitor.opcua_user_trusted"),
])
def test_user_certificate_settings_are_validated(edit, match):
    doc = config_to_dict(load_preset("paper"))
    doc["monitor"].update({**SECURE, **edit})
    with pytest.raises(ConfigError, match=match) as info:
        config_from_dict(doc)
    assert "\n" not in str(info.value)


def test_user_certificate_settings_pass_validation():
    doc = config_to_dict(load_preset("paper"))
    doc["monitor"].update({**SECURE, "opcua_user_certificate": "u.pem",
                           "opcua_user_private_key": "u-key.pem", "opcua_user_trusted": "d"})
    mon = config_from_dict(doc).monitor
    sec = OpcUaSecurity.from_config(config_from_dict(doc))
    assert (sec.user_certificate, sec.user_private_key, sec.user_trusted) == \
        (mon.opcua_user_certificate, mon.opcua_user_private_key, "d")
