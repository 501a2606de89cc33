"""OPC UA security for the service's servers and its client: policy, certificates, users.

With ``[monitor] opcua_security = "Basic256Sha256"`` the servers (the monitor's output,
``chaintension plc``) offer one endpoint, Basic256Sha256 with SignAndEncrypt, and no
unsecured one; the ``opcua:`` source connects through it. Each side presents the
application certificate ``opcua_certificate`` (key ``opcua_private_key``); with
``opcua_trusted`` (a directory of certificates) a peer's certificate must be one of them
or signed by one, else the secure channel is refused.

Who may open a session: with a users file (``[monitor] users_file``, the salted hashes of
:mod:`chaintension.live.auth`) only its users, by user name and password, and anonymous
sessions are refused; without one, anyone (on localhost by default). The source logs in as
``opcua_user`` with the first line of ``opcua_password_file``.

Login by certificate (an X509 user identity token, over Basic256Sha256 only: the token
signs the server's certificate): with ``opcua_user_trusted`` (a directory of certificates)
the servers also let in a client that presents a certificate that is one of them or signed
by one, in its time range, and proves it holds the key (the token's signature over the
server's certificate and nonce, which asyncua checks); anonymous sessions are then refused.
asyncua checks only that signature, not whom the certificate belongs to, nor when it
expires: :class:`_Access` does (with ``cryptography``'s X.509 path validation and
asyncua's CA policy); intermediate CA certificates appended to the token's certificate
(OPC UA Part 6, 6.2.3) build the path to a trusted one. The ``opcua:`` source logs in so
with ``opcua_user_certificate`` and ``opcua_user_private_key`` (which may be the
application's own pair). ``ack`` logs in by user name and password only: acknowledging is
an operator's act, checked against the users file (the ``Acknowledge`` method takes the
same user and password), not a machine's.

Revocation: with ``opcua_crl`` (a directory of CRLs, :mod:`.revocation`) a peer's
application certificate (on the servers and on the clients) and a login certificate, or
any certificate of its path, that a trusted issuer's CRL lists are refused
(``BadCertificateRevoked``). For the secure channel an intermediate CA must be in
``opcua_trusted`` itself: asyncua builds no path for it.

The cryptography is asyncua's (on the ``cryptography`` package); this module only wires
the configuration to it. No password is kept in an object's ``repr``, written to a log or
put into an error message.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from asyncua import Client, Server, ua
from asyncua.common.utils import ServiceError
from asyncua.crypto.permission_rules import User, UserRole
from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256
from asyncua.crypto.truststore import TrustStore
from asyncua.crypto.uacrypto import CertProperties
from asyncua.crypto.validator import CertificateValidator, CertificateValidatorOptions
from asyncua.server.user_managers import UserManager
from cryptography import x509
from cryptography.hazmat.primitives import serialization
from cryptography.x509 import verification

from ..errors import DataError
from .auth import Users
from .revocation import Revocations

__all__ = ["CertificateLogins", "OpcUaSecurity", "REFUSALS", "new_server", "secure_client",
           "refusal"]

_log = logging.getLogger("chaintension.live.opcua")

#: Status codes by which a server refuses a client's credentials or channel: retrying
#: with the same settings cannot help, so the client stops with one line.
REFUSALS = {
    "BadUserAccessDenied": "wrong user name or password",
    "BadIdentityTokenRejected": "this kind of login is not accepted (anonymous, while the "
                                "server wants a user)",
    "BadIdentityTokenInvalid": "the login could not be read",
    "BadSecurityPolicyRejected": "the security policy is not offered",
    "BadSecurityModeRejected": "the security mode is not offered",
    "BadCertificateUntrusted": "the certificate is not trusted",
    "BadCertificateInvalid": "the certificate is invalid",
    "BadCertificateUriInvalid": "the certificate's application URI does not match",
    "BadCertificateTimeInvalid": "the certificate has expired or is not yet valid",
    "BadCertificateUseNotAllowed": "the certificate may not be used for this",
    "BadCertificateRevoked": "the certificate is revoked",
    "BadSecurityChecksFailed": "the security checks failed",
}


class _RedactLogin(logging.Filter):
    """asyncua's client logs every request it sends at DEBUG, the ActivateSession request
    with the user's password in clear (the token is not encrypted itself when the channel
    is); such a record is cut to its first words, whatever the log level."""

    def filter(self, record: logging.LogRecord) -> bool:
        try:
            text = record.getMessage()
        except Exception:  # noqa: BLE001 - a record that cannot be formatted: let it be
            return True
        if "UserNameIdentityToken" in text or "Password=" in text:
            record.msg, record.args = "%s (login details left out)", (text[:40],)
        return True


for _name in ("asyncua.client.ua_client.UASocketProtocol", "asyncua.client.ua_client",
              "asyncua.client.client", "asyncua.client.ua_session.UaSession"):
    _logger = logging.getLogger(_name)
    if not any(isinstance(f, _RedactLogin) for f in _logger.filters):
        _logger.addFilter(_RedactLogin())


def refusal(exc: BaseException) -> str | None:
    """What a refused connection means (a line), or ``None`` for another failure."""
    text = f"{type(exc).__name__} {exc}"
    # this client's own check of the server's certificate: asyncua raises the status as
    # from a ServiceError (a refusal by the server comes in its response instead)
    ours = isinstance(exc.__cause__, ServiceError)
    for code, meaning in REFUSALS.items():
        if code in text:
            if ours and meaning.startswith("the certificate"):
                meaning = "the server's " + meaning[len("the "):] + " here"
            return f"{meaning} ({code})"
    if isinstance(exc, ua.UaError) and "No matching endpoints" in str(exc):
        return "the server offers no endpoint with this security policy"
    return None


@dataclass(frozen=True)
class OpcUaSecurity:
    """The OPC UA security settings of ``[monitor]`` (file names, never a password).

    Attributes
    ----------
    policy : str
        ``"none"`` or ``"Basic256Sha256"`` (SignAndEncrypt).
    certificate, private_key : str
        This application's certificate and key, PEM or DER files.
    trusted : str
        Directory of trusted peer certificates (empty: any peer certificate).
    user, password_file : str
        The client's login (a file whose first line is the password).
    user_certificate, user_private_key : str
        The client's login by certificate (X509 user identity), PEM or DER files.
    user_trusted : str
        Servers: directory of the certificates (or their CAs) that may log in by
        certificate (empty: no login by certificate).
    crl : str
        Directory of certificate revocation lists of the trusted issuers (empty: none).
    """

    policy: str = "none"
    certificate: str = ""
    private_key: str = ""
    trusted: str = ""
    user: str = ""
    password_file: str = ""
    user_certificate: str = ""
    user_private_key: str = ""
    user_trusted: str = ""
    crl: str = ""

    @classmethod
    def from_config(cls, cfg) -> OpcUaSecurity:
        """The settings of a :class:`~chaintension.config.ConveyorConfig`'s ``[monitor]``."""
        m = cfg.monitor
        return cls(policy=m.opcua_security, certificate=m.opcua_certificate,
                   private_key=m.opcua_private_key, trusted=m.opcua_trusted,
                   user=m.opcua_user, password_file=m.opcua_password_file,
                   user_certificate=m.opcua_user_certificate,
                   user_private_key=m.opcua_user_private_key,
                   user_trusted=m.opcua_user_trusted, crl=m.opcua_crl)

    @property
    def secure(self) -> bool:
        return self.policy != "none"

    def password(self) -> str:
        """The first line of :attr:`password_file` (read when connecting).

        Raises
        ------
        DataError
            The file cannot be read or is empty (the message names the file only).
        """
        return read_secret(self.password_file, "monitor.opcua_password_file")

    def application_uri(self) -> str | None:
        """The URI in the certificate's subject alternative names (``None``: none)."""
        if not self.certificate:
            return None
        cert = _load_certificate(self.certificate)
        try:
            san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName)
        except x509.ExtensionNotFound:
            return None
        uris = san.value.get_values_for_type(x509.UniformResourceIdentifier)
        return uris[0] if uris else None


