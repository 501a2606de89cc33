"""The prototype plant's scenario events: its parameters at a time
(:mod:`chaintension.simulation.plants.prototype`, section *Scenarios*).

A mixin of :class:`~chaintension.simulation.plants.prototype.PrototypePlant`: the RK4 loop
calls :meth:`_ScenarioParameters._apply_events` between its calls to the numba kernel,
and the outputs ask :meth:`_ScenarioParameters._rest_length` for the rest length at each
sample.
"""

from __future__ import annotations

import numpy as np

from ...errors import SimulationError
from ._prototype_kernel import _BRK, _DRT, _JF, _JSIDE, _JX0, _JX1, _K, _L0


class _ScenarioParameters:
    """Scenario events on the prototype's parameter vector (needs the plant's ``events``,
    ``_par``, ``model``, ``length``, ``radius``, ``pitch``, ``_l0_set``,
    ``_break_link``)."""

    def _rest_length(self, t) -> np.ndarray | float:
        """Link rest length at ``t`` (m): the take-up's, lengthened by a pretension loss."""
        self._ensure_settled()
        if not self.events.losses:
            return float(self._par[_L0])
        lost = 1.0 - np.asarray(self.events.pretension_share(t))
        return self._l0_set + lost * self.model.table.pretension / self._par[_K]

    def _deck_stretch(self, start: float, end: float) -> tuple[float, float, float]:
        """A stretch of the loop (m from the head's departure point) as ``(x0, x1, side)``
        on one deck."""
        scale = (2 * self.length + 2 * np.pi * self.radius) / self.model.table.loop_length
        a, b, L, w = start * scale, end * scale, self.length, np.pi * self.radius
        if 0.0 <= a and b <= L:
            return a, b, -1.0
        if L + w <= a and b <= 2 * L + w:
            return 2 * L + w - b, 2 * L + w - a, 1.0
        raise SimulationError(f"plant 'prototype': a jam or coal heap from {start:.3f} to "
                              f"{end:.3f} m along the loop is not on one deck (return 0 to "
                              f"{L / scale:.3f} m, carrying {(L + w) / scale:.3f} to "
                              f"{(2 * L + w) / scale:.3f} m)")

    def _apply_events(self, t: float, z: np.ndarray) -> None:
        """Set the parameters the events give at ``t`` (``z`` the state then)."""
        ev, par = self.events, self._par
        par[_L0] = self._rest_length(t)
        if ev.speeds:
            par[_DRT] = self.model.drive.driven[1] * ev.speed_factor(t)[1]
        prof = ev.load_profile(t)
        if prof is not None:
            xs, kg = (np.array(v, dtype=float) for v in zip(*prof))
            self._cx, self._cm = xs, self.pitch * kg / self.model.config.chain.strands
        active = [e for e in ev.resistance if t >= e[0]]
        if len(active) > 1:
            raise SimulationError("plant 'prototype': one jam or coal heap at a time, got "
                                  f"{len(active)} at {t:g} s")
        if active:
            _, start, end, factor = active[0]
            par[_JX0], par[_JX1], par[_JSIDE] = self._deck_stretch(start, end)
            par[_JF] = factor
        for when, point in ev.breaks[:1]:
            if t >= when and self._break_link is None:
                # the link at the contact point's place now breaks, and moves on with the chain
                loop = 2 * self.length + 2 * np.pi * self.radius
                target = self.model.table.contact_position[point] * loop / \
                    self.model.table.loop_length
                s_link = self.link_position(z)[0]
                gap = np.abs((s_link - target + loop / 2) % loop - loop / 2)
                self._break_link = int(np.argmin(gap))
                self._break_time = when
            if self._break_link is not None:
                par[_BRK] = float(self._break_link)

    def _drive_speed_factor(self, times) -> np.ndarray | float:
        return self.events.speed_factor(times) if self.events.speeds else 1.0
