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

__all__ = ["PhaseSpec", "StreamPhase", "phase_feature_names", "phase_features",
           "pocket_phase", "sprocket_angle"]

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
    w = _held_speed(np.array(data.speed, dtype=float), np.zeros(2))
    angle = getattr(data, "angle", None)
    return _integrate_angle(np.asarray(data.time, dtype=float), w,
                            None if angle is None else np.asarray(angle, dtype=float))


def _held_speed(w: np.ndarray, before: np.ndarray) -> np.ndarray:
    """``w`` ``(T, 2)`` with a missing speed taken as the last one seen, ``before`` (2,)
    before the first (modified in place and returned)."""
    for j in range(2):
        bad = np.isnan(w[:, j])
        if bad.any():
            idx = np.where(~bad, np.arange(w.shape[0]), 0)
            np.maximum.accumulate(idx, out=idx)
            w[:, j] = np.where(bad & (idx == 0) & np.isnan(w[0, j]), before[j], w[idx, j])
    return w


def _integrate_angle(t: np.ndarray, w: np.ndarray, a: np.ndarray | None) -> np.ndarray:
    """The angle ``(T, 2)`` rad: ``a`` where given (not NaN), else the trapezoid integral
    of ``w`` from the last given sample (from 0 at the first sample if none)."""
    step = 0.5 * (w[1:] + w[:-1]) * np.diff(t)[:, None]
    integral = np.vstack([np.zeros((1, 2)), np.cumsum(step, axis=0)])
    if a is None:
        return integral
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


class StreamPhase:
    """The pocket phase of a stream, block by block and causal: :func:`pocket_phase` with
    its reference taken over the samples seen so far.

    :func:`pocket_phase` refers ``z theta`` to the torque ripple of the whole record, which
    a live stream does not have yet. Here the reference at each sample is the same mean
    over the samples up to it where the wheel turns at half the nominal speed or more
    (the whole record's threshold is half its 95th percentile, not known before its end;
    on a record that runs at the nominal speed they are the same samples, and as the sums
    are exact, the reference at the end of such a record is the whole record's). The
    angle is carried from block to block (the angle columns, or the speed integrated from
    the last sample of the previous block). So the phase of a sample depends on the
    samples before it only, and blocks of any size give the same numbers (tested).

    Why the same samples as the whole record, the ramp's included: the calibration's maps
    were fitted on features referred that way. Measured on the paper conveyor's prototype
    truth with 30 % less coal (``benchmarks/calibrated_stream.py``), a reference that left
    out the ramp settled 0.03-0.05 rad off the record's and left the calibrated stream's
    worst point 0.08 points of coverage under the batch's (0.836 against 0.914 at point
    1); with the ramp's samples it is 0.01 under.

    Parameters
    ----------
    pockets : tuple of int
        ``(z_head, z_tail)``.
    speed : float, rad/s
        The nominal sprocket speed.
    ramp_time : float, s
        Samples before this long after the stream's first are left out of the reference
        (default 0: none).
    settle_samples : int
        A wheel's phase is NaN (not known yet) until its reference holds this many
        samples. Measured on the paper conveyor's prototype truths (1 kHz, 30 % less coal
        and 20 % less pretension than configured, the 1 s ramp), the reference's angle
        against the whole record's: 0.3-0.6 rad 0.2-0.35 s after the wheel passes half
        its speed, 0.06-0.13 rad after 0.7 s (two pocket periods), 0.02-0.04 rad from the
        third second on.
    """

    def __init__(self, pockets: tuple[int, int], speed: float, ramp_time: float = 0.0,
                 settle_samples: int = 2) -> None:
        self.pockets = (int(pockets[0]), int(pockets[1]))
        self.speed = float(speed)
        self.ramp_time = float(ramp_time)
        self.settle_samples = max(2, int(settle_samples))
        self._z = np.asarray(self.pockets, dtype=float)
        self._t_first: float | None = None
        self._last = None  # (time, held speed (2,), angle (2,)) of the last sample
        self._speed_seen = np.zeros(2)  # the last finite speed (a missing one holds it)
        self._sums = np.zeros((3, 2), dtype=complex)  # sum m e, sum e, sum m over use
        self._count = np.zeros(2)

    def advance(self, data: SensorData) -> np.ndarray:
        """The pocket phase of the next block's samples, ``(T, 2)`` rad."""
        t = np.asarray(data.time, dtype=float)
        if t.size == 0:
            return np.empty((0, 2))
        if self._t_first is None:
            self._t_first = float(t[0])
        w = _held_speed(np.array(data.speed, dtype=float), self._speed_seen)
        angle = getattr(data, "angle", None)
        a = None if angle is None else np.asarray(angle, dtype=float)
        if self._last is not None:  # the previous sample as a given angle in front
            t0, w0, th0 = self._last
            a = np.vstack([th0, a if a is not None else np.full((t.size, 2), np.nan)])
            theta = _integrate_angle(np.concatenate([[t0], t]), np.vstack([w0, w]), a)[1:]
        else:
            theta = _integrate_angle(t, w, a)
        self._last = (float(t[-1]), w[-1].copy(), theta[-1].copy())
        self._speed_seen = w[-1].copy()
        ph = self._z * theta
        spd = np.abs(np.nan_to_num(np.asarray(data.speed, dtype=float)))
        m = np.asarray(data.torque, dtype=float)
        use = ((spd >= _RUNNING_SHARE * self.speed) & np.isfinite(m)
               & (t >= self._t_first + self.ramp_time)[:, None])
        e = np.where(use, np.exp(-1j * ph), 0.0)
        mm = np.where(use, m, 0.0)
        s1 = self._sums[0] + np.cumsum(mm * e, axis=0)
        s0 = self._sums[1] + np.cumsum(e, axis=0)
        sm = self._sums[2] + np.cumsum(mm, axis=0)
        n = self._count + np.cumsum(use, axis=0)
        self._sums = np.array([s1[-1], s0[-1], sm[-1]])
        self._count = n[-1].copy()
        ref = s1 - sm / np.maximum(n, 1) * s0
        ok = (n >= self.settle_samples) & (np.abs(ref) > 0)
        return np.where(ok, ph + np.angle(ref), np.nan)


def phase_features(data: SensorData, spec: PhaseSpec, deviation: np.ndarray,
                   psi: np.ndarray | None = None) -> np.ndarray:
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
    psi : ndarray, (T, 2), rad, optional
        The pocket phase (a stream's, :class:`StreamPhase`); default
        :func:`pocket_phase` of the record. Where it is NaN (a stream's phase not known
        yet) the features are 0: the correction's mean over the phase.
    """
    if psi is None:
        psi = pocket_phase(data, spec.pockets)
    cols = []
    for j in range(2):
        for k in range(1, spec.harmonics + 1):
            cols += [np.cos(k * psi[:, j]), np.sin(k * psi[:, j])]
    plain = np.nan_to_num(np.stack(cols, axis=1))
    load = deviation.mean(axis=1, keepdims=True) / spec.pretension
    w = np.nan_to_num(np.asarray(data.speed, dtype=float), nan=spec.speed)
    speed = w.mean(axis=1, keepdims=True) / spec.speed - 1.0
    return np.hstack([plain, plain * load, plain * speed])


def phase_feature_names(harmonics: int) -> list[str]:
    """The names of :func:`phase_features`' columns (pure)."""
    plain = [f"phase_{s}_{f}{k}" for s in ("head", "tail") for k in range(1, harmonics + 1)
             for f in ("cos", "sin")]
    return [*plain, *(f"{n}*load" for n in plain), *(f"{n}*speed" for n in plain)]