def read_secret(path: str, key: str) -> str:
    """The first line of the file ``path`` (a password), for the setting ``key``.

    Raises
    ------
    DataError
        Unreadable or empty; the message names the file, never its content.
    """
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{key} {path!r}: cannot read it "
                        f"({getattr(exc, 'strerror', None) or type(exc).__name__})") from None
    if not lines or not lines[0]:
        raise DataError(f"{key} {path!r}: expected the password on its first line")
    return lines[0]


def _load_certificate(path: str, key: str = "monitor.opcua_certificate") -> x509.Certificate:
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise DataError(f"{key} {path!r}: cannot read it "
                        f"({exc.strerror or exc})") from None
    try:
        return (x509.load_pem_x509_certificate(data) if b"-----BEGIN" in data
                else x509.load_der_x509_certificate(data))
    except ValueError:
        raise DataError(f"{key} {path!r}: not a PEM or DER certificate") from None


def _pem_chain(path: str) -> list[bytes]:
    """The certificates of a PEM file, as DER, in their order (``[]`` for a DER file)."""
    data = Path(path).read_bytes()
    if b"-----BEGIN" not in data:
        return []
    try:
        return [c.public_bytes(serialization.Encoding.DER)
                for c in x509.load_pem_x509_certificates(data)]
    except ValueError:
        return []


