"""What the correction reads: the features of a record (:mod:`.calibration`, step 3) and the
held-out-sensor prediction the sensor check compares each reading with.

Pure functions of a record and the configured model; :mod:`.calibration` fits and applies
the map on them, :mod:`.sensor_check` judges the held-out residuals.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..io.sensor_table import SensorData
from ..model.chain import ChainModel, build_model
from ..model.elements import element_table
from .baseline import loop_interpolation
from .calibration_runs import CalibrationSettings
from .phase import PhaseSpec, phase_features, pocket_phase

__all__ = ["FEATURE_LAGS", "calibration_features", "held_out_sensor", "held_out_weights",
           "phase_spec",
           "sensor_columns", "sensor_positions", "sensor_profile"]

#: The readings' differences over these lags (s) are features (wave direction).
FEATURE_LAGS = (0.002, 0.005, 0.010, 0.020, 0.040, 0.080, 0.160)


def calibration_features(data: SensorData, profile: np.ndarray, *,
                         filled: np.ndarray | None = None,
                         fill_speed_torque: np.ndarray | None = None,
                         phase: PhaseSpec | None = None,
                         psi: np.ndarray | None = None, start: int = 0) -> np.ndarray:
    """The features ``phi(t)`` of :mod:`.calibration` (its docstring's step 3),
    ``(T - start, 8 q + 5 [+ 12 K])``.

    Parameters
    ----------
    data : SensorData
    profile : ndarray, (q,), N
        The configured steady tension at the sensors.
    filled : ndarray, (T, q), N, optional
        Replacements for missing tension readings (the baseline at the sensors).
    fill_speed_torque : ndarray, (4,), optional
        Replacements for missing speeds (rad/s) and torques (N m); default 0.
    phase : PhaseSpec, optional
        With it (and ``phase.harmonics >= 1``), the sprocket-phase features of
        :func:`.phase.phase_features` follow the constant.
    psi : ndarray, (T, 2), rad, optional
        The pocket phase the phase features use (a stream's,
        :class:`.phase.StreamPhase`); default :func:`.phase.pocket_phase` of the record.
    start : int
        The features of rows ``start ..`` only: the rows before are the lagged
        differences' history (a stream's samples in front of its block).

    Returns
    -------
    ndarray, (T - start, 8 q + 5) or (T - start, 8 q + 5 + 12 K)
        Deviations (N), their differences over each of :data:`FEATURE_LAGS` (N), speeds
        (rad/s), torques (N m), 1[, the phase features]. Before a lag's first sample the
        difference is taken to the first sample.
    """
    y = np.array(data.tension, dtype=float)
    if filled is not None:
        y = np.where(np.isnan(y), filled, y)
    d = np.nan_to_num(y - profile)  # a reading still missing: no deviation
    st = np.hstack([data.speed, data.torque]).astype(float)
    fill = np.zeros(4) if fill_speed_torque is None else fill_speed_torque
    st = np.where(np.isnan(st), fill, st)
    rows = np.arange(start, d.shape[0])
    dt = data.dt if d.shape[0] > 1 else 1.0
    cols = [d[start:]]
    for lag in FEATURE_LAGS:
        k = max(1, int(round(lag / dt)))
        cols.append(d[start:] - d[np.maximum(rows - k, 0)])
    cols += [st[start:], np.ones((rows.size, 1))]
    if phase is not None and phase.harmonics > 0:
        whole = dataclasses.replace(data, speed=st[:, :2], torque=st[:, 2:])
        if psi is None:
            psi = pocket_phase(whole, phase.pockets)
        part = dataclasses.replace(whole, time=data.time[start:], tension=y[start:],
                                   speed=st[start:, :2], torque=st[start:, 2:],
                                   angle=None if data.angle is None else data.angle[start:])
        cols.append(phase_features(part, phase, d[start:], psi=psi[start:]))
    return np.hstack(cols)


def phase_spec(model: ChainModel, settings: CalibrationSettings) -> PhaseSpec | None:
    """The phase features' spec of a model's conveyor, or None without them."""
    if settings.phase_harmonics == 0 or model.config is None:
        return None
    return PhaseSpec.from_config(model.config, settings.phase_harmonics)


def sensor_positions(model: ChainModel, points) -> tuple[np.ndarray, float]:
    """The sensors' positions along the loop (m) and the loop's length (m)."""
    full = model.table if model.table.I0 == 1 else element_table(model.config)
    return full.contact_position[np.asarray(points, dtype=int)], float(full.loop_length)


def held_out_sensor(data: SensorData, profile: np.ndarray, positions: np.ndarray,
                     loop_length: float, i: int, phase: PhaseSpec | None = None,
                     psi: np.ndarray | None = None, start: int = 0,
                     weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Sensor ``i`` held out: its reading predicted by its neighbours' interpolation
    ``(T - start,)`` N, and the features with that interpolation in its place ``(T -
    start, f)`` (``psi``, ``start``: as in :func:`calibration_features`; ``weights``: row
    ``i`` of :func:`held_out_weights`, computed here when not given)."""
    others = np.delete(np.arange(positions.size), i)
    w = (held_out_weights(positions, loop_length)[i] if weights is None
         else np.asarray(weights, dtype=float))[others]
    d = np.nan_to_num(data.tension[:, others] - profile[others])
    pred = profile[i] + d @ w
    y = data.tension.copy()
    y[:, i] = pred
    return pred[start:], calibration_features(dataclasses.replace(data, tension=y), profile,
                                              phase=phase, psi=psi, start=start)


def held_out_weights(positions: np.ndarray, loop_length: float) -> np.ndarray:
    """Each sensor's interpolation weights on the others along the loop, ``(q, q)`` (row
    ``i``: sensor ``i`` held out, its own weight 0)."""
    q = positions.size
    out = np.zeros((q, q))
    for i in range(q):
        others = np.delete(np.arange(q), i)
        if others.size:
            w, *_ = loop_interpolation(positions[[i]], positions[others], loop_length)
            out[i, others] = w.toarray()[0]
    return out


def sensor_columns(model: ChainModel, points) -> np.ndarray | None:
    """Columns of the model's contact points at the sensors (None if not all are)."""
    origin = np.asarray(model.table.contact_origin, dtype=int)
    where = {int(p): j for j, p in enumerate(origin)}
    cols = [where.get(int(p)) for p in points]
    return None if any(c is None for c in cols) else np.asarray(cols, dtype=int)


def sensor_profile(model: ChainModel, points) -> np.ndarray:
    """The configured steady tension at the sensors, (q,) N."""
    full = model if model.table.I0 == 1 else build_model(model.config)
    return full.steady_state().tension[np.asarray(points, dtype=int)]
