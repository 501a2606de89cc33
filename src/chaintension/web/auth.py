"""Logins for the actions that change state (acknowledging or shelving an alarm).

Passwords are stored only as salted PBKDF2-SHA256 hashes (``hashlib.pbkdf2_hmac``, the
standard library's vetted implementation) in the form
``pbkdf2_sha256$<iterations>$<salt>$<hash>`` (salt and hash base64); make one with
``python -m chaintension.web.auth`` (it asks for the password without echoing it).
A login returns a random session token (``secrets.token_urlsafe``) that expires; the page
sends it as ``Authorization: Bearer <token>``, never as a cookie, so another site cannot
make the browser act on the operator's behalf (no CSRF). Comparisons are constant-time.
Nothing here logs a password, a hash or a token.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import secrets
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from ..errors import ConfigError

__all__ = ["Sessions", "hash_password", "verify_password"]

_SCHEME = "pbkdf2_sha256"
DEFAULT_ITERATIONS = 200_000


def hash_password(password: str, *, iterations: int = DEFAULT_ITERATIONS,
                  salt: bytes | None = None) -> str:
    """A salted PBKDF2-SHA256 hash of ``password`` in the stored form."""
    if not password:
        raise ConfigError("an empty password cannot be stored")
    salt = salt or secrets.token_bytes(16)
    digest = hashlib.pbkdf2_hmac("sha256", password.encode(), salt, int(iterations))
    return (f"{_SCHEME}${int(iterations)}${base64.b64encode(salt).decode()}$"
            f"{base64.b64encode(digest).decode()}")


def _parse(encoded: str) -> tuple[int, bytes, bytes]:
    try:
        scheme, iterations, salt, digest = encoded.split("$")
        if scheme != _SCHEME:
            raise ValueError
        return int(iterations), base64.b64decode(salt, validate=True), base64.b64decode(
            digest, validate=True)
    except (ValueError, TypeError):
        raise ConfigError(f"a stored password is not of the form {_SCHEME}$ITER$SALT$HASH "
                          f"(make one with: python -m chaintension.web.auth)") from None


def verify_password(password: str, encoded: str) -> bool:
    """Whether ``password`` matches the stored hash (constant-time)."""
    iterations, salt, digest = _parse(encoded)
    trial = hashlib.pbkdf2_hmac("sha256", password.encode(), salt, iterations)
    return hmac.compare_digest(trial, digest)


@dataclass
class Sessions:
    """Users (name -> stored hash) and their live session tokens.

    Parameters
    ----------
    users : mapping of str to str
        Stored hashes (:func:`hash_password`); validated here, once.
    ttl_s : float
        A token's life, s.
    clock : callable
    """

    users: Mapping[str, str]
    ttl_s: float = 8 * 3600.0
    clock: Callable[[], float] = time.monotonic
    _tokens: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        for name, encoded in self.users.items():
            if not name or not isinstance(encoded, str):
                raise ConfigError(f"user {name!r}: expected a name and a stored hash")
            _parse(encoded)
        if not self.ttl_s > 0:
            raise ConfigError(f"session ttl_s = {self.ttl_s}: expected > 0")

    def __repr__(self) -> str:  # never the hashes or the tokens
        return f"Sessions(users={sorted(self.users)}, ttl_s={self.ttl_s})"

    def login(self, user: str, password: str) -> str | None:
        """A new token for a right user and password, else None."""
        encoded = self.users.get(user)
        if encoded is None:
            # the same work as for a known user, so a wrong name is not told apart by time
            verify_password(password, hash_password("x", iterations=_parse(
                next(iter(self.users.values())))[0]) if self.users else hash_password("x"))
            return None
        if not verify_password(password, encoded):
            return None
        token = secrets.token_urlsafe(32)
        self._tokens[token] = (user, self.clock() + self.ttl_s)
        return token

    def user_of(self, token: str | None) -> str | None:
        """The user a live token belongs to, else None (expired tokens are forgotten)."""
        now = self.clock()
        for t, (_, until) in list(self._tokens.items()):
            if until <= now:
                del self._tokens[t]
        if not token:
            return None
        for t, (user, _) in self._tokens.items():
            if hmac.compare_digest(t, token):
                return user
        return None

    def logout(self, token: str) -> None:
        self._tokens.pop(token, None)


def _main() -> None:  # pragma: no cover - interactive
    import getpass

    pw = getpass.getpass("password: ")
    if pw != getpass.getpass("again: "):
        raise SystemExit("the passwords differ")
    print(hash_password(pw))


if __name__ == "__main__":  # pragma: no cover
    _main()
