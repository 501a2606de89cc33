"""The nonlinear lumped truth plant (MODEL.md §7.2).

Same elements as the linear model, but:

- links carry tension only: ``T_i = max(P + s_i + c_i (v_{i+1} - v_i), 0)`` (the Kelvin
  force as a whole is clipped, so a slack link neither pushes nor damps);
- trough friction is regularised Coulomb, ``W_i tanh(v_i / v_eps)``, so the loop starts from
  rest and can stop;
- the drives are droop drives with the start-up ramp, or prescribed torques;
- the coal load may vary along the face (``[load] profile`` in the configuration; it enters
  through the element table);
- ``[[scenario]]`` events (:class:`chaintension.config.ScenarioSpec`): ``chain_break`` (the
  contact point carries no tension from the event's time on; on a lumped model, the
  element's contact that holds the link), ``jam`` and ``coal_heap`` (a local rise of the
  trough resistance), ``pretension_loss`` (the pretension falls at a rate).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ...model.chain import ChainModel
from ...model.modes import damped_spectrum_bound
from ._drive import DriveForces
from .base import PlantOutputs, TorqueSchedule, register_plant


@register_plant("lumped")
class LumpedPlant:
    """Tension-only Kelvin links, tanh Coulomb friction, droop or torque drives."""

    name = "lumped"

    def __init__(self, model: ChainModel, *, torque: TorqueSchedule | None = None) -> None:
        self.model = model
        self.drives = DriveForces(model, torque)
        cfg = model.config
        self.v_eps = 0.01 if cfg is None else cfg.friction.regularisation_speed
        t = model.table
        self._k, self._c, self._m = t.stiffness, t.damping, t.mass
        self._w = t.resistance
        self._p = t.pretension
        self._d = model.difference()
        self._breaks = _breaks(model)
        self._resist, self._losses = _resistance_events(model), _pretension_losses(model)

    @property
    def n_states(self) -> int:
        return self.model.n_states

    def initial_state(self) -> np.ndarray:
        return np.zeros(self.n_states)

    def _pretension(self, t):
        """The pretension at ``t``: scalar, or (T, 1) for a vector of times."""
        if not self._losses or t is None:
            return self._p
        t = np.asarray(t, dtype=float)
        share = np.ones_like(t)
        for when, rate in self._losses:
            share = share - rate * np.clip(t - when, 0.0, None)
        p = self._p * np.clip(share, 0.0, None)
        return p[..., None] if p.ndim else float(p)

    def _resistance(self, t: float) -> np.ndarray:
        w = self._w
        for when, idx, factor in self._resist:
            if t >= when:
                w = w.copy() if w is self._w else w
                w[idx] *= factor
        return w

    def _tension(self, s: np.ndarray, v: np.ndarray, t=None) -> tuple[np.ndarray, np.ndarray]:
        dv = np.roll(v, -1, axis=-1) - v
        tension = np.maximum(self._pretension(t) + s + self._c * dv, 0.0)
        if self._breaks and t is not None:
            tension = tension * self._intact(t)
        return tension, dv

    def _intact(self, t) -> np.ndarray:
        """1 where a contact point holds, 0 where it has broken: (n,) or (T, n)."""
        t = np.asarray(t, dtype=float)
        out = np.ones((*t.shape, self.model.n))
        for when, point in self._breaks:
            out[..., point] = np.where(t >= when, 0.0, 1.0)
        return out

    def rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        n = self.model.n
        s, v = z[:n], z[n:]
        tension, dv = self._tension(s, v, t)
        force = tension - np.roll(tension, 1) - self._resistance(t) * np.tanh(v / self.v_eps)
        rows, r = self.drives.rows, self.drives.radii
        force[rows] += self.drives.torque(t, v[rows] / r) / r
        return np.concatenate([self._k * dv, force / self._m])

    def jacobian(self, t: float, z: np.ndarray) -> sp.csr_array:
        n = self.model.n
        s, v = z[:n], z[n:]
        active = (self._pretension(t) + s + self._c * (np.roll(v, -1) - v) > 0).astype(float)
        if self._breaks:
            active = active * self._intact(t)
        d = self._d
        minv = sp.diags_array(1.0 / self._m)
        j_vs = -(minv @ d.T @ sp.diags_array(active))
        fric = self._resistance(t) / self.v_eps / np.cosh(v / self.v_eps) ** 2
        diag = fric.copy()
        if self.drives.mode == "droop":
            diag[self.drives.rows] += self.model.drive_damping()
        j_vv = -(minv @ (d.T @ sp.diags_array(active * self._c) @ d + sp.diags_array(diag)))
        j_sv = sp.diags_array(self._k) @ d
        return sp.block_array([[None, j_sv], [j_vs, j_vv]], format="csr")

    def spectrum_bound(self) -> np.ndarray:
        t = self.model.table
        extra = self._w / self.v_eps / t.mass
        if self.drives.mode == "droop":
            extra = np.concatenate(
                [extra, self.model.drive_damping() / t.mass[self.model.sprocket_rows()]])
        return damped_spectrum_bound(self.model, extra_real=extra)

    def linear_form(self) -> None:
        return None

    def outputs(self, times: np.ndarray, states: np.ndarray) -> PlantOutputs:
        t = self.model.table
        n = t.n
        s, v = states[:, :n], states[:, n:]
        tension, _ = self._tension(s, v, times)
        omega = v[:, self.drives.rows] / t.radii
        return PlantOutputs(tension=tension, velocity=v, speed=omega,
                            torque=self.drives.torque(times, omega))


def _breaks(model: ChainModel) -> list[tuple[float, int]]:
    """``(time, contact point of model)`` of the configuration's chain breaks."""
    cfg = model.config
    if cfg is None:
        return []
    origin = model.table.contact_origin
    out = []
    for sc in cfg.scenarios:
        if sc.kind == "chain_break":
            # the model's contact point that holds the link (lumped: the one at or before it)
            j = int(np.searchsorted(origin, sc.link, side="right") - 1)
            out.append((float(sc.time), j))
    return out


def _resistance_events(model: ChainModel) -> list[tuple[float, np.ndarray, float]]:
    """``(time, elements of model, factor)`` of the jams and coal heaps."""
    cfg = model.config
    if cfg is None:
        return []
    t = model.table
    out = []
    for sc in cfg.scenarios:
        if sc.kind == "jam":
            j = int(np.searchsorted(t.contact_origin, sc.link, side="right") - 1)
            out.append((float(sc.time), np.array([j]), float(sc.factor)))
        elif sc.kind == "coal_heap":
            start = float(t.contact_position[min(sc.link, t.n - 1)]) if t.I0 == 1 else \
                float(np.interp(sc.link, t.contact_origin, t.contact_position))
            pos = t.element_position
            idx = np.flatnonzero((pos >= start) & (pos < start + sc.length))
            out.append((float(sc.time), idx, float(sc.factor)))
    return out


def _pretension_losses(model: ChainModel) -> list[tuple[float, float]]:
    cfg = model.config
    if cfg is None:
        return []
    return [(float(sc.time), float(sc.rate)) for sc in cfg.scenarios
            if sc.kind == "pretension_loss"]
