"""Test certificates made with the ``cryptography`` package: a CA and the certificates it
signs (OPC UA application certificates, a TLS server certificate for mosquitto), and a
mosquitto broker with a password file and a TLS listener."""

from __future__ import annotations

import datetime
import getpass
import ipaddress
import os
import shutil
import socket
import subprocess
import time
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import rsa
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

#: The ``[monitor]`` keys a Basic256Sha256 configuration needs to validate (file names
#: only: the validation does not read them).
SECURE_MONITOR = {"opcua_security": "Basic256Sha256", "opcua_certificate": "c.pem",
                  "opcua_private_key": "k.pem"}


def short_conveyor(ramp_time: float = 0.2):
    """The paper preset shortened to 20 links per strand, 4 tension sensors at 500 Hz."""
    import dataclasses

    from chaintension.config import load_preset

    base = load_preset("paper")
    return base.replace(
        conveyor=dataclasses.replace(base.conveyor, centre_distance=20 * base.chain.pitch),
        sensors=dataclasses.replace(base.sensors, tension_points=4, rate=500.0),
        drive=dataclasses.replace(base.drive, ramp_time=ramp_time))


def _key():
    return rsa.generate_private_key(public_exponent=65537, key_size=2048)


def _write(path: Path, cert, key) -> tuple[Path, Path]:
    path.parent.mkdir(parents=True, exist_ok=True)
    crt = path.with_suffix(".pem")
    crt.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    k = path.with_name(path.name + "-key.pem")
    k.write_bytes(key.private_bytes(serialization.Encoding.PEM,
                                    serialization.PrivateFormat.TraditionalOpenSSL,
                                    serialization.NoEncryption()))
    return crt, k


class Pki:
    """A CA under ``root`` that signs leaf certificates (valid for a day); with
    ``parent``, an intermediate CA that ``parent`` signs."""

    def __init__(self, root: Path, name: str = "chaintension test CA", *,
                 parent: Pki | None = None) -> None:
        self.root = Path(root)
        self.key = _key()
        subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
        issuer, signer = ((parent.cert.subject, parent.key) if parent is not None
                          else (subject, self.key))
        now = datetime.datetime.now(datetime.UTC)
        builder = (x509.CertificateBuilder().subject_name(subject).issuer_name(issuer)
                   .public_key(self.key.public_key()).serial_number(x509.random_serial_number())
                   .not_valid_before(now - datetime.timedelta(minutes=5))
                   .not_valid_after(now + datetime.timedelta(days=1))
                   .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
                   .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False,
                                                key_encipherment=False, data_encipherment=False,
                                                key_agreement=False, key_cert_sign=True,
                                                crl_sign=True, encipher_only=False,
                                                decipher_only=False), critical=True)
                   .add_extension(x509.SubjectKeyIdentifier.from_public_key(
                       self.key.public_key()), critical=False))
        if parent is not None:
            builder = builder.add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(
                parent.key.public_key()), critical=False)
        self.cert = builder.sign(signer, hashes.SHA256())
        self.ca_dir = self.root / "ca"
        self.ca_file, _ = _write(self.ca_dir / "ca", self.cert, self.key)
        (self.ca_dir / "ca-key.pem").unlink()  # the trust directory holds certificates only

    def intermediate(self, name: str) -> Pki:
        """An intermediate CA signed by this one, under ``root / name``."""
        return Pki(self.root / name, name, parent=self)

    def crl(self, path: Path, revoked: list[Path], *, stale: bool = False,
            der: bool = False) -> Path:
        """A revocation list signed by this CA naming the certificates of the files
        ``revoked``, written to ``path`` (PEM, or DER); ``stale``: its next update was
        due an hour ago."""
        now = datetime.datetime.now(datetime.UTC)
        last = now - datetime.timedelta(hours=2 if stale else 0, minutes=5)
        builder = (x509.CertificateRevocationListBuilder().issuer_name(self.cert.subject)
                   .last_update(last).next_update(last + datetime.timedelta(hours=1 if stale
                                                                              else 24)))
        for f in revoked:
            cert = x509.load_pem_x509_certificate(Path(f).read_bytes())
            builder = builder.add_revoked_certificate(
                x509.RevokedCertificateBuilder().serial_number(cert.serial_number)
                .revocation_date(last).build())
        crl = builder.sign(self.key, hashes.SHA256())
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(crl.public_bytes(serialization.Encoding.DER if der
                                          else serialization.Encoding.PEM))
        return path

    def leaf(self, name: str, *, uri: str | None = None, server: bool = True,
             client: bool = True, expired: bool = False,
             serial: int | None = None) -> tuple[Path, Path]:
        """A certificate for ``localhost`` / 127.0.0.1 (and the URI ``uri``); its files.
        ``expired``: its day of validity ended an hour ago; ``serial``: its serial number
        (default: random)."""
        key = _key()
        now = datetime.datetime.now(datetime.UTC)
        if expired:
            now -= datetime.timedelta(days=1, hours=1)
        alt = [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
        if uri:
            alt.append(x509.UniformResourceIdentifier(uri))
        usage = ([ExtendedKeyUsageOID.SERVER_AUTH] if server else []) + \
            ([ExtendedKeyUsageOID.CLIENT_AUTH] if client else [])
        cert = (x509.CertificateBuilder()
                .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
                .issuer_name(self.cert.subject).public_key(key.public_key())
                .serial_number(serial or x509.random_serial_number())
                .not_valid_before(now - datetime.timedelta(minutes=5))
                .not_valid_after(now + datetime.timedelta(days=1))
                .add_extension(x509.SubjectAlternativeName(alt), critical=False)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=True,
                                             key_encipherment=True, data_encipherment=True,
                                             key_agreement=False, key_cert_sign=False,
                                             crl_sign=False, encipher_only=False,
                                             decipher_only=False), critical=False)
                .add_extension(x509.ExtendedKeyUsage(usage), critical=False)
                .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()),
                               critical=False)
                .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(
                    self.key.public_key()), critical=False)
                .sign(self.key, hashes.SHA256()))
        return _write(self.root / name, cert, key)