def _check_key(path: str, key: str = "monitor.opcua_private_key") -> None:
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise DataError(f"{key} {path!r}: cannot read it "
                        f"({exc.strerror or exc})") from None
    if not data:
        raise DataError(f"{key} {path!r}: the file is empty")


def _trusted_certificates(directory: str, key: str = "monitor.opcua_user_trusted"
                          ) -> list[x509.Certificate]:
    """The certificates of a trust directory (files that are none are skipped: a
    directory may hold a README; an empty result is an error)."""
    where = Path(directory)
    if not where.is_dir():
        raise DataError(f"{key} {directory!r}: expected a directory of trusted certificates")
    certs = []
    for f in sorted(where.iterdir()):
        if f.is_file():
            try:
                certs.append(_load_certificate(str(f), key))
            except DataError:
                continue
    if not certs:
        raise DataError(f"{key} {directory!r}: holds no PEM or DER certificate")
    return certs


def _revocations(security: OpcUaSecurity,
                 user_trusted: list[x509.Certificate] | None = None) -> Revocations | None:
    """The CRLs of ``security.crl``, checked against both trust directories
    (``user_trusted``: the certificates of ``security.user_trusted``, if already read)."""
    if not security.crl:
        return None
    if not security.secure:
        raise DataError("monitor.opcua_crl needs a security policy (without one no "
                        "certificate is checked)")
    issuers = (_trusted_certificates(security.trusted, "monitor.opcua_trusted")
               if security.trusted else [])
    if user_trusted is None and security.user_trusted:
        user_trusted = _trusted_certificates(security.user_trusted)
    issuers += user_trusted or []
    if not issuers:
        raise DataError("monitor.opcua_crl needs monitor.opcua_trusted or "
                        "monitor.opcua_user_trusted (the issuers whose lists it holds)")
    return Revocations.from_directory(security.crl, issuers)


def _split_der(data: bytes) -> list[bytes]:
    """The DER elements of ``data``, one after another (a token's certificate may have
    its chain appended: OPC UA Part 6, 6.2.3); bytes that are no DER element end it."""
    out, at = [], 0
    while at + 2 <= len(data) and data[at] == 0x30:
        n = data[at + 1]
        if n < 0x80:
            head, size = 2, n
        else:
            k = n & 0x7F
            head, size = 2 + k, int.from_bytes(data[at + 2:at + 2 + k], "big")
        out.append(data[at:at + head + size])
        at += head + size
    return out or [data]


class CertificateLogins:
    """Who may log in by certificate: one of ``trusted`` or signed by one of them (through
    the intermediates sent with it), in its time range, and none of its path revoked
    (:meth:`check`, the OPC UA status code of a refusal or ``None``).

    Parameters
    ----------
    trusted : list of cryptography.x509.Certificate
    revocations : Revocations, optional
    """

    def __init__(self, trusted: list[x509.Certificate],
                 revocations: Revocations | None = None) -> None:
        self._store = verification.Store(trusted)
        self._revocations = revocations
        # asyncua's policy: a CA needs basicConstraints ca=true, a leaf is not picky
        self._builder = TrustStore([], []).policy_builder

    def check(self, der: bytes) -> tuple[str | None, str]:
        """``(refusal status code or None, the certificate's subject)`` for a DER
        certificate, the user's first, then any intermediate CA certificates."""
        try:
            cert, *chain = [x509.load_der_x509_certificate(d) for d in _split_der(der)]
        except ValueError:
            return "BadCertificateInvalid", "?"
        who = cert.subject.rfc4514_string()
        now = datetime.now(UTC)
        if not cert.not_valid_before_utc <= now <= cert.not_valid_after_utc:
            return "BadCertificateTimeInvalid", who
        try:
            path = (self._builder.store(self._store).time(now).build_client_verifier()
                    .verify(cert, chain).chain)
        except (verification.VerificationError, ValueError):
            return "BadCertificateUntrusted", who
        if self._revocations is not None and any(self._revocations.revoked(c) for c in path):
            return "BadCertificateRevoked", who
        return None, who


