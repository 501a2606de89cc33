"""Certificate revocation lists (CRLs) for the OPC UA servers and clients.

With ``[monitor] opcua_crl`` (a directory of CRLs, PEM or DER) a peer's application
certificate and a user's login certificate are refused when a CRL lists them, as a PKI's
operators expect after a key was lost or a person left. Each CRL is only believed when it
is signed by one of the trusted certificates (``opcua_trusted``, ``opcua_user_trusted``):
a CRL from anyone else is refused when the server or client starts, in one line. A CRL
past its ``nextUpdate`` is still used (what it revokes stays revoked) and a warning says it
is stale.

Why not asyncua's own: its ``TrustStore`` matches revoked certificates by serial number
alone (serials are unique per issuer only) and never checks a CRL's signature, so a CRL
dropped in the directory by anyone would revoke, or claim to revoke, whatever it names.
The parsing and the signature checks are ``cryptography``'s.
"""

from __future__ import annotations

import logging
from datetime import UTC, datetime
from pathlib import Path

from cryptography import x509

from ..errors import DataError

__all__ = ["Revocations"]

_log = logging.getLogger("chaintension.live.opcua")


def _load_crl(path: Path, key: str) -> x509.CertificateRevocationList:
    data = path.read_bytes()
    try:
        return (x509.load_pem_x509_crl(data) if b"-----BEGIN" in data
                else x509.load_der_x509_crl(data))
    except ValueError:
        raise DataError(f"{key} {str(path)!r}: not a PEM or DER certificate revocation "
                        "list") from None


class Revocations:
    """The revocation lists of trusted issuers.

    Parameters
    ----------
    crls : list of cryptography.x509.CertificateRevocationList
        Lists whose signatures were checked (use :meth:`from_directory`).
    """

    def __init__(self, crls: list[x509.CertificateRevocationList]) -> None:
        self._crls = list(crls)

    def __len__(self) -> int:
        return len(self._crls)

    @classmethod
    def from_directory(cls, directory: str, issuers: list[x509.Certificate], *,
                       key: str = "monitor.opcua_crl",
                       now: datetime | None = None) -> Revocations:
        """The CRLs of ``directory`` (every file that is one; other files, e.g. a README,
        are skipped), each checked against ``issuers``.

        Raises
        ------
        DataError
            Not a directory, no CRL in it, a file named ``*.crl`` that is none, or a CRL
            that no certificate of ``issuers`` signed (one line, naming the file).
        """
        where = Path(directory)
        if not where.is_dir():
            raise DataError(f"{key} {directory!r}: expected a directory of certificate "
                            "revocation lists")
        now = now or datetime.now(UTC)
        crls = []
        for f in sorted(p for p in where.iterdir() if p.is_file()):
            try:
                crl = _load_crl(f, key)
            except DataError:
                if f.suffix.lower() == ".crl":
                    raise
                continue
            signer = next((c for c in issuers if c.subject == crl.issuer
                           and crl.is_signature_valid(c.public_key())), None)
            if signer is None:
                raise DataError(f"{key} {str(f)!r}: not signed by a trusted certificate "
                                f"(issuer {crl.issuer.rfc4514_string()})")
            if crl.next_update_utc is not None and crl.next_update_utc < now:
                _log.warning("%s %s: stale (next update was due %s); its revocations are "
                             "kept", key, f.name, crl.next_update_utc.isoformat())
            crls.append(crl)
        if not crls:
            raise DataError(f"{key} {directory!r}: holds no PEM or DER certificate "
                            "revocation list")
        return cls(crls)

    def revoked(self, cert: x509.Certificate) -> bool:
        """Whether a list of ``cert``'s issuer names its serial number."""
        return any(crl.issuer == cert.issuer
                   and crl.get_revoked_certificate_by_serial_number(cert.serial_number)
                   is not None for crl in self._crls)
