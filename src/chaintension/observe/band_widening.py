"""The record's widening of a calibrated band: where its innovations exceed a reference.

A band calibrated on a virtual run (:mod:`.band_regimes`) holds for records like the run.
A record off the configured conveyor has other errors, and the innovations show it first:
each tension sensor's normalised innovation squared ``nu**2 / S`` (:func:`sensor_nis`, 1 on
average where the filter's model and noise are right) in a trailing moving mean
(:func:`windowed_nis`), against the virtual run's, gives at each sensor
``sqrt(max(1, ratio))``, linear between neighbouring sensors round the loop
(:func:`widening`). Causal: a record estimated block by block gets the same numbers
(``trailing_mean`` carries the last rows).

Measured on the paper conveyor with 20 % less pretension than configured (MODEL.md section
8b): the 0.1 s ratio was 200 at 0-0.1 s, 26 at 0.2 s, 2.7 at 0.4 s and under 1 from 0.6 s,
where the widening needed was 21, 7.9, 2.4 and under 1.1: it follows the error in time, and
``sqrt`` under-widens it.
"""

from __future__ import annotations

import numpy as np

from ..errors import DataError
from .estimator import EstimateResult
from .filter import innovation_variance

__all__ = ["nis_series", "sensor_nis", "trailing_mean", "widening", "windowed_nis"]


def nis_series(result: EstimateResult) -> tuple[np.ndarray, np.ndarray]:
    """Each tension sensor's normalised innovation squared at every sample, ``(T, q)``
    (0 where not used), and where it was used, ``(T, q)`` bool.

    Raises
    ------
    DataError
        A time-varying design (no steady prior to normalise by).
    """
    design = result.design
    if design.time_varying:
        raise DataError("sensor_nis: the time-varying filter has no steady innovation variance")
    s = design.system
    var = innovation_variance(s.H, design.gain.P_prior)
    q = s.n_outputs - 2
    used = np.asarray(result.measured[:, :q], bool)
    nis = np.where(used, (result.residual[:, :q] / s.y_sigma[:q]) ** 2 / var[:q], 0.0)
    return nis, used


def sensor_nis(result: EstimateResult, samples: np.ndarray) -> np.ndarray:
    """Mean normalised innovation squared of each tension sensor over ``samples``, ``(q,)``.

    ``nu**2 / S`` with ``S = diag(H P^- H^T) + 1`` of the steady prior (scaled units), over
    the samples of ``samples`` (bool, ``(T,)``) at which the sensor was used; 1 on average
    where the filter's model and noise are right. NaN for a sensor never used there.

    Raises
    ------
    DataError
        A time-varying design (no steady prior to normalise by).
    """
    nis, used = nis_series(result)
    used = used & np.asarray(samples, bool)[:, None]
    n = used.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, np.where(used, nis, 0.0).sum(axis=0) / n, np.nan)


def trailing_mean(nis: np.ndarray, used: np.ndarray, window: int, carry=None):
    """Trailing moving mean of one block's NIS (pure): ``(mean (T, q), carry)``.

    ``nis`` is 0 where not ``used`` (as :func:`nis_series` gives it). ``mean`` is over the
    used samples of the last ``window`` (NaN where none); ``carry`` is
    the ``window - 1`` last rows (NIS and use) the next block needs (``None`` before the
    first block), so consecutive blocks get the whole record's means.
    """
    k = 0
    if carry is not None and carry[0].shape[0]:
        k = carry[0].shape[0]
        nis, used = np.vstack([carry[0], nis]), np.vstack([carry[1], used])
    n_t = nis.shape[0]
    c_nis = np.concatenate([np.zeros((1, nis.shape[1])), np.cumsum(nis, axis=0)])
    c_use = np.concatenate([np.zeros((1, nis.shape[1])), np.cumsum(used, axis=0)])
    hi = np.arange(k, n_t) + 1
    lo = np.maximum(hi - int(window), 0)
    n = c_use[hi] - c_use[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n > 0, (c_nis[hi] - c_nis[lo]) / n, np.nan)
    keep = max(int(window) - 1, 0)
    tail = (nis[n_t - keep:].copy(), used[n_t - keep:].copy()) if keep else \
        (nis[:0].copy(), used[:0].copy())
    return mean, tail


def windowed_nis(result: EstimateResult, window: int) -> np.ndarray:
    """Each tension sensor's NIS, trailing moving mean over ``window`` samples, ``(T, q)``.

    Only the samples at which the sensor was used count (NaN where none in the window); at
    the record's start the window is what there is. Causal, so that a record estimated
    block by block gets the same numbers (:meth:`RegimeBand.stream`).
    """
    nis, used = nis_series(result)
    return trailing_mean(nis, used, window, None)[0]


def widening(record: np.ndarray, reference: np.ndarray, at: np.ndarray,
             n: int) -> np.ndarray:
    """The band's widening along the loop from the sensors' innovations (pure).

    At each sensor ``sqrt(max(1, record / reference))`` (the record's NIS over the virtual
    run's: an error larger than the one calibrated on shows in the innovations first),
    linear in the contact index between neighbouring sensors, round the loop (the last
    sensor's neighbour is the first). Never below 1: it only widens. A sensor without a
    ratio (NaN) counts 1.

    Parameters
    ----------
    record : ndarray, (q,) or (T, q)
        The record's NIS (:func:`windowed_nis`).
    reference : ndarray, broadcastable to ``record``
        The virtual run's (:func:`sensor_nis`).
    at : ndarray of int, (q,)
        The sensors' contact indices (0 .. n - 1, increasing).
    n : int
        Contact points round the loop.

    Returns
    -------
    ndarray, (n,) or (T, n)
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.asarray(record, dtype=float) / np.asarray(reference, dtype=float)
    w = np.sqrt(np.maximum(1.0, np.where(np.isfinite(ratio), ratio, 1.0)))
    at = np.asarray(at, dtype=int)
    # linear interpolation round the loop as weights (n, q): two per contact point
    x = np.arange(n)
    j = np.searchsorted(at, x, side="right") - 1  # the sensor at or before (-1: wraps)
    left = at[j]
    right = np.where(j + 1 < at.size, at[(j + 1) % at.size], at[0] + n)
    left = np.where(j < 0, at[-1] - n, left)
    right = np.where(j < 0, at[0], right)
    span = np.maximum(right - left, 1)
    f = (x - left) / span
    weights = np.zeros((n, at.size))
    np.add.at(weights, (x, j % at.size), 1.0 - f)
    np.add.at(weights, (x, (j + 1) % at.size), f)
    if w.ndim == 1:
        return weights @ w
    out = np.empty((w.shape[0], n))
    chunk = max(1, int(2**22 // max(n, 1)))
    for a in range(0, w.shape[0], chunk):
        np.matmul(w[a:a + chunk], weights.T, out=out[a:a + chunk])
    return out