class _Validator(CertificateValidator):
    """asyncua's check of a peer's application certificate (time range, trust), then
    :class:`Revocations`'."""

    def __init__(self, options, store, revocations: Revocations | None) -> None:
        super().__init__(options, store)
        self._revocations = revocations

    async def validate(self, cert, app_description) -> None:
        await super().validate(cert, app_description)
        if self._revocations is not None and self._revocations.revoked(cert):
            _log.warning("OPC UA secure channel refused: certificate %s is revoked",
                         cert.subject.rfc4514_string())
            raise ServiceError(ua.StatusCodes.BadCertificateRevoked)


async def _validator(trusted: str, peer: CertificateValidatorOptions,
                     revocations: Revocations | None = None) -> CertificateValidator:
    where = Path(trusted)
    if not where.is_dir():
        raise DataError(f"monitor.opcua_trusted {trusted!r}: expected a directory of "
                        "trusted certificates")
    store = TrustStore([where], [])
    await store.load()
    opts = (CertificateValidatorOptions.TIME_RANGE | CertificateValidatorOptions.TRUSTED
            | peer)
    return _Validator(opts, store, revocations)


class _Access(UserManager):
    """Who may activate a session (asyncua asks this on every ActivateSession).

    ``certificate`` is the client's certificate from the secure channel (for a user name or
    anonymous login), proven by the channel's handshake: empty on an unsecured channel.
    asyncua keeps the unsecured channel open on a server that offers only Basic256Sha256
    (discovery needs it) and would let a session through it; with a security policy that
    is refused here.
    """

    def __init__(self, users: Users | None, *, secure: bool,
                 certificates: CertificateLogins | None = None) -> None:
        self.users = users if users is not None and users.hashes else None
        self.secure = secure
        self.certificates = certificates
        #: The user certificate (DER) whose token signature asyncua has just verified:
        #: :meth:`get_user` is called next, in the same call (see :func:`new_server`).
        self.x509 = None

    def get_user(self, iserver, username=None, password=None, certificate=None):
        x509_token, self.x509 = self.x509, None
        if x509_token is not None and certificate == x509_token:
            return self._by_certificate(certificate)
        if self.secure and not certificate:
            _log.warning("OPC UA session refused: not over a secure channel")
            return None
        if self.users is None and self.certificates is None:
            return User(role=UserRole.User)
        if self.users is None:
            return None
        if username is None or password is None:
            return None
        if isinstance(password, bytes):
            try:
                password = password.decode("utf-8")
            except UnicodeDecodeError:
                return None
        if not self.users.check(username, password):
            _log.warning("OPC UA session refused: user %r, wrong user name or password",
                         username)
            return None
        return User(role=UserRole.User, name=username)

    def _by_certificate(self, der: bytes):
        if self.certificates is None:
            _log.warning("OPC UA session refused: login by certificate is not configured")
            return None
        code, who = self.certificates.check(der)
        if code is not None:
            _log.warning("OPC UA session refused: certificate %s, %s (%s)", who,
                         REFUSALS[code], code)
            raise ServiceError(getattr(ua.StatusCodes, code))
        return User(role=UserRole.User, name=who)


def _guard_sessions(server: Server, access: _Access) -> None:
    """Hook asyncua's session handling on the instance ``server`` (its internals: asyncua
    offers no hook for either):

    - an X509 user token's certificate is marked for :meth:`_Access.get_user` once asyncua
      has verified its signature (``verify_x509_token``, called just before ``get_user``
      in ``InternalSession.activate_session``), so that it is told from the channel's
      certificate, which ``get_user`` gets for other tokens;
    - with a security policy, a session over the unsecured channel (kept for discovery) is
      refused whatever its token: ``activate_session`` gets the channel's certificate.
    """
    iserver = server.iserver
    verify, create = iserver.verify_x509_token, iserver.create_session

    def verify_x509_token(isession, token, signature):
        der = verify(isession, token, signature)
        access.x509 = der
        return der

    def create_session(*args, **kwargs):
        session = create(*args, **kwargs)
        activate = session.activate_session

        def activate_session(params, peer_certificate):
            if access.secure and not peer_certificate:
                _log.warning("OPC UA session refused: not over a secure channel")
                raise ServiceError(ua.StatusCodes.BadUserAccessDenied)
            return activate(params, peer_certificate)

        session.activate_session = activate_session
        return session

    iserver.verify_x509_token = verify_x509_token
    iserver.create_session = create_session


