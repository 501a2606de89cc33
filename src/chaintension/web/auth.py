"""Logins for the page's actions that change state (acknowledging or shelving an alarm).

Who may act is the monitor's users file (:class:`chaintension.live.auth.Users`: salted
PBKDF2 hashes, constant-time checks). A login here returns a random session token
(``secrets.token_urlsafe``) that expires; the page keeps it in memory and sends it as
``Authorization: Bearer <token>``, never as a cookie, so another site cannot make the
browser act on the operator's behalf (no CSRF). Token lookups are constant-time. Nothing
here logs a password or a token.
"""

from __future__ import annotations

import hmac
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from ..errors import ConfigError
from ..live.auth import Users

__all__ = ["Sessions"]


@dataclass
class Sessions:
    """The users who may act and their live session tokens.

    Parameters
    ----------
    users : Users
    ttl_s : float
        A token's life, s.
    clock : callable
    """

    users: Users
    ttl_s: float = 8 * 3600.0
    clock: Callable[[], float] = time.monotonic
    _tokens: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        if not self.ttl_s > 0:
            raise ConfigError(f"session ttl_s = {self.ttl_s}: expected > 0")

    def __repr__(self) -> str:  # never the hashes or the tokens
        return f"Sessions(users={sorted(self.users.hashes)}, ttl_s={self.ttl_s})"

    @property
    def enabled(self) -> bool:
        """Whether anybody may log in (a users file with at least one user)."""
        return bool(self.users.hashes)

    def login(self, user: str, password: str) -> str | None:
        """A new token for a right user and password, else None."""
        if not self.users.check(user, password):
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
