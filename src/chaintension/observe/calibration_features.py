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
from .phase import PhaseSpec, phase_features

__all__ = ["FEATURE_LAGS", "calibration_features", "held_out_sensor", "phase_spec",
           "sensor_columns", "sensor_positions", "sensor_profile"]

#: The readings' differences over these lags (s) are features (wave direction).
FEATURE_LAGS = (0.002, 0.005, 0.010, 0.020, 0.040, 0.080, 0.160)


def calibration_features(data: SensorData, profile: np.ndarray, *,
                         filled: np.ndarray | None = None,
                         fill_speed_torque: np.ndarray | None = None,
                         phase: PhaseSpec | None = None) -> np.ndarray:
    """The features ``phi(t)`` of :mod:`.calibration` (its docstring's step 3),
    ``(T, 8 q + 5 [+ 12 K])``.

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

    Returns
    -------
    ndarray, (T, 8 q + 5) or (T, 8 q + 5 + 12 K)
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
    cols = [d]
    for lag in FEATURE_LAGS:
        k = max(1, int(round(lag / data.dt)))
        back = np.vstack([np.repeat(d[:1], min(k, d.shape[0]), axis=0), d[:-k]])[:d.shape[0]]
        cols.append(d - back)
    cols += [st, np.ones((d.shape[0], 1))]
    if phase is not None and phase.harmonics > 0:
        cols.append(phase_features(dataclasses.replace(data, speed=st[:, :2], torque=st[:, 2:]),
                                   phase, d))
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
                     loop_length: float, i: int, phase: PhaseSpec | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Sensor ``i`` held out: its reading predicted by its neighbours' interpolation
    ``(T,)`` N, and the features with that interpolation in its place ``(T, f)``."""
    others = np.delete(np.arange(positions.size), i)
    w, *_ = loop_interpolation(positions[[i]], positions[others], loop_length)
    d = np.nan_to_num(data.tension[:, others] - profile[others])
    pred = profile[i] + d @ w.toarray()[0]
    y = data.tension.copy()
    y[:, i] = pred
    return pred, calibration_features(dataclasses.replace(data, tension=y), profile,
                                      phase=phase)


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
