"""Who may acknowledge alarms: a file of users and salted password hashes.

The file has one ``user:hash`` line per operator (``#`` starts a comment); ``hash`` is
``pbkdf2_sha256$<iterations>$<salt hex>$<digest hex>`` as :func:`hash_password` makes it
(``chaintension monitor --hash-password``), so the file holds no password. The standard
library's PBKDF2 (``hashlib.pbkdf2_hmac``) and constant-time comparison
(``hmac.compare_digest``) do the work; nothing here is hand-made cryptography.
"""

from __future__ import annotations

import hashlib
import hmac
import os
from dataclasses import dataclass
from pathlib import Path

from .alarms import AlarmError

__all__ = ["Users", "hash_password", "load_users"]

_SCHEME = "pbkdf2_sha256"
_ITERATIONS = 200_000


def hash_password(password: str, *, salt: bytes | None = None,
                  iterations: int = _ITERATIONS) -> str:
    """A salted PBKDF2-SHA256 hash of ``password`` for a users file line."""
    if not password:
        raise AlarmError("an empty password cannot be hashed")
    salt = os.urandom(16) if salt is None else salt
    digest = hashlib.pbkdf2_hmac("sha256", password.encode(), salt, iterations)
    return f"{_SCHEME}${iterations}${salt.hex()}${digest.hex()}"


@dataclass(frozen=True)
class Users:
    """Operators and their password hashes (``user -> hash``)."""

    hashes: dict

    def check(self, user: str, password: str) -> bool:
        """Whether ``password`` is ``user``'s (constant time in the digest)."""
        stored = self.hashes.get(user)
        if stored is None or not password:
            return False
        _, iters, salt, digest = stored.split("$")
        got = hashlib.pbkdf2_hmac("sha256", password.encode(), bytes.fromhex(salt), int(iters))
        return hmac.compare_digest(got.hex(), digest)

    def require(self, user: str, password: str) -> None:
        """Raise :class:`AlarmError` unless the credentials are valid."""
        if not self.check(user, password):
            raise AlarmError(f"user {user!r}: wrong user name or password")


def load_users(path: str | Path | None) -> Users:
    """Read a users file; ``None`` or ``""``: nobody may acknowledge.

    Raises
    ------
    AlarmError
        A missing file or a malformed line (with its number).
    """
    if not path:
        return Users({})
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise AlarmError(f"users file {str(p)!r}: {exc.strerror or exc}") from None
    out = {}
    for no, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        user, sep, h = line.partition(":")
        parts = h.split("$")
        ok = (sep and user and len(parts) == 4 and parts[0] == _SCHEME
              and parts[1].isdigit())
        if ok:
            try:
                bytes.fromhex(parts[2]), bytes.fromhex(parts[3])
            except ValueError:
                ok = False
        if not ok:
            raise AlarmError(f"users file {str(p)!r}, line {no}: expected user:{_SCHEME}$"
                             "<iterations>$<salt hex>$<digest hex>")
        out[user.strip()] = h
    return Users(out)
