"""Certificate revocation lists and intermediate CAs for OPC UA (``[monitor] opcua_crl``),
on their own and against real asyncua servers and clients on localhost, with a test CA, an
intermediate CA and CRLs made with the ``cryptography`` package: a revoked login
certificate, a revoked application certificate (either side of the channel) and a
certificate whose intermediate is revoked are refused in one line; a CRL that no trusted
issuer signed is refused at start; a login through an intermediate sent with the
certificate is let in."""

from __future__ import annotations

import asyncio
import dataclasses
import logging
from pathlib import Path

import pytest

asyncua = pytest.importorskip("asyncua")
from cryptography import x509  # noqa: E402
from cryptography.hazmat.primitives import serialization  # noqa: E402
from livekit import SECURE_MONITOR, Pki, free_port, short_conveyor  # noqa: E402

from chaintension.config import config_from_dict, config_to_dict, load_preset  # noqa: E402
from chaintension.errors import ConfigError, DataError  # noqa: E402
from chaintension.live.opcua_security import (  # noqa: E402
    CertificateLogins,
    OpcUaSecurity,
    new_server,
)
from chaintension.live.opcua_source import OpcUaSource  # noqa: E402
from chaintension.live.plc import PlcServer, plc_data  # noqa: E402
from chaintension.live.revocation import Revocations  # noqa: E402


def _cert(path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(Path(path).read_bytes())


def _der(*paths) -> bytes:
    return b"".join(_cert(p).public_bytes(serialization.Encoding.DER) for p in paths)


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    """A root CA and an intermediate it signs; application and user certificates; a CRL
    directory of the root revoking one user, one client application and one intermediate."""
    root = tmp_path_factory.mktemp("pki")
    ca = Pki(root)
    inter = ca.intermediate("site CA")
    gone = ca.intermediate("closed site CA")
    f = {"ca": ca, "inter": inter, "root": root}
    for name in ("plc", "monitor", "client", "lost client"):
        f[name] = ca.leaf(name, uri=f"urn:chaintension:test:{name.replace(' ', '-')}")
    f["operator"] = ca.leaf("operator")
    f["revoked"] = ca.leaf("revoked operator")
    f["site"] = inter.leaf("site operator")
    f["gone"] = gone.leaf("closed-site operator")
    f["gone_ca"] = gone
    crl = root / "crl"
    ca.crl(crl / "root.crl", [f["revoked"][0], f["lost client"][0], gone.ca_file])
    (crl / "README").write_text("revocation lists of the test CA\n")
    f["crl"] = crl
    # the site operator's certificate file with its intermediate after it (a PEM bundle)
    bundle = root / "site-bundle.pem"
    bundle.write_bytes(Path(f["site"][0]).read_bytes() + inter.ca_file.read_bytes())
    f["site_bundle"] = (bundle, f["site"][1])
    gone_bundle = root / "gone-bundle.pem"
    gone_bundle.write_bytes(Path(f["gone"][0]).read_bytes() + gone.ca_file.read_bytes())
    f["gone_bundle"] = (gone_bundle, f["gone"][1])
    return f


def test_revocations_name_what_their_issuer_revoked(pki):
    rev = Revocations.from_directory(str(pki["crl"]), [pki["ca"].cert])
    assert len(rev) == 1  # the README is skipped
    assert rev.revoked(_cert(pki["revoked"][0]))
    assert rev.revoked(_cert(pki["lost client"][0]))
    assert rev.revoked(pki["gone_ca"].cert)
    assert not rev.revoked(_cert(pki["operator"][0]))
    assert not rev.revoked(pki["ca"].cert)
    # the same serial number under another issuer is not revoked: a serial is unique per
    # issuer only (asyncua's own check matches serials alone)
    twin = pki["inter"].leaf("twin", serial=_cert(pki["revoked"][0]).serial_number)[0]
    assert _cert(twin).serial_number == _cert(pki["revoked"][0]).serial_number
    assert not rev.revoked(_cert(twin))


def test_a_der_crl_and_a_stale_one_are_read(pki, tmp_path, caplog):
    pki["ca"].crl(tmp_path / "der" / "root.der", [pki["revoked"][0]], der=True)
    assert Revocations.from_directory(str(tmp_path / "der"), [pki["ca"].cert]).revoked(
        _cert(pki["revoked"][0]))
    pki["ca"].crl(tmp_path / "stale" / "root.pem", [pki["revoked"][0]], stale=True)
    caplog.set_level(logging.WARNING, logger="chaintension.live.opcua")
    rev = Revocations.from_directory(str(tmp_path / "stale"), [pki["ca"].cert])
    assert rev.revoked(_cert(pki["revoked"][0]))  # what it revoked stays revoked
    assert "stale" in caplog.text


def test_bad_crl_directories_are_one_line(pki, tmp_path):
    forger = Pki(tmp_path / "forger")  # the same name as the test CA, another key
    forger.crl(tmp_path / "forged" / "root.crl", [pki["operator"][0]])
    Pki(tmp_path / "other", name="another CA").crl(tmp_path / "foreign" / "x.pem", [])
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "x.crl").write_text("not a CRL\n")
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "README").write_text("nothing\n")
    for where, match in [
            ("forged", "root.crl.*not signed by a trusted certificate"),
            ("foreign", "not signed by a trusted certificate \\(issuer CN=another CA\\)"),
            ("junk", "x.crl.*not a PEM or DER certificate revocation list"),
            ("empty", "holds no PEM or DER certificate revocation list"),
            ("nowhere", "expected a directory")]:
        with pytest.raises(DataError, match=f"monitor.opcua_crl .*{match}") as info:
            Revocations.from_directory(str(tmp_path / where), [pki["ca"].cert])
        assert "\n" not in str(info.value)


