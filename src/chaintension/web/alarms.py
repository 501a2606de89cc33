"""The monitor's alarm book as the page sees it: words for the states, places on the face.

:class:`BookBoard` adapts :class:`chaintension.live.book.AlarmBook` to the page's
:class:`~chaintension.web.app.AlarmBoard`: each alarm with its ISA-18.2 state in words, its
time, its position converted from the loop (m from the head along the loop) to the face
(m from the head, and which strand), its value and limit in the units an operator reads
(kN, or % of the breaking force for the over-tension shares). Acknowledging and shelving go
to the book as the logged-in user (the page's sessions authenticated them).
"""

from __future__ import annotations

import math

import numpy as np

from ..live.alarms import AlarmError
from .frames import FaceLayout

__all__ = ["STATE_WORDS", "BookBoard"]

#: The page's words for the ISA-18.2 states of :data:`chaintension.live.alarms.STATES`.
STATE_WORDS = {"NORMAL": "normal", "UNACK": "active unacknowledged",
               "ACKED": "active acknowledged", "RTNUN": "returned unacknowledged",
               "SHELVED": "shelved"}


class BookBoard:
    """The page's view of an :class:`~chaintension.live.book.AlarmBook`.

    Parameters
    ----------
    book : AlarmBook
    layout : FaceLayout
        Where the loop's positions are on the face.
    loop_position : ndarray, (n,), m
        Position of each of the layout's contact points along the loop.
    """

    def __init__(self, book, layout: FaceLayout, loop_position: np.ndarray):
        self.book = book
        self.layout = layout
        self.loop_position = np.asarray(loop_position, dtype=float)

    def _place(self, position: float) -> tuple[float | None, str | None]:
        if position is None or not math.isfinite(position) or self.loop_position.size == 0:
            return None, None
        j = int(np.argmin(np.abs(self.loop_position - position)))
        return float(self.layout.face_m[j]), str(self.layout.strand[j])

    def _row(self, st) -> dict:
        spec = self.book.specs.get(st.name)
        unit = getattr(spec, "unit", "")
        scale, shown = 1.0, unit
        if unit == "N":
            scale, shown = 1e-3, "kN"
        elif st.name.startswith("over_tension"):
            scale, shown = 100.0, "% of breaking"
        elif unit == "1":
            shown = ""
        face_m, strand = self._place(st.position)

        def num(x):
            return None if x is None or not math.isfinite(x) else float(x) * scale

        return {"id": st.name, "name": st.name.replace("_", " "),
                "message": getattr(spec, "message", ""),
                "state": STATE_WORDS.get(st.state, st.state.lower()),
                "time": None if not math.isfinite(st.time) else float(st.time),
                "position_m": face_m, "strand": strand,
                "value": num(st.value), "limit": num(st.limit), "unit": shown,
                "acked_by": st.acked_by}

    def list(self) -> list[dict]:
        return [self._row(st) for st in self.book.states.values()]

    def acknowledge(self, alarm_id: str, user: str) -> dict:
        if alarm_id not in self.book.states:
            raise KeyError(alarm_id)
        try:
            return self._row(self.book.acknowledge_as(alarm_id, user))
        except AlarmError as exc:
            raise ValueError(str(exc)) from None

    def shelve(self, alarm_id: str, user: str, seconds: float) -> dict:
        if alarm_id not in self.book.states:
            raise KeyError(alarm_id)
        try:
            return self._row(self.book.shelve_as(alarm_id, user, duration=seconds))
        except AlarmError as exc:
            raise ValueError(str(exc)) from None
