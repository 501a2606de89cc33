"""Drive laws: droop (induction motor through a gearbox) and prescribed torque (MODEL.md §5).

All torques here are per strand (shaft torque / strands), N m; speeds are sprocket speeds,
rad/s. Index 0 is the head drive, index 1 the tail drive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import ConveyorConfig

__all__ = ["DriveModel", "drive_model", "DRIVES"]

#: Drive names in the order used by every ``(.., 2)`` drive array.
DRIVES = ("head", "tail")

#: A ``drive.ramp_time`` below this (s) starts the drive at once (a ramp of 0).
INSTANT_RAMP = 1e-9


@dataclass(frozen=True, eq=False)
class DriveModel:
    """The drives of one strand.

    Attributes
    ----------
    mode : {"droop", "torque"}
    driven : ndarray of bool, shape (2,)
        Which of head, tail is driven; an undriven sprocket is an idler (zero torque).
    gain : ndarray, shape (2,), N m s/rad per strand
        Droop slope ``M_rated / (strands s_rated omega_nom)``; zero where not driven.
    speed : float, rad/s
        Nominal sprocket speed.
    ramp_time : float, s
        Start-up ramp of the synchronous speed (droop) or of the torque (torque mode).
    torque_steady : ndarray, shape (2,), N m per strand
        Torque mode: steady torque of each drive (the share of the total resistance).
    torque_accel : ndarray, shape (2,), N m per strand
        Torque mode: extra torque during the ramp that accelerates the rigid loop to the
        nominal speed in ``ramp_time``.
    """

    mode: str
    driven: np.ndarray
    gain: np.ndarray
    speed: float
    ramp_time: float
    torque_steady: np.ndarray
    torque_accel: np.ndarray

    def sync_speed(self, t: float | np.ndarray) -> np.ndarray:
        """Synchronous sprocket speed ``omega_sync(t)`` of both drives, rad/s, shape (..., 2)."""
        t = np.asarray(t, dtype=float)
        frac = np.ones_like(t) if self.ramp_time == 0 else np.clip(t / self.ramp_time, 0.0, 1.0)
        return frac[..., None] * self.speed * self.driven

    def prescribed_torque(self, t: float | np.ndarray) -> np.ndarray:
        """Torque-mode torque per strand, N m, shape (..., 2)."""
        t = np.asarray(t, dtype=float)
        ramping = (t < self.ramp_time)[..., None]
        return (self.torque_steady + np.where(ramping, self.torque_accel, 0.0)) * self.driven

    def droop_torque(self, t: float | np.ndarray, omega: np.ndarray) -> np.ndarray:
        """Droop torque per strand ``gain (omega_sync(t) - omega)``, N m, shape (..., 2)."""
        return self.gain * (self.sync_speed(t) - omega)


def drive_model(cfg: ConveyorConfig, *, total_resistance: float, total_mass: float,
                radii: np.ndarray) -> DriveModel:
    """Build the drives from a configuration.

    Parameters
    ----------
    cfg : ConveyorConfig
    total_resistance : float, N
        Sum of the Coulomb resistances of one strand's loop at forward motion.
    total_mass : float, kg
        Sum of element masses (sprockets include their reflected inertia).
    radii : ndarray, shape (2,), m
        Effective radii of head and tail sprocket.
    """
    d = cfg.drive
    driven = np.array([d.head, d.tail])
    per_strand = d.rated_torque / cfg.chain.strands
    # numpy division: an underflowing denominator gives inf, which checks.check_runnable names
    gain = np.where(driven, np.float64(per_strand) / (np.float64(d.rated_slip) * d.speed), 0.0)
    # torque mode: identical drives share the load equally in force, F_j = M_j / R_j
    share_force = np.where(driven, 1.0 / driven.sum(), 0.0)
    # a ramp shorter than any integrator step is an instant start: dividing by a
    # subnormal ramp_time (5e-324) would overflow to an infinite ramp slope and torque
    ramp = 0.0 if d.ramp_time < INSTANT_RAMP else float(d.ramp_time)
    accel = 0.0 if ramp == 0 else d.speed * radii.mean() / ramp
    return DriveModel(mode=d.mode, driven=driven, gain=gain, speed=d.speed,
                      ramp_time=ramp,
                      torque_steady=share_force * total_resistance * radii,
                      torque_accel=share_force * total_mass * accel * radii)