def test_certificate_logins_follow_intermediates_and_revocations(pki):
    rev = Revocations.from_directory(str(pki["crl"]), [pki["ca"].cert])
    check = CertificateLogins([pki["ca"].cert], rev).check
    assert check(_der(pki["operator"][0])) == (None, "CN=operator")
    assert check(_der(pki["revoked"][0]))[0] == "BadCertificateRevoked"
    # signed by an intermediate: let in with the intermediate sent after it, not without
    assert check(_der(pki["site"][0], pki["inter"].ca_file)) == (None, "CN=site operator")
    assert check(_der(pki["site"][0]))[0] == "BadCertificateUntrusted"
    # a revoked intermediate revokes what it signed
    assert check(_der(pki["gone"][0], pki["gone_ca"].ca_file))[0] == "BadCertificateRevoked"
    # without revocation lists, the same path is let in
    assert CertificateLogins([pki["ca"].cert]).check(
        _der(pki["gone"][0], pki["gone_ca"].ca_file))[0] is None


def _app(pki, who: str, *, crl: bool = True) -> OpcUaSecurity:
    crt, key = pki[who]
    return OpcUaSecurity(policy="Basic256Sha256", certificate=str(crt), private_key=str(key),
                         trusted=str(pki["ca"].ca_dir), crl=str(pki["crl"]) if crl else "")


def _as(security: OpcUaSecurity, pki, who: str) -> OpcUaSecurity:
    crt, key = pki[who]
    return dataclasses.replace(security, user_certificate=str(crt), user_private_key=str(key))


async def _attempt(url: str, security: OpcUaSecurity) -> str:
    src = OpcUaSource(url, points=[0], rate=100.0, security=security, connect_within=5)
    try:
        await src.connect()
    except DataError as exc:
        assert "\n" not in str(exc)
        return str(exc)
    finally:
        await src.close()
    return "ok"


@pytest.fixture(scope="module")
def data():
    return plc_data(short_conveyor(ramp_time=0.2), duration=0.2)