# --------------------------------------------------------------------------- mosquitto
MOSQUITTO = shutil.which("mosquitto") or (
    "/usr/sbin/mosquitto" if os.access("/usr/sbin/mosquitto", os.X_OK) else None)
MOSQUITTO_PASSWD = shutil.which("mosquitto_passwd")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class SecureBroker:
    """A mosquitto on 127.0.0.1 that wants a user (a password file made with
    ``mosquitto_passwd``): a plain listener on ``port`` and, with ``pki``, a TLS listener
    on ``tls_port`` whose certificate ``pki`` signs and one on ``mtls_port`` that also
    requires a client certificate ``pki`` signs. Started and stopped by the tests."""

    def __init__(self, tmp_path: Path, users: dict[str, str], pki: Pki | None = None) -> None:
        self.port = free_port()
        self.tls_port = free_port() if pki is not None else None
        self.mtls_port = free_port() if pki is not None else None
        pw = tmp_path / "mosquitto.passwd"
        pw.touch()
        for user, password in users.items():
            subprocess.run([MOSQUITTO_PASSWD, "-b", str(pw), user, password], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        pw.chmod(0o600)
        # as root mosquitto would switch to the user "mosquitto", who cannot read tmp_path
        lines = [f"user {getpass.getuser()}", "per_listener_settings false",
                 "allow_anonymous false",
                 f"password_file {pw}", f"listener {self.port} 127.0.0.1"]
        if pki is not None:
            crt, key = pki.leaf("broker", client=False)
            tls = [f"cafile {pki.ca_file}", f"certfile {crt}", f"keyfile {key}"]
            lines += [f"listener {self.tls_port} 127.0.0.1", *tls,
                      f"listener {self.mtls_port} 127.0.0.1", *tls, "require_certificate true"]
        self.conf = tmp_path / "mosquitto.conf"
        self.conf.write_text("\n".join(lines) + "\n")
        self.log = tmp_path / "mosquitto.log"
        self.proc = None

    def start(self) -> None:
        with open(self.log, "wb") as log:
            self.proc = subprocess.Popen([MOSQUITTO, "-c", str(self.conf)], stdout=log,
                                         stderr=subprocess.STDOUT)
        deadline = time.time() + 10
        ports = [p for p in (self.port, self.tls_port, self.mtls_port) if p is not None]
        while time.time() < deadline:
            try:
                for p in ports:
                    socket.create_connection(("127.0.0.1", p), timeout=0.2).close()
                return
            except OSError:
                if self.proc.poll() is not None:
                    break
                time.sleep(0.05)
        self.kill()
        raise RuntimeError(f"mosquitto did not start: {self.log.read_text()[-500:]}")

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