async def new_server(url: str, name: str, security: OpcUaSecurity | None = None,
                     users: Users | None = None) -> Server:
    """An initialised (not started) asyncua server at ``url`` with ``security``.

    Parameters
    ----------
    url : str
        ``opc.tcp://HOST:PORT``.
    name : str
        The server's name.
    security : OpcUaSecurity, optional
        Default: no security policy.
    users : Users, optional
        When it has users, only they may open a session (anonymous refused).

    Raises
    ------
    DataError
        A certificate, key or trust directory that cannot be read.
    """
    security = security or OpcUaSecurity()
    login = users is not None and bool(users.hashes)
    if security.user_trusted and not security.secure:
        raise DataError("monitor.opcua_user_trusted needs a security policy (a login by "
                        "certificate signs the server's certificate)")
    logins = _trusted_certificates(security.user_trusted) if security.user_trusted else None
    revocations = _revocations(security, logins)
    certificates = CertificateLogins(logins, revocations) if logins is not None else None
    access = _Access(users, secure=security.secure, certificates=certificates)
    server = Server(user_manager=access)
    await server.init()
    _guard_sessions(server, access)
    server.set_endpoint(url)
    server.set_server_name(name)
    if security.secure:
        _load_certificate(security.certificate)
        _check_key(security.private_key)
        uri = security.application_uri()
        if uri:
            await server.set_application_uri(uri)
        await server.load_certificate(security.certificate)
        await server.load_private_key(security.private_key)
        server.set_security_policy([ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt])
        if security.trusted:
            server.set_certificate_validator(await _validator(
                security.trusted, CertificateValidatorOptions.PEER_CLIENT, revocations))
    else:
        server.set_security_policy([ua.SecurityPolicyType.NoSecurity])
    tokens = ([ua.UserNameIdentityToken] if login else []) + \
        ([ua.X509IdentityToken] if certificates is not None else [])
    server.set_identity_tokens(tokens or [ua.AnonymousIdentityToken,
                                          ua.UserNameIdentityToken])
    return server


async def secure_client(client: Client, security: OpcUaSecurity | None) -> None:
    """Set ``client`` up with ``security`` (before ``connect``).

    Raises
    ------
    DataError
        A certificate, key, trust directory or password file that cannot be read.
    """
    if security is None:
        return
    if security.user_certificate:
        if not security.secure:
            raise DataError("monitor.opcua_user_certificate needs a security policy (a "
                            "login by certificate signs the server's certificate)")
        _load_certificate(security.user_certificate, "monitor.opcua_user_certificate")
        _check_key(security.user_private_key, "monitor.opcua_user_private_key")
        try:
            await client.load_client_certificate(security.user_certificate)
            await client.load_private_key(security.user_private_key)
            # a PEM file may hold the user's certificate and then its intermediate CAs:
            # they are sent after it, for the server to build the path to its trust
            chain = _pem_chain(security.user_certificate)[1:]
            if chain:
                await client.load_client_chain([CertProperties(c, "der") for c in chain])
        except (ValueError, TypeError):
            raise DataError(f"monitor.opcua_user_private_key {security.user_private_key!r}: "
                            "not a PEM or DER private key (without a password)") from None
    if security.secure:
        _load_certificate(security.certificate)
        _check_key(security.private_key)
        uri = security.application_uri()
        if uri:
            client.application_uri = uri
        if security.trusted:
            client.certificate_validator = await _validator(
                security.trusted, CertificateValidatorOptions.PEER_SERVER,
                _revocations(security))
        await client.set_security(SecurityPolicyBasic256Sha256,
                                  certificate=security.certificate,
                                  private_key=security.private_key,
                                  mode=ua.MessageSecurityMode.SignAndEncrypt)
    if security.user:
        client.set_user(security.user)
        client.set_password(security.password())


