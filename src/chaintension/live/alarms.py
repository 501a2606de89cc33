"""Alarms as a pure state machine (ISA-18.2 states, shelving, on- and off-delays, deadbands).

An alarm watches one value against one limit (:class:`AlarmSpec`: a ``high`` alarm is
raised above its limit, a ``low`` one below). Its state (:class:`AlarmState`, frozen) goes
through the states of ANSI/ISA-18.2 (*Management of Alarm Systems for the Process
Industries*, 2016, figure 5):

==========  =======================================================================
``NORMAL``  the condition is absent and nothing waits for an acknowledgement
``UNACK``   active, unacknowledged (a new alarm)
``ACKED``   active, acknowledged
``RTNUN``   returned to normal, unacknowledged (it cleared before anybody saw it)
``SHELVED`` suppressed by an operator until a time (or until unshelved)
==========  =======================================================================

The condition is debounced:

- **on-delay**: the value must be past the limit for ``on_delay`` s without a break
  before the alarm becomes active;
- **deadband and off-delay**: an active alarm clears only once the value has come back
  past ``limit -+ deadband * |limit|`` and stayed there for ``off_delay`` s, so a value
  hovering at the limit does not chatter.

:func:`step` takes one observation and returns the new state; :func:`acknowledge`,
:func:`shelve` and :func:`unshelve` are the operator's actions. Every function is pure: the
same state and input give the same output, and the input state is never changed (the
service keeps the states; :class:`chaintension.live.book.AlarmBook`).

Each active alarm carries the time it was raised, the position along the face where the
value was worst, that value and the limit.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from ..errors import ChaintensionError

__all__ = ["AlarmError", "AlarmSpec", "AlarmState", "STATES", "step", "acknowledge", "shelve",
           "unshelve", "initial_state"]

#: Slack of the delay comparisons, s (sample times are sums of float steps).
_EPS = 1e-9

#: The states, in the order of ISA-18.2's state diagram, plus shelved.
STATES = ("NORMAL", "UNACK", "ACKED", "RTNUN", "SHELVED")


class AlarmError(ChaintensionError, ValueError):
    """An alarm was configured or operated wrongly (unknown alarm, bad credentials, ...)."""


@dataclass(frozen=True)
class AlarmSpec:
    """One alarm's definition.

    Attributes
    ----------
    name : str
    limit : float
        In the value's unit.
    direction : {"high", "low"}
        ``high``: active above ``limit``; ``low``: active below it.
    on_delay, off_delay : float, s
    deadband : float
        Share of ``|limit|`` the value must come back past before the alarm can clear.
    severity : int
        OPC UA severity, 1 (lowest) .. 1000.
    message : str
        What the alarm means, for people.
    unit : str
    """

    name: str
    limit: float
    direction: str = "high"
    on_delay: float = 0.0
    off_delay: float = 0.0
    deadband: float = 0.0
    severity: int = 500
    message: str = ""
    unit: str = ""

    def __post_init__(self) -> None:
        if self.direction not in ("high", "low"):
            raise AlarmError(f"alarm {self.name}: direction = {self.direction!r}: expected "
                             "'high' or 'low'")
        for key in ("on_delay", "off_delay", "deadband"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise AlarmError(f"alarm {self.name}: {key} = {v!r}: expected a number >= 0")
        if not math.isfinite(self.limit):
            raise AlarmError(f"alarm {self.name}: limit = {self.limit!r}: expected a finite "
                             "number")
        if not 1 <= self.severity <= 1000:
            raise AlarmError(f"alarm {self.name}: severity = {self.severity!r}: expected 1..1000")

    def past(self, value: float) -> bool:
        """Whether ``value`` is past the limit (the raw condition)."""
        return value > self.limit if self.direction == "high" else value < self.limit

    def back(self, value: float) -> bool:
        """Whether ``value`` is back inside the limit by the deadband."""
        band = self.deadband * abs(self.limit)
        if self.direction == "high":
            return value < self.limit - band
        return value > self.limit + band

    def worse(self, a: float, b: float) -> bool:
        """Whether ``a`` is a worse value than ``b``."""
        return a > b if self.direction == "high" else a < b


@dataclass(frozen=True)
class AlarmState:
    """An alarm's state; build the first with :func:`initial_state`.

    Attributes
    ----------
    name : str
    state : str
        One of :data:`STATES`.
    active : bool
        The debounced condition (``UNACK`` and ``ACKED`` are active; so is a shelved
        alarm whose condition holds).
    time : float, s
        When the alarm was last raised (NaN before).
    value, position : float
        The worst value while active (or the last raise's) and where along the face it
        was (m from the head along the loop; NaN where the alarm has no place).
    limit : float
    pending_since, clearing_since : float or None, s
        When the value went past the limit (on-delay running) or back inside it
        (off-delay running).
    shelved_until : float, s
        ``inf`` for shelving without an end.
    acked_by : str
        Who acknowledged the current or last alarm.
    last_change : float, s
        Time of the last change of ``state``.
    """

    name: str
    state: str = "NORMAL"
    active: bool = False
    time: float = math.nan
    value: float = math.nan
    position: float = math.nan
    limit: float = math.nan
    pending_since: float | None = None
    clearing_since: float | None = None
    shelved_until: float = -math.inf
    acked_by: str = ""
    last_change: float = math.nan

    @property
    def annunciated(self) -> bool:
        """Shown to the operator: active or waiting for an acknowledgement, not shelved."""
        return self.state in ("UNACK", "ACKED", "RTNUN")

    def as_dict(self) -> dict:
        """Plain numbers and strings (JSON-ready; NaN as None)."""
        def num(x):
            return None if x is None or (isinstance(x, float) and not math.isfinite(x)) \
                else float(x)

        return {"name": self.name, "state": self.state, "active": bool(self.active),
                "time": num(self.time), "value": num(self.value),
                "position": num(self.position), "limit": num(self.limit),
                "shelved_until": (None if self.shelved_until == -math.inf else
                                  "forever" if self.shelved_until == math.inf
                                  else float(self.shelved_until)),
                "acked_by": self.acked_by, "last_change": num(self.last_change)}


def initial_state(spec: AlarmSpec) -> AlarmState:
    """The state of an alarm that has seen nothing: ``NORMAL``."""
    return AlarmState(name=spec.name, limit=float(spec.limit))


def step(spec: AlarmSpec, st: AlarmState, t: float, value: float,
         position: float = math.nan) -> AlarmState:
    """Take one observation of the alarm's value.

    Parameters
    ----------
    spec : AlarmSpec
    st : AlarmState
    t : float, s
        Time of the observation (not before the previous one).
    value : float
        NaN: no observation (nothing changes but the shelving's end).
    position : float, m

    Returns
    -------
    AlarmState
        ``st`` itself when nothing changed (no allocation on the common path).
    """
    if st.state == "SHELVED":
        if t < st.shelved_until:
            return st
        st = dataclasses.replace(st, state="NORMAL", active=False, pending_since=None,
                                 clearing_since=None, last_change=t)
    if value != value:  # NaN
        return st
    if not st.active:
        if not spec.past(value):
            return st if st.pending_since is None else dataclasses.replace(
                st, pending_since=None)
        since = t if st.pending_since is None else st.pending_since
        if t - since < spec.on_delay - _EPS:
            return st if st.pending_since is not None else dataclasses.replace(
                st, pending_since=since)
        return dataclasses.replace(st, state="UNACK", active=True, time=t, value=float(value),
                                   position=float(position), limit=float(spec.limit),
                                   pending_since=None, clearing_since=None, acked_by="",
                                   last_change=t)
    # active: follow the worst value, clear after the deadband and the off-delay
    if spec.worse(value, st.value):
        st = dataclasses.replace(st, value=float(value), position=float(position))
    if not spec.back(value):
        return st if st.clearing_since is None else dataclasses.replace(
            st, clearing_since=None)
    since = t if st.clearing_since is None else st.clearing_since
    if t - since < spec.off_delay - _EPS:
        return st if st.clearing_since is not None else dataclasses.replace(
            st, clearing_since=since)
    new = "RTNUN" if st.state == "UNACK" else "NORMAL"
    return dataclasses.replace(st, state=new, active=False, clearing_since=None,
                               last_change=t)


def acknowledge(st: AlarmState, t: float, user: str) -> AlarmState:
    """The operator ``user`` acknowledges: ``UNACK -> ACKED``, ``RTNUN -> NORMAL``; any other
    state is returned unchanged (acknowledging twice is harmless)."""
    if st.state == "UNACK":
        return dataclasses.replace(st, state="ACKED", acked_by=user, last_change=t)
    if st.state == "RTNUN":
        return dataclasses.replace(st, state="NORMAL", acked_by=user, last_change=t)
    return st


def shelve(st: AlarmState, t: float, until: float = math.inf) -> AlarmState:
    """Shelve the alarm until ``until`` s (``inf``: until :func:`unshelve`).

    Raises
    ------
    AlarmError
        If ``until`` is not after ``t``.
    """
    if not until > t:
        raise AlarmError(f"shelve {st.name}: until = {float(until)!r} s is not after the "
                         f"time {float(t)!r} s")
    return dataclasses.replace(st, state="SHELVED", active=False, pending_since=None,
                               clearing_since=None, shelved_until=float(until), last_change=t)


def unshelve(st: AlarmState, t: float) -> AlarmState:
    """End the shelving now; the alarm is ``NORMAL`` and judged afresh from the next value."""
    if st.state != "SHELVED":
        return st
    return dataclasses.replace(st, state="NORMAL", shelved_until=-math.inf, last_change=t)