def test_revoked_certificates_are_refused_by_a_live_server_and_client(pki, data):
    """A secure PLC with logins by the test CA's certificates and its CRL: a trusted user
    certificate and one of the intermediate (sent in the user's PEM bundle) log in; a
    revoked user, a user whose intermediate is revoked and a revoked client application
    are refused in one line; a source with the CRL refuses a PLC whose certificate it
    lists."""
    server = dataclasses.replace(_app(pki, "plc"), user_trusted=str(pki["ca"].ca_dir))
    client = _app(pki, "client")
    cases = {
        "trusted user": (_as(client, pki, "operator"), "ok"),
        "through the intermediate": (_as(client, pki, "site_bundle"), "ok"),
        "revoked user": (_as(client, pki, "revoked"), "refused: the certificate is revoked"),
        "revoked intermediate": (_as(client, pki, "gone_bundle"),
                                 "refused: the certificate is revoked"),
        "revoked application": (_as(_app(pki, "lost client"), pki, "operator"),
                                "refused: the certificate is revoked"),
    }

    async def main():
        plc = PlcServer(data, port=free_port(), security=server)
        await plc.start()
        try:
            got = {case: await _attempt(plc.url, sec) for case, (sec, _) in cases.items()}
        finally:
            await plc.stop()
        # the client's side: a CRL that lists the PLC's own certificate
        crl = pki["root"] / "crl-plc"
        pki["ca"].crl(crl / "root.crl", [pki["plc"][0]])
        plc = PlcServer(data, port=free_port(), security=dataclasses.replace(
            server, crl=""))
        await plc.start()
        try:
            got["revoked server"] = await _attempt(plc.url, dataclasses.replace(
                _as(client, pki, "operator"), crl=str(crl)))
        finally:
            await plc.stop()
        return got

    got = asyncio.run(asyncio.wait_for(main(), 120))
    for case, (_, expect) in cases.items():
        assert expect in got[case], (case, got[case])
    assert "the server's certificate is revoked here" in got["revoked server"]


def test_a_server_refuses_to_start_on_a_crl_no_trusted_issuer_signed(pki, tmp_path):
    Pki(tmp_path / "other", name="another CA").crl(tmp_path / "foreign" / "x.crl", [])
    bad = dataclasses.replace(_app(pki, "plc"), crl=str(tmp_path / "foreign"))
    with pytest.raises(DataError, match="opcua_crl .*not signed by a trusted certificate"):
        asyncio.run(new_server(f"opc.tcp://127.0.0.1:{free_port()}", "t", bad))
    plain = OpcUaSecurity(crl=str(pki["crl"]))
    with pytest.raises(DataError, match="opcua_crl needs a security policy"):
        asyncio.run(new_server(f"opc.tcp://127.0.0.1:{free_port()}", "t", plain))


SECURE = SECURE_MONITOR


@pytest.mark.parametrize("edit, match", [
    ({"opcua_crl": "crl", "opcua_security": "none", "opcua_certificate": "",
      "opcua_private_key": ""}, "opcua_crl needs monitor.opcua_security"),
    ({"opcua_crl": "crl"}, "opcua_crl needs monitor.opcua_trusted or"),
    ({"opcua_crl": 3}, "monitor.opcua_crl"),
])
def test_crl_settings_are_validated(edit, match):
    doc = config_to_dict(load_preset("paper"))
    doc["monitor"].update({**SECURE, **edit})
    with pytest.raises(ConfigError, match=match) as info:
        config_from_dict(doc)
    assert "\n" not in str(info.value)


def test_crl_setting_reaches_the_security():
    doc = config_to_dict(load_preset("paper"))
    doc["monitor"].update({**SECURE, "opcua_trusted": "t", "opcua_crl": "crl"})
    assert OpcUaSecurity.from_config(config_from_dict(doc)).crl == "crl"
