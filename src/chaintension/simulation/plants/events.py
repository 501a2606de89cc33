"""``[[scenario]]`` events as the plants need them, on the plant interface.

:func:`plant_events` reads the configuration's :class:`chaintension.config.ScenarioSpec`
events once and says, for any time, what each changes; every plant applies the same
:class:`PlantEvents` to its own state (the lumped plant to its elements, the multibody
prototype to its links, deck and drives), so a new plant gets the scenarios by asking the
same questions.

Kinds, from ``time`` on:

- ``chain_break``: contact point ``link`` carries no tension (:meth:`PlantEvents.intact`);
- ``jam``, ``coal_heap``: a local rise of the trough resistance, ``factor`` times, on one
  element (a stuck scraper) or over ``length`` m of the loop from contact point ``link``
  (:meth:`PlantEvents.resistance_factor`, by position along the loop);
- ``pretension_loss``: the pretension falls by ``rate`` of its value per second, to zero
  at most (:meth:`PlantEvents.pretension_share`);
- ``unequal_speeds``: the tail drive's synchronous speed is ``factor`` times the head's
  (:meth:`PlantEvents.speed_factor`; droop drives);
- ``load_profile``: the coal on the carrying strand follows ``profile`` (pairs of distance
  from the head, m, and kg/m of the whole conveyor; :meth:`PlantEvents.load_profile`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import SimulationError
from ...model.chain import ChainModel

__all__ = ["PlantEvents", "plant_events"]


@dataclass(frozen=True)
class PlantEvents:
    """The events of a run, by kind (times in s, positions in m along the loop).

    Attributes
    ----------
    breaks : tuple of (time, contact point of the model)
    resistance : tuple of (time, start m, end m, factor)
        The trough resistance between ``start`` and ``end`` along the loop is ``factor``
        times the configured one.
    losses : tuple of (time, rate 1/s)
    speeds : tuple of (time, tail / head speed ratio)
    loads : tuple of (time, profile)
    """

    breaks: tuple = ()
    resistance: tuple = ()
    losses: tuple = ()
    speeds: tuple = ()
    loads: tuple = ()

    def __bool__(self) -> bool:
        return bool(self.breaks or self.resistance or self.losses or self.speeds
                    or self.loads)

    def times(self) -> np.ndarray:
        """Every event's time, sorted (s), for plants that change their parameters in
        steps."""
        ts = [e[0] for kind in (self.breaks, self.resistance, self.losses, self.speeds,
                                self.loads) for e in kind]
        return np.unique(np.asarray(ts, dtype=float))

    def pretension_share(self, t):
        """The pretension at ``t`` as a share of the configured one (scalar or array like
        ``t``)."""
        t = np.asarray(t, dtype=float)
        share = np.ones_like(t)
        for when, rate in self.losses:
            share = share - rate * np.clip(t - when, 0.0, None)
        share = np.clip(share, 0.0, None)
        return share if share.ndim else float(share)

    def intact(self, t, n: int) -> np.ndarray:
        """1 where a contact point holds, 0 where it has broken: (n,) or (T, n)."""
        t = np.asarray(t, dtype=float)
        out = np.ones((*t.shape, n))
        for when, point in self.breaks:
            out[..., point] = np.where(t >= when, 0.0, 1.0)
        return out

    def resistance_factor(self, t: float, position: np.ndarray) -> np.ndarray | None:
        """The resistance multiplier at ``position`` (m along the loop, any shape) at time
        ``t``; ``None`` while no resistance event is active."""
        out = None
        for when, start, end, factor in self.resistance:
            if t >= when:
                out = np.ones(np.shape(position)) if out is None else out
                out = np.where((position >= start) & (position < end), out * factor, out)
        return out

    def speed_factor(self, t) -> np.ndarray:
        """Multipliers of the head and tail synchronous speeds at ``t``: (2,) or (T, 2)."""
        t = np.asarray(t, dtype=float)
        out = np.ones((*t.shape, 2))
        for when, ratio in self.speeds:
            out[..., 1] = np.where(t >= when, ratio, out[..., 1])
        return out

    def load_profile(self, t: float):
        """The coal profile in force at ``t`` (the last ``load_profile`` event's), or
        ``None`` (the configured load)."""
        active = [(when, prof) for when, prof in self.loads if t >= when]
        return max(active, key=lambda e: e[0])[1] if active else None


def plant_events(model: ChainModel) -> PlantEvents:
    """The configuration's ``[[scenario]]`` events on ``model`` (none without a
    configuration).

    Raises
    ------
    SimulationError
        ``unequal_speeds`` without two droop drives (a torque or speed drive has no
        synchronous speed to change, one drive has no other to differ from).
    """
    cfg = model.config
    if cfg is None or not cfg.scenarios:
        return PlantEvents()
    t = model.table
    origin, cpos = t.contact_origin, t.contact_position
    breaks, resist, losses, speeds, loads = [], [], [], [], []
    for sc in cfg.scenarios:
        when = float(sc.time)
        # the model's contact point that holds the link (lumped: the one at or before it)
        j = int(np.searchsorted(origin, sc.link, side="right") - 1)
        if sc.kind == "chain_break":
            breaks.append((when, j))
        elif sc.kind == "jam":
            # one element: the one after contact point j (elements i hold T_i - T_{i-1})
            pos = t.element_position[j]
            half = 0.5 * t.loop_length / t.n
            resist.append((when, pos - half, pos + half, float(sc.factor)))
        elif sc.kind == "coal_heap":
            start = float(cpos[min(sc.link, t.n - 1)]) if t.I0 == 1 else \
                float(np.interp(sc.link, origin, cpos))
            resist.append((when, start, start + float(sc.length), float(sc.factor)))
        elif sc.kind == "pretension_loss":
            losses.append((when, float(sc.rate)))
        elif sc.kind == "unequal_speeds":
            if model.drive.mode != "droop" or not (cfg.drive.head and cfg.drive.tail):
                raise SimulationError(
                    f"scenario unequal_speeds at {when:g} s: needs two droop drives "
                    f"(drive.mode = {model.drive.mode!r}, head = {cfg.drive.head}, "
                    f"tail = {cfg.drive.tail})")
            speeds.append((when, float(sc.factor)))
        elif sc.kind == "load_profile":
            loads.append((when, tuple(sc.profile)))
    return PlantEvents(breaks=tuple(breaks), resistance=tuple(resist), losses=tuple(losses),
                       speeds=tuple(speeds), loads=tuple(loads))
