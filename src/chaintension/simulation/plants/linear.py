"""The linear full-order plant (MODEL.md §7.1): the state-space model, Coulomb resistance as a
constant forward force, two-sided (the chain may carry negative tension)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ...model.chain import ChainModel
from ...model.modes import damped_spectrum_bound
from ...model.statespace import state_space
from ._drive import DriveForces
from .base import LinearForm, PlantOutputs, TorqueSchedule, register_plant


@register_plant("linear")
class LinearPlant:
    """``z' = A z + B u(t)`` with ``u = [drive inputs, 1, 1]`` (nominal resistance).

    In droop mode the drive inputs are the synchronous speeds ``omega_sync(t)``; with torque
    drives (configured, or a ``torque`` schedule given) they are the torques.
    """

    name = "linear"

    def __init__(self, model: ChainModel, *, torque: TorqueSchedule | None = None) -> None:
        self.model = model
        self.drives = DriveForces(model, torque)
        self.ss = state_space(model, inputs=self.drives.mode, points=[])
        self._A = self.ss.A
        self._B = self.ss.B.toarray()

    @property
    def n_states(self) -> int:
        return self.model.n_states

    def initial_state(self) -> np.ndarray:
        return np.zeros(self.n_states)

    def inputs(self, times: np.ndarray) -> np.ndarray:
        """``u(t)``, shape (T, 4)."""
        times = np.atleast_1d(np.asarray(times, dtype=float))
        u = self.drives.input_vector(times)
        return np.hstack([u, np.ones((times.size, 2))])

    def rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        return self._A @ z + self._B @ self.inputs(t)[0]

    def jacobian(self, t: float, z: np.ndarray) -> sp.csr_array:
        return self._A

    def spectrum_bound(self) -> np.ndarray:
        t = self.model.table
        extra = None
        if self.drives.mode == "droop":
            extra = self.model.drive_damping() / t.mass[self.model.sprocket_rows()]
        return damped_spectrum_bound(self.model, extra_real=extra)

    def linear_form(self) -> LinearForm:
        return LinearForm(A=self._A, B=self.ss.B, state_scale=self.ss.state_scale,
                          inputs=self.inputs)

    def outputs(self, times: np.ndarray, states: np.ndarray) -> PlantOutputs:
        t = self.model.table
        n = t.n
        s, v = states[:, :n], states[:, n:]
        tension = np.empty_like(s)
        chunk = max(1, int(4e6 // n))  # blocks, in place: no temporaries for long loops
        for a in range(0, s.shape[0], chunk):
            b = min(s.shape[0], a + chunk)
            vb, tb = v[a:b], tension[a:b]
            np.subtract(vb[:, 1:], vb[:, :-1], out=tb[:, :-1])  # v_{i+1} - v_i
            np.subtract(vb[:, 0], vb[:, -1], out=tb[:, -1])
            tb *= t.damping
            tb += s[a:b]
            tb += t.pretension
        omega = v[:, self.drives.rows] / t.radii
        return PlantOutputs(tension=tension, velocity=v, speed=omega,
                            torque=self.drives.torque(times, omega))
