"""Drive forces shared by the plants: droop or prescribed torque, per strand."""

from __future__ import annotations

import numpy as np

from ...errors import SimulationError
from ...model.chain import ChainModel
from .base import TorqueSchedule


class DriveForces:
    """Torque and force of both drives for a given model and optional torque schedule.

    ``torque(t, omega)`` returns the drive torques per strand (N m, shape ``(2,)`` or
    ``(T, 2)`` for vector ``t``); ``omega`` are the sprocket speeds (rad/s).
    """

    def __init__(self, model: ChainModel, torque: TorqueSchedule | None, *,
                 allow_speed: bool = False) -> None:
        self.model = model
        self.schedule = torque
        if torque is None and model.drive.mode == "speed" and not allow_speed:
            raise SimulationError(
                "drive.mode = 'speed' (prescribed sprocket speed, torque read from the "
                "constraint) is built into the 'prototype' and 'multibody' plants only; the "
                "linear and lumped plants take droop or torque drives")
        self.mode = ("torque" if torque is not None else
                     model.drive.mode if model.drive.mode in ("torque", "speed") else "droop")
        self.rows = model.sprocket_rows()
        self.radii = model.table.radii

    def torque(self, t, omega: np.ndarray) -> np.ndarray:
        d = self.model.drive
        if self.mode == "droop":
            return d.droop_torque(t, omega)
        if self.schedule is None:
            return d.prescribed_torque(t)
        t_arr = np.asarray(t, dtype=float)
        if t_arr.ndim == 0:
            return np.asarray(self.schedule(float(t_arr)), dtype=float)
        return np.array([self.schedule(float(ti)) for ti in t_arr], dtype=float)

    def input_vector(self, times: np.ndarray) -> np.ndarray:
        """The first two inputs of the linear form: sync speeds (droop) or torques, (T, 2)."""
        times = np.asarray(times, dtype=float)
        if self.mode == "droop":
            return self.model.drive.sync_speed(times)
        return np.atleast_2d(self.torque(times, np.zeros((times.size, 2))))
