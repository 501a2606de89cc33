"""When a conveyor breaks away from rest: which samples of a record are in the break-away.

From a standstill the chain does not start moving all at once: until its last link moves,
part of it still sits in static friction, which the linear model (full Coulomb friction
from the first sample) does not carry; the regime band of :mod:`.band_regimes` widens the
band there. What a record tells of it is the sprockets' speed:

- :func:`breakaway_angle`: on a virtual run (where every link's velocity is known), the
  angle the sprockets have turned from rest when the last link moves;
- :func:`breakaway_mask`: on a record, the samples from a standstill until the sprockets
  have turned that angle since it (causal: block by block it is the same).
"""

from __future__ import annotations

import numpy as np

from ..errors import DataError

__all__ = ["breakaway_angle", "breakaway_mask", "regime_block"]


def _turned(time: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """Sprocket angle turned since the first sample (trapezoid of the mean |speed|), rad."""
    w = np.abs(np.asarray(speed, dtype=float)).mean(axis=1)
    w = np.where(np.isfinite(w), w, 0.0)
    return np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(time))])


def regime_block(time, speed, angle, rest_speed, carry):
    """:func:`breakaway_mask` of one block of a record and what the next block needs:
    ``carry = (t, speed, angle turned, angle at the last standstill or NaN)`` at the
    block's last sample (``None`` before the first block)."""
    if carry is not None:  # the previous block's last sample leads, for the trapezoid
        time = np.r_[carry[0], time]
        speed = np.vstack([carry[1], speed])
    theta = _turned(time, speed) + (0.0 if carry is None else carry[2])
    rest = np.abs(speed).mean(axis=1) < rest_speed
    idx = np.arange(time.size)
    last = np.maximum.accumulate(np.where(rest, idx, -1))
    at_rest = np.where(last >= 0, theta[np.maximum(last, 0)],
                       np.nan if carry is None else carry[3])
    with np.errstate(invalid="ignore"):
        mask = np.isfinite(at_rest) & (theta - at_rest < angle)
    if carry is not None:
        mask, time, speed, theta, at_rest = mask[1:], time[1:], speed[1:], theta[1:], \
            at_rest[1:]
    return mask, (float(time[-1]), speed[-1].copy(), float(theta[-1]), float(at_rest[-1]))


def breakaway_mask(time: np.ndarray, speed: np.ndarray, *, angle: float,
                   rest_speed: float) -> np.ndarray:
    """Which samples of a record are in the break-away (pure), ``(T,)`` bool.

    Parameters
    ----------
    time : ndarray, (T,), s
    speed : ndarray, (T, 2), rad/s
        The sprockets' speeds (an estimate's ``speed``).
    angle : float, rad
        The break-away angle (:func:`breakaway_angle`).
    rest_speed : float, rad/s
        Under this mean speed the sprockets are at rest.

    Returns
    -------
    ndarray of bool, (T,)
        True from a sample at rest until the sprockets have turned ``angle`` since the last
        one; False before the record's first standstill. Causal: block by block
        (:meth:`.band_regimes.RegimeBand.stream`) it is the same.

    Raises
    ------
    DataError
        On mismatched shapes.
    """
    time = np.asarray(time, dtype=float)
    speed = np.asarray(speed, dtype=float)
    if speed.shape != (time.size, 2):
        raise DataError(f"breakaway_mask: speed has shape {speed.shape}, expected "
                        f"({time.size}, 2)")
    return regime_block(time, speed, angle, rest_speed, None)[0]


def breakaway_angle(time: np.ndarray, speed: np.ndarray, velocity: np.ndarray, *,
                    moving_speed: float) -> tuple[float, float]:
    """When a run from rest has every link moving, and the angle turned by then (pure).

    Parameters
    ----------
    time : ndarray, (T,), s
    speed : ndarray, (T, 2), rad/s
        The sprockets' speeds.
    velocity : ndarray, (T, n), m/s
        Every link's velocity (a truth's ``velocity``) at ``time``.
    moving_speed : float, m/s

    Returns
    -------
    (time, angle) : (float s, float rad)
        The first sample after the last one at which some link is slower than
        ``moving_speed``, and the angle the sprockets had turned from the first sample.

    Raises
    ------
    DataError
        When some link is still slower at the last sample (the run ends in break-away).
    """
    slow = (np.abs(np.asarray(velocity)) < moving_speed).any(axis=1)
    if slow[-1]:
        raise DataError(f"the virtual run ends in break-away (a link under {moving_speed:g} "
                        f"m/s at {time[-1]:g} s): run it longer (BandSettings.steady_s)")
    k = int(np.flatnonzero(slow)[-1]) + 1 if slow.any() else 0
    return float(time[k]), float(_turned(time, speed)[k])
