"""The calibrated estimator's checks on a record: each sensor against its prediction.

For each tension sensor ``i`` its reading is predicted from the others: their
interpolation along the loop plus the held-out map ``check_weights[:, i]`` fitted on the
virtual runs with that sensor left out (:func:`.calibration.fit_calibration`). What this
module does with a record, given those maps:

- :func:`sensor_residuals`: each reading minus its prediction, ``(T, q)``;
- :func:`check_ratio`: their RMS pooled over sensors against the virtual runs' (the band's
  record check, :meth:`.calibration.Calibration.check_ratio`);
- :func:`bias_sensitivity`: how a constant bias on one sensor moves every residual;
- :func:`sensor_flags`: the sensor check's rule (:mod:`.sensor_check`) over the residuals'
  moving means.

Pure functions of the arrays a :class:`~.calibration.Calibration` keeps (its methods of the
same names call them).
"""

from __future__ import annotations

import numpy as np

from ..io.sensor_table import SensorData
from ..model.chain import ChainModel
from .calibration_features import (
    FEATURE_LAGS,
    calibration_features,
    held_out_weights,
    sensor_positions,
    sensor_profile,
)
from .phase import PhaseSpec
from .sensor_check import FLAG_SIGMA, check_means, flag_sensors, window_samples

__all__ = ["bias_sensitivity", "check_ratio", "complete_samples", "sensor_flags",
           "sensor_residuals"]


def complete_samples(data: SensorData) -> np.ndarray:
    """The samples with every channel present, ``(T,)`` bool."""
    return ~(np.isnan(data.tension).any(axis=1) | np.isnan(data.speed).any(axis=1)
             | np.isnan(data.torque).any(axis=1))


def sensor_residuals(model: ChainModel, data: SensorData, points, check_weights: np.ndarray,
                     phase: PhaseSpec | None, psi: np.ndarray | None = None,
                     start: int = 0, weights: np.ndarray | None = None) -> np.ndarray:
    """Each tension sensor's reading minus its prediction from the others, ``(T - start,
    q)`` N.

    Parameters
    ----------
    model : ChainModel
    data : SensorData
    points : sequence of int, (q,)
        The sensors' contact points (full numbering).
    check_weights : ndarray, (f, q)
        The held-out maps, one column per sensor.
    phase : PhaseSpec or None
        The phase features' spec the maps were fitted with.
    psi : ndarray, (T, 2), rad, optional
        The pocket phase (a stream's); default the record's own
        (:func:`.calibration_features.calibration_features`).
    start : int
        The residuals of rows ``start ..`` only (the rows before: the features' history).
    weights : ndarray, (q, q), optional
        :func:`.calibration_features.held_out_weights` of the sensors, if at hand.
    """
    profile = sensor_profile(model, points)
    pos, loop = sensor_positions(model, points)
    weights = held_out_weights(pos, loop) if weights is None else weights
    # Each sensor's held-out features (:func:`.calibration_features.held_out_sensor`, whose
    # loop over the sensors this replaces: tested against it) are the record's own features
    # but in what the held-out column changes: its deviation becomes its neighbours'
    # interpolation, d'_i = d_i + delta_i, which moves that column's deviation and lagged
    # differences and the phase features' load term (the mean deviation, by delta_i / q);
    # the map being linear, one feature matrix and those few columns give every residual.
    q = len(points)
    y = np.asarray(data.tension, dtype=float)
    d = np.nan_to_num(y - profile)
    interp = d @ weights.T  # (T, q): sensor i's prediction from the others, less profile_i
    delta = interp - d
    phi = calibration_features(data, profile, phase=phase, psi=psi, start=start)
    w = np.asarray(check_weights, dtype=float)
    own = np.arange(q)
    out = y[start:] - profile - interp[start:] - phi @ w
    rows = np.arange(start, y.shape[0])
    dt = data.dt if y.shape[0] > 1 else 1.0
    corr = delta[start:] * w[own, own]
    for lag_no, lag in enumerate(FEATURE_LAGS, start=1):
        k = max(1, int(round(lag / dt)))
        corr += (delta[start:] - delta[np.maximum(rows - k, 0)]) * w[lag_no * q + own, own]
    if phase is not None and phase.harmonics > 0:
        first, width = (1 + len(FEATURE_LAGS)) * q + 5, 4 * phase.harmonics
        plain = phi[:, first:first + width]
        corr += (plain @ w[first + width:first + 2 * width]) * delta[start:] / (
            q * phase.pretension)
    return out - corr


def check_ratio(data: SensorData, residuals: np.ndarray, check_rms: np.ndarray
                ) -> float | None:
    """``sqrt(sum_i rms_i^2 / sum_i check_rms_i^2)`` over the complete samples: about 1 (or
    less) on a record like the virtual runs, larger where the chain is not like the virtual
    prototype; ``None`` without a complete sample.

    Parameters
    ----------
    data : SensorData
    residuals : ndarray, (T, q), N
        :func:`sensor_residuals` of the record.
    check_rms : ndarray, (q,), N
        The same residuals' RMS over the virtual runs, held out by run.
    """
    ok = complete_samples(data)
    if not ok.any():
        return None
    rec = np.sqrt(np.mean(residuals[ok] ** 2, axis=0))
    return float(np.sqrt(np.sum(rec**2) / max(np.sum(check_rms**2), 1e-30)))


def bias_sensitivity(model: ChainModel, points, check_weights: np.ndarray) -> np.ndarray:
    """``S[i, j]``: how much a constant bias on tension sensor ``j`` moves sensor ``i``'s
    residual of :func:`sensor_residuals` (per newton of bias), ``(q, q)``.

    ``S[j, j] = 1`` (a sensor's prediction does not use its own reading); for ``i != j``,
    ``-(w_ij (1 + W_ii) + W_ji)``: ``w_ij`` the interpolation weight of ``j`` in ``i``'s
    prediction, ``W`` the held-out map's weights on the sensors' deviations (feature rows
    ``0..q-1``; the lagged differences of a constant bias vanish, and its small share in
    the phase features' load term is left out).
    """
    q = len(points)
    pos, loop = sensor_positions(model, points)
    interp = held_out_weights(pos, loop)
    out = np.eye(q)
    for i in range(q):
        wi = check_weights[:q, i]
        for j in np.delete(np.arange(q), i):
            out[i, j] = -(interp[i, j] * (1.0 + wi[i]) + wi[j])
    return out


def sensor_flags(model: ChainModel, data: SensorData, residuals: np.ndarray,
                 scales: list[tuple[float, np.ndarray]], rate: float,
                 sensitivity: np.ndarray, *, threshold: float = FLAG_SIGMA) -> np.ndarray:
    """The sensor check of :mod:`.sensor_check` on a record: the sample index at which each
    tension sensor is flagged, ``(q,)`` int, ``-1`` where not.

    Parameters
    ----------
    model : ChainModel
        With its configuration (where the chain runs: :func:`.sensor_check.judged_samples`).
    data : SensorData
    residuals : ndarray, (T, q), N
        :func:`sensor_residuals` of the record.
    scales : list of (float, ndarray)
        Each window (s) with the RMS of the residual's moving mean over it on the virtual
        runs, ``(q,)`` N.
    rate : float, Hz
    sensitivity : ndarray, (q, q)
        :func:`bias_sensitivity`.
    threshold : float
        In sigmas.
    """
    windows = [window_samples(w, rate) for w, _ in scales]
    sigma = np.maximum([s for _, s in scales], 1e-9)
    mean = check_means(residuals, data, model.config, windows)
    return flag_sensors(mean, sigma, sensitivity, threshold=threshold)
