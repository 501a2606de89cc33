"""The nonlinear lumped truth plant (MODEL.md §7.2).

Same elements as the linear model, but:

- links carry tension only: ``T_i = max(P + s_i + c_i (v_{i+1} - v_i), 0)`` (the Kelvin
  force as a whole is clipped, so a slack link neither pushes nor damps);
- trough friction is regularised Coulomb, ``W_i tanh(v_i / v_eps)``, so the loop starts from
  rest and can stop;
- the drives are droop drives with the start-up ramp, or prescribed torques;
- the coal load may vary along the face (``[load] profile`` in the configuration; it enters
  through the element table);
- ``[[scenario]]`` events (:mod:`chaintension.simulation.plants.events`): ``chain_break``
  (the contact point carries no tension from the event's time on; on a lumped model, the
  element's contact that holds the link), ``jam`` and ``coal_heap`` (a local rise of the
  trough resistance, by element position), ``pretension_loss`` (the pretension falls at a
  rate), ``unequal_speeds`` (the tail's synchronous speed a factor of the head's),
  ``load_profile`` (the elements' coal mass and resistance those of the new profile from
  the event on; the coal is put on the moving chain, its momentum flux neglected).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp

from ...model.chain import ChainModel, build_model
from ...model.modes import damped_spectrum_bound
from ._drive import DriveForces
from .base import PlantOutputs, TorqueSchedule, register_plant
from .events import plant_events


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
        self.events = ev = plant_events(model)
        self._breaks, self._losses = ev.breaks, ev.losses
        # the coal of each load_profile event, element by element: (time, mass, resistance)
        self._loads = [(when, *_loaded(model, prof)) for when, prof in ev.loads]

    @property
    def n_states(self) -> int:
        return self.model.n_states

    def initial_state(self) -> np.ndarray:
        return np.zeros(self.n_states)

    def _pretension(self, t):
        """The pretension at ``t``: scalar, or (T, 1) for a vector of times."""
        if not self._losses or t is None:
            return self._p
        p = self._p * np.asarray(self.events.pretension_share(t))
        return p[..., None] if p.ndim else float(p)

    def _mass_resistance(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Element masses and trough resistances at ``t`` (load profiles, jams, heaps)."""
        m, w = self._m, self._w
        for when, m_new, w_new in self._loads:
            if t >= when:
                m, w = m_new, w_new
        factor = self.events.resistance_factor(t, self.model.table.element_position)
        return m, (w if factor is None else w * factor)

    def _resistance(self, t: float) -> np.ndarray:
        return self._mass_resistance(t)[1]

    def _drive_torque(self, t, omega: np.ndarray) -> np.ndarray:
        """Drive torques per strand; unequal synchronous speeds from their events."""
        if not self.events.speeds or self.drives.mode != "droop":
            return self.drives.torque(t, omega)
        d = self.model.drive
        return d.gain * (d.sync_speed(t) * self.events.speed_factor(t) - omega)

    def _tension(self, s: np.ndarray, v: np.ndarray, t=None) -> tuple[np.ndarray, np.ndarray]:
        dv = np.roll(v, -1, axis=-1) - v
        tension = np.maximum(self._pretension(t) + s + self._c * dv, 0.0)
        if self._breaks and t is not None:
            tension = tension * self._intact(t)
        return tension, dv

    def _intact(self, t) -> np.ndarray:
        """1 where a contact point holds, 0 where it has broken: (n,) or (T, n)."""
        return self.events.intact(t, self.model.n)

    def rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        n = self.model.n
        s, v = z[:n], z[n:]
        tension, dv = self._tension(s, v, t)
        mass, resist = self._mass_resistance(t)
        force = tension - np.roll(tension, 1) - resist * np.tanh(v / self.v_eps)
        rows, r = self.drives.rows, self.drives.radii
        force[rows] += self._drive_torque(t, v[rows] / r) / r
        return np.concatenate([self._k * dv, force / mass])

    def jacobian(self, t: float, z: np.ndarray) -> sp.csr_array:
        n = self.model.n
        s, v = z[:n], z[n:]
        active = (self._pretension(t) + s + self._c * (np.roll(v, -1) - v) > 0).astype(float)
        if self._breaks:
            active = active * self._intact(t)
        d = self._d
        mass, resist = self._mass_resistance(t)
        minv = sp.diags_array(1.0 / mass)
        j_vs = -(minv @ d.T @ sp.diags_array(active))
        fric = resist / self.v_eps / np.cosh(v / self.v_eps) ** 2
        diag = fric.copy()
        if self.drives.mode == "droop":
            diag[self.drives.rows] += self.model.drive_damping()
        j_vv = -(minv @ (d.T @ sp.diags_array(active * self._c) @ d + sp.diags_array(diag)))
        j_sv = sp.diags_array(self._k) @ d
        return sp.block_array([[None, j_sv], [j_vs, j_vv]], format="csr")

    def spectrum_bound(self) -> np.ndarray:
        t = self.model.table
        # the largest resistance and the lightest elements a load profile gives (a jam's
        # or heap's factor is left out, as before the events had their module: its
        # friction slope is steep only near standstill, where the chain does not run)
        mass = np.min([t.mass, *(m for _, m, _ in self._loads)], axis=0)
        resist = np.max([self._w, *(w for _, _, w in self._loads)], axis=0)
        extra = resist / self.v_eps / mass
        if self.drives.mode == "droop":
            extra = np.concatenate(
                [extra, self.model.drive_damping() / mass[self.model.sprocket_rows()]])
        bounds = [damped_spectrum_bound(self.model, extra_real=extra)]
        bounds += [damped_spectrum_bound(_loaded_model(self.model, prof))
                   for _, prof in self.events.loads]
        return np.concatenate(bounds)

    def linear_form(self) -> None:
        return None

    def outputs(self, times: np.ndarray, states: np.ndarray) -> PlantOutputs:
        t = self.model.table
        n = t.n
        s, v = states[:, :n], states[:, n:]
        tension, _ = self._tension(s, v, times)
        omega = v[:, self.drives.rows] / t.radii
        return PlantOutputs(tension=tension, velocity=v, speed=omega,
                            torque=self._drive_torque(times, omega))


def _loaded_model(model: ChainModel, profile) -> ChainModel:
    """``model`` with the coal of ``profile`` on the carrying strand (same lumping)."""
    cfg = model.config
    alt = build_model(cfg.replace(load=dataclasses.replace(cfg.load, profile=profile)))
    return alt if model.table.I0 == 1 else alt.lumped(model.table.I0)


def _loaded(model: ChainModel, profile) -> tuple[np.ndarray, np.ndarray]:
    """Element masses and trough resistances of ``model`` under ``profile``."""
    t = _loaded_model(model, profile).table
    return t.mass, t.resistance
