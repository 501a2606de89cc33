"""The service's alarms: their states, the log of their changes, and the operators' actions.

:class:`AlarmBook` holds one :class:`chaintension.live.alarms.AlarmState` per alarm of
:func:`chaintension.live.conditions.alarm_specs`, steps them with each block's values
(:meth:`AlarmBook.update`), and keeps a bounded log of state changes (:class:`AlarmEvent`)
that the outputs (OPC UA conditions, MQTT, a web page) read. Acknowledging and shelving
need a user and password of the users file (:mod:`chaintension.live.auth`).
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass

import numpy as np

from .alarms import (
    AlarmError,
    AlarmSpec,
    AlarmState,
    acknowledge,
    initial_state,
    shelve,
    step,
    unshelve,
)
from .auth import Users

__all__ = ["AlarmBook", "AlarmEvent"]


@dataclass(frozen=True)
class AlarmEvent:
    """One change of an alarm's state (``before -> after``) at ``time`` s of stream."""

    time: float
    name: str
    before: str
    after: str
    state: AlarmState

    def as_dict(self) -> dict:
        return {"time": float(self.time), "name": self.name, "before": self.before,
                "after": self.after, "alarm": self.state.as_dict()}


class AlarmBook:
    """The alarms of one service.

    Parameters
    ----------
    specs : dict
        name -> :class:`AlarmSpec`.
    users : Users
        Who may acknowledge and shelve.
    log_size : int
        State changes kept (the oldest go first).
    """

    def __init__(self, specs: dict[str, AlarmSpec], users: Users, *,
                 log_size: int = 1000) -> None:
        self.specs = dict(specs)
        self.users = users
        self.states = {n: initial_state(s) for n, s in self.specs.items()}
        self.events: deque[AlarmEvent] = deque(maxlen=log_size)
        self.time = -math.inf
        self._lock = threading.Lock()  # operators act from other threads (OPC UA, HTTP)
        self._listeners = []

    def subscribe(self, callback) -> None:
        """Call ``callback(event)`` on every state change (from the updating thread)."""
        self._listeners.append(callback)

    def _record(self, t: float, before: AlarmState, after: AlarmState) -> None:
        if after.state != before.state:
            ev = AlarmEvent(time=float(t), name=after.name, before=before.state,
                            after=after.state, state=after)
            self.events.append(ev)
            for cb in self._listeners:
                cb(ev)

    def update(self, time: np.ndarray, values: dict[str, tuple]) -> None:
        """Step every alarm through a block.

        Parameters
        ----------
        time : ndarray, (b,), s
        values : dict
            name -> ``(value (b,), position (b,))`` (:meth:`Conditions.evaluate`).
        """
        with self._lock:
            for name, (val, pos) in values.items():
                spec = self.specs[name]
                st = self.states[name]
                vals = np.asarray(val, dtype=float)
                poss = np.asarray(pos, dtype=float)
                # the common case: normal and nowhere near the limit in the whole block
                if st.state == "NORMAL" and st.pending_since is None:
                    past = vals > spec.limit if spec.direction == "high" else vals < spec.limit
                    if not past.any():  # NaN compares False: no observation
                        continue
                for k in range(vals.size):
                    new = step(spec, st, float(time[k]), float(vals[k]), float(poss[k]))
                    if new is not st:
                        self._record(time[k], st, new)
                        st = new
                self.states[name] = st
            if len(time):
                self.time = float(time[-1])

    def _known(self, name: str) -> None:
        if name not in self.states:
            raise AlarmError(f"unknown alarm {name!r}; expected one of: "
                             f"{', '.join(self.states)}")

    def acknowledge(self, name: str, user: str, password: str) -> AlarmState:
        """Acknowledge alarm ``name`` (``"all"``: every one waiting) as ``user``.

        Raises
        ------
        AlarmError
            Wrong credentials or an unknown alarm.
        """
        self.users.require(user, password)
        return self.acknowledge_as(name, user)

    def acknowledge_as(self, name: str, user: str) -> AlarmState:
        """:meth:`acknowledge` for a front end that has authenticated ``user`` itself (the
        page's login sessions); the log names the user."""
        names = [n for n, s in self.states.items() if s.state in ("UNACK", "RTNUN")] \
            if name == "all" else [name]
        with self._lock:
            for n in names:
                self._known(n)
                before = self.states[n]
                self.states[n] = acknowledge(before, self.time, user)
                self._record(self.time, before, self.states[n])
        return self.states[names[0]] if names else None

    def shelve(self, name: str, user: str, password: str, *, duration: float = math.inf):
        """Shelve alarm ``name`` for ``duration`` s of stream (``inf``: until unshelved)."""
        self.users.require(user, password)
        return self.shelve_as(name, user, duration=duration)

    def shelve_as(self, name: str, user: str, *, duration: float = math.inf) -> AlarmState:
        """:meth:`shelve` for a front end that has authenticated ``user`` itself."""
        self._known(name)
        if not duration > 0:
            raise AlarmError(f"shelve {name}: duration = {duration!r}: expected s > 0")
        with self._lock:
            before = self.states[name]
            t = self.time if math.isfinite(self.time) else 0.0
            self.states[name] = shelve(before, t, t + duration)
            self._record(t, before, self.states[name])
        return self.states[name]

    def unshelve(self, name: str, user: str, password: str) -> AlarmState:
        self.users.require(user, password)
        self._known(name)
        with self._lock:
            before = self.states[name]
            self.states[name] = unshelve(before, self.time)
            self._record(self.time, before, self.states[name])
        return self.states[name]

    def active(self) -> list[AlarmState]:
        """The annunciated alarms (active or unacknowledged, not shelved)."""
        with self._lock:
            return [s for s in self.states.values() if s.annunciated]

    def as_list(self) -> list[dict]:
        """Every alarm's state as plain data."""
        with self._lock:
            return [s.as_dict() for s in self.states.values()]
