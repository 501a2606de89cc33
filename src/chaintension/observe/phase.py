"""The sprockets' pocket phase from a record: what the polygon action of each wheel follows.

A link seated in a pocket turns with the wheel, so the polygon action of a sprocket (the
chain's speed and effective radius following the seated link's angle) is periodic in
``z theta``, ``z`` the wheel's pockets and ``theta`` its angle. A record gives the angle in
one of two ways:

- ``angle_head`` / ``angle_tail`` columns of the sensor table (an absolute or incremental
  encoder's angle, rad): used where present; a missing sample is bridged by integrating
  the speed from the last angle;
- otherwise the encoders' speed integrated over the record (trapezoid rule, from 0 at the
  first sample).

Neither says where the pockets are: an encoder's zero is not a tooth, and an integrated
angle starts where the record starts. So the phase is referred to the record itself:
:func:`pocket_phase` rotates ``z theta`` so that the drive torque's component at the
pocket frequency (the tooth-passing ripple every driven sprocket shows) has phase 0,
over the samples where the wheel turns. A record and a virtual-prototype run are then
at the same phase whenever their wheels are in the same place relative to the chain's
seated links, whatever their encoders' zeros: the torque ripple is tied to the pockets,
not to the encoder. (Measured on the multibody plant, paper conveyor: the phase features
fitted on virtual runs lower the calibrated estimate's worst contact point from 1.3-1.8 %
to 1.0-1.4 % of the mean tension on truths of other load, pretension and speed; the
record's own alignment is what makes a fit on other runs usable.)

What it assumes: one reference phase over the record (a steady offset). An encoder whose
scale is off drifts the integrated angle (0.1 % at 2.5 rad/s: 9 rad an hour); a record
of hours should carry the angle columns or be estimated in pieces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..io.sensor_table import SensorData

__all__ = ["PhaseSpec", "phase_feature_names", "phase_features", "pocket_phase",
           "sprocket_angle"]

#: A sample counts for the phase reference where the wheel turns at least this share of
#: the record's high speed (its 95th percentile).
_RUNNING_SHARE = 0.5


@dataclass(frozen=True)
class PhaseSpec:
    """What the phase features need of the configuration.

    Attributes
    ----------
    pockets : tuple of int
        ``(z_head, z_tail)``.
    harmonics : int
        Harmonics ``1..K`` of the pocket frequency (``K >= 1``).
    pretension : float, N
        Scales the load term (the mean reading's deviation over the pretension).
    speed : float, rad/s
        The nominal sprocket speed; scales the speed term.
    """

    pockets: tuple[int, int]
    harmonics: int
    pretension: float
    speed: float

    @classmethod
    def from_config(cls, cfg, harmonics: int) -> PhaseSpec:
        """The spec of a :class:`~chaintension.config.ConveyorConfig`."""
        return cls(pockets=(int(cfg.sprocket_head.pockets), int(cfg.sprocket_tail.pockets)),
                   harmonics=int(harmonics), pretension=float(cfg.conveyor.pretension),
                   speed=float(cfg.drive.speed))


def sprocket_angle(data: SensorData) -> np.ndarray:
    """Each sprocket's angle over the record, ``(T, 2)`` rad (see the module docstring).

    The angle columns where the record has them; elsewhere (no column, or a missing
    sample) the speed integrated by the trapezoid rule from the previous angle, a missing
    speed taken as the last one seen (0 before the first).
    """
    t = np.asarray(data.time, dtype=float)
    w = np.array(data.speed, dtype=float)
    for j in range(2):  # hold a missing speed at the last one seen
        bad = np.isnan(w[:, j])
        if bad.any():
            idx = np.where(~bad, np.arange(w.shape[0]), 0)
            np.maximum.accumulate(idx, out=idx)
            w[:, j] = np.where(bad & (idx == 0) & np.isnan(w[0, j]), 0.0, w[idx, j])
    step = 0.5 * (w[1:] + w[:-1]) * np.diff(t)[:, None]
    integral = np.vstack([np.zeros((1, 2)), np.cumsum(step, axis=0)])
    angle = getattr(data, "angle", None)
    if angle is None:
        return integral
    a = np.asarray(angle, dtype=float)
    n = np.arange(a.shape[0])
    out = np.empty_like(integral)
    for j in range(2):
        given = ~np.isnan(a[:, j])
        # the last given sample at or before each sample; none yet: the integral from 0
        last = np.maximum.accumulate(np.where(given, n, -1))
        base = np.where(last >= 0, a[np.maximum(last, 0), j]
                        - integral[np.maximum(last, 0), j], 0.0)
        out[:, j] = base + integral[:, j]
    return out


def pocket_phase(data: SensorData, pockets: tuple[int, int]) -> np.ndarray:
    """Each sprocket's pocket phase, ``(T, 2)`` rad: ``z theta`` referred to the record's
    own torque ripple (see the module docstring).

    Parameters
    ----------
    data : SensorData
    pockets : tuple of int
        ``(z_head, z_tail)``.

    Returns
    -------
    ndarray, (T, 2), rad
        ``z theta + arg(a)``, ``a`` the mean of ``(M - mean M) exp(-i z theta)`` over the
        samples where the wheel turns (speed at least half its 95th percentile); ``z
        theta`` unrotated where the wheel does not turn or the torque is flat.
    """
    theta = sprocket_angle(data)
    out = np.empty_like(theta)
    for j, z in enumerate(pockets):
        ph = z * theta[:, j]
        w = np.abs(np.nan_to_num(data.speed[:, j]))
        running = w >= _RUNNING_SHARE * np.percentile(w, 95) if w.any() else w > 0
        m = data.torque[:, j]
        use = running & np.isfinite(m)
        a = 0j
        if use.sum() > 1:
            x = m[use] - m[use].mean()
            a = np.mean(x * np.exp(-1j * ph[use]))
        out[:, j] = ph + (np.angle(a) if abs(a) > 0 else 0.0)
    return out


def phase_features(data: SensorData, spec: PhaseSpec, deviation: np.ndarray
                   ) -> np.ndarray:
    """The phase features of a record, ``(T, 12 K)``.

    For each sprocket and harmonic ``k = 1..K``: ``cos k psi``, ``sin k psi`` (``psi`` of
    :func:`pocket_phase`), the same times the load term ``mean(d) / P`` and times the
    speed term ``omega / omega_nominal - 1``, so that the polygon action's amplitude may
    follow the load and the speed linearly. Order: the plain terms of both sprockets, then
    the load terms, then the speed terms (the names: :func:`phase_feature_names`).

    Parameters
    ----------
    data : SensorData
    spec : PhaseSpec
    deviation : ndarray, (T, q), N
        The readings' deviation from the configured steady profile (0 where missing).
    """
    psi = pocket_phase(data, spec.pockets)
    cols = []
    for j in range(2):
        for k in range(1, spec.harmonics + 1):
            cols += [np.cos(k * psi[:, j]), np.sin(k * psi[:, j])]
    plain = np.stack(cols, axis=1)
    load = deviation.mean(axis=1, keepdims=True) / spec.pretension
    w = np.nan_to_num(np.asarray(data.speed, dtype=float), nan=spec.speed)
    speed = w.mean(axis=1, keepdims=True) / spec.speed - 1.0
    return np.hstack([plain, plain * load, plain * speed])


def phase_feature_names(harmonics: int) -> list[str]:
    """The names of :func:`phase_features`' columns (pure)."""
    plain = [f"phase_{s}_{f}{k}" for s in ("head", "tail") for k in range(1, harmonics + 1)
             for f in ("cos", "sin")]
    return [*plain, *(f"{n}*load" for n in plain), *(f"{n}*speed" for n in plain)]
