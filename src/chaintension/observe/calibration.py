"""A model-error correction identified on virtual-prototype runs made from the configuration.

What it is
----------
The observers' linear model leaves out what a real chain does between the sensors (the
polygon action, the wrap on the sprockets, the trough's stick-slip), and the
interpolation baseline (:mod:`.baseline`) knows none of it. Both are beaten by a
*static linear map* from what the face measures at one instant to the tension at every
contact point, if the map is fitted where the truth is known. The truth is never known on a
real face; what is known is the conveyor's configuration. So the map is fitted **once per
conveyor and sensor layout on runs of the virtual prototype** (the multibody ``prototype``
plant, :mod:`chaintension.simulation.plants.prototype`) that the tool makes from the
configuration alone, and then applied to the real record:

1. From the configured conveyor the tool makes a small design of virtual conveyors: the
   configuration itself and, one at a time, the coal load, the pretension and the drive
   speed at ``1 - spread`` and ``1 + spread`` times the configured value
   (:func:`calibration_configs`; 7 runs with the default ``spread = 0.25``). The runs span
   the operating range the configuration may be wrong by, so the map is not fitted to one
   operating point (fitted on the configured run alone, a truth 20 % below the configured
   pretension came out at 1.1 % RMS but 6 % at the worst contact point).
2. Each run is sampled with the record's own sensor layout (points, rate, noise) and its own
   noise seed (:func:`chaintension.io.synthesize`).
3. On every sample of every run the correction ``T_true - T_baseline`` (the interpolation
   baseline's error, ``(n,)``) is regressed, by least squares, on the features

   .. math::

       \\phi(t) = [\\, d(t),\\; d(t) - d(t - \\tau_1),\\; \\dots,\\; d(t) - d(t - \\tau_7),\\;
       \\omega(t),\\; M(t),\\; 1 \\,],

   with ``d`` the readings' deviation from the configured steady profile (``q`` columns),
   its differences over the lags ``tau = 2, 5, 10, 20, 40, 80, 160 ms``
   (:data:`FEATURE_LAGS`), ``omega`` the two encoders' speeds and ``M`` the two drive
   torques: ``8 q + 5`` columns. The differences carry the direction the waves travel and
   the phase of the polygon action the readings see (a causal filter of the readings: the
   map runs sample by sample like an observer). With the differences over 5 and 20 ms only,
   the head sprocket's tight side of a 6-pocket conveyor came out at 3 % RMS; with the
   seven lags at 1.4 %.
4. The estimate is ``T_hat = T_baseline + W^T phi(t)``; its 1 sigma at each contact point is
   half the 95.45 % quantile of the fit's absolute residual there over the virtual runs, so
   that 2 sigma holds the share of the virtual runs' errors a normal error would (the
   residual is not normal near the sprockets; its RMS as 1 sigma covered 99.4 % there).
   The band of a model-error correction is its own fit error, not a filter covariance.

What it is not: the truth's load, pretension or speed are never given to it; it uses the
record's tension sensors, the two encoders and the two drive torques. It does not use the
sprocket phase (a record starts at an unknown sprocket angle; a map fitted on the virtual
runs' phase would be wrong by that offset). It carries the virtual prototype's physics
into the estimate: where the real chain differs from the virtual prototype in a way the
design of step 1 does not span, the correction is off by that difference; the band is then
too narrow. The benchmark ``benchmarks/prototype_variants.py`` shows it on truths whose
load, pretension and speed differ from the configuration (outside the design's points), and
on other pockets and centre distances.

Missing samples: a missing tension reading is replaced, for the features, by the
baseline's interpolation at that sensor, a missing speed or torque by the virtual runs'
mean; such samples get the larger of the two estimates' 1 sigma.
"""

from __future__ import annotations

import dataclasses
import time as _time
from dataclasses import dataclass

import numpy as np

from ..config import ConveyorConfig
from ..errors import ConfigError, DataError
from ..io.sensors import SensorData, SensorLayout, synthesize
from ..model.chain import ChainModel, build_model
from ..model.elements import element_table
from ..simulation.run import simulate
from .baseline import BASELINES, BaselineResult, interpolate_estimate

__all__ = ["VARIED", "Calibration", "CalibrationSettings", "calibrated_estimate",
           "calibration_configs", "calibration_features", "fit_calibration", "fit_map"]

#: The readings' differences over these lags (s) are features (wave direction).
FEATURE_LAGS = (0.002, 0.005, 0.010, 0.020, 0.040, 0.080, 0.160)

#: What a calibration's virtual runs may move away from the configuration: name ->
#: (section, field) of :class:`chaintension.config.ConveyorConfig`.
VARIED = {"coal": ("load", "coal_per_metre"), "pretension": ("conveyor", "pretension"),
          "speed": ("drive", "speed")}

#: The fraction of a normal variable within 2 sigma.
_TWO_SIGMA = 0.9545


@dataclass(frozen=True)
class CalibrationSettings:
    """How the virtual-prototype runs of a calibration are made.

    Attributes
    ----------
    spread : float
        Relative step of coal load, pretension and drive speed away from the configured
        values (``0 < spread < 1``); 0.25 by default.
    duration : float or None, s
        Length of each virtual run; ``None``: the configured drive ramp plus 4 s.
    plant : str
        The truth plant of the virtual runs (a key of
        :data:`chaintension.simulation.plants.PLANTS`); ``"prototype"``.
    seed : int
        Seed of the virtual runs' sensor noise (run ``k`` uses ``seed + k``).
    vary : tuple of str
        What the virtual runs move away from the configuration, each a key of
        :data:`VARIED` (default all three: 7 runs; one: 3 runs).
    """

    spread: float = 0.25
    duration: float | None = None
    plant: str = "prototype"
    seed: int = 1000
    vary: tuple[str, ...] = ("coal", "pretension", "speed")

    def __post_init__(self):
        if not (np.isfinite(self.spread) and 0 < self.spread < 1):
            raise ConfigError(f"calibration spread = {float(self.spread)!r}: expected a "
                              "number between 0 and 1 (exclusive)")
        if self.duration is not None and not (np.isfinite(self.duration)
                                              and self.duration > 0.1):
            raise ConfigError(f"calibration duration = {float(self.duration)!r}: expected "
                              "more than 0.1 s")
        bad = [v for v in self.vary if v not in VARIED]
        if bad:
            raise ConfigError(f"calibration vary = {bad[0]!r}: expected one of "
                              f"{', '.join(VARIED)}")


def calibration_configs(cfg: ConveyorConfig, spread: float = 0.25,
                        vary: tuple[str, ...] = tuple(VARIED)) -> dict[str, ConveyorConfig]:
    """The virtual conveyors a calibration is fitted on (pure).

    Parameters
    ----------
    cfg : ConveyorConfig
        The configured conveyor.
    spread : float
        Relative step (see :class:`CalibrationSettings`).
    vary : tuple of str
        Keys of :data:`VARIED`.

    Returns
    -------
    dict
        ``{"configured": cfg, "coal x0.75": ..., "pretension x0.75": ..., ...}``: the
        configuration and, one at a time, each quantity of ``vary`` at ``1 -+ spread``
        times the configured value (a coal-free conveyor gets no coal variants).
    """
    out = {"configured": cfg}
    for f in (1 - spread, 1 + spread):
        for name in vary:
            section, field = VARIED[name]
            value = getattr(getattr(cfg, section), field)
            if value == 0:
                continue
            part = dataclasses.replace(getattr(cfg, section), **{field: f * value})
            out[f"{name} x{f:g}"] = cfg.replace(**{section: part})
    return out


def calibration_features(data: SensorData, profile: np.ndarray, *,
                         filled: np.ndarray | None = None,
                         fill_speed_torque: np.ndarray | None = None) -> np.ndarray:
    """The features ``phi(t)`` of the module docstring, ``(T, 8 q + 5)``.

    Parameters
    ----------
    data : SensorData
    profile : ndarray, (q,), N
        The configured steady tension at the sensors.
    filled : ndarray, (T, q), N, optional
        Replacements for missing tension readings (the baseline at the sensors).
    fill_speed_torque : ndarray, (4,), optional
        Replacements for missing speeds (rad/s) and torques (N m); default 0.

    Returns
    -------
    ndarray, (T, 8 q + 5)
        Deviations (N), their differences over each of :data:`FEATURE_LAGS` (N), speeds
        (rad/s), torques (N m), 1. Before a lag's first sample the difference is taken to
        the first sample.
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
    return np.hstack(cols)


@dataclass(frozen=True, eq=False)
class Calibration:
    """A fitted model-error correction (see the module docstring).

    Attributes
    ----------
    points : tuple of int
        The sensor layout's contact points it was fitted for (full-model numbering).
    rate : float, Hz
    contact_point : ndarray of int, (n,)
        The contact points it estimates (the model's, full-model numbering).
    weights : ndarray, (8 q + 5, n)
        ``W``: the correction is ``phi(t) @ W``, N.
    sigma : ndarray, (n,), N
        The 1 sigma at each contact point: half the fit residual's 95.45 % quantile over
        the virtual runs.
    feature_mean : ndarray, (8 q + 5,)
        The features' mean over the virtual runs (fills missing speeds and torques).
    runs : tuple of str
        The virtual conveyors fitted on.
    settings : CalibrationSettings
    fit_s : float
        Wall time of the runs and the fit, s.
    """

    points: tuple[int, ...]
    rate: float
    contact_point: np.ndarray
    weights: np.ndarray
    sigma: np.ndarray
    feature_mean: np.ndarray
    runs: tuple[str, ...]
    settings: CalibrationSettings
    fit_s: float

    def check(self, model: ChainModel, layout: SensorLayout) -> None:
        """Raise :class:`DataError` unless fitted for this model's points and this layout."""
        if tuple(int(p) for p in layout.points) != self.points:
            raise DataError(f"the calibration was fitted for sensors at {list(self.points)}, "
                            f"the record has {[int(p) for p in layout.points]}")
        if abs(layout.rate - self.rate) > 1e-6 * self.rate:
            raise DataError(f"the calibration was fitted at {float(self.rate):g} Hz, the "
                            f"record is sampled at {float(layout.rate):g} Hz")
        pts = np.asarray(model.table.contact_origin, dtype=int)
        if not np.array_equal(pts, self.contact_point):
            raise DataError(f"the calibration estimates {self.contact_point.size} contact "
                            f"points, the model has {pts.size} (another I0 or conveyor)")

    def apply(self, model: ChainModel, data: SensorData, layout: SensorLayout
              ) -> BaselineResult:
        """The corrected estimate over a record: baseline plus ``phi(t) @ W``.

        Returns
        -------
        BaselineResult
            Named ``"calibrated"``.
        """
        self.check(model, layout)
        t0 = _time.perf_counter()
        base = interpolate_estimate(model, data, layout)
        k = (1 + len(FEATURE_LAGS)) * len(self.points)  # the speeds' column
        idx = _sensor_columns(model, self.points)
        profile = _sensor_profile(model, self.points)
        phi = calibration_features(data, profile, filled=base.tension[:, idx]
                                   if idx is not None else None,
                                   fill_speed_torque=self.feature_mean[k:k + 4])
        tension = base.tension + phi @ self.weights
        missing = (np.isnan(data.tension).any(axis=1) | np.isnan(data.speed).any(axis=1)
                   | np.isnan(data.torque).any(axis=1))
        std = np.broadcast_to(self.sigma, tension.shape).copy()
        if missing.any():
            std[missing] = np.maximum(std[missing], base.tension_std[missing])
        return dataclasses.replace(
            base, name="calibrated", tension=tension, tension_std=std,
            run_s=base.run_s + _time.perf_counter() - t0,
            description="estimated link tension (interpolation between sensors plus a "
                        "model-error correction fitted on virtual-prototype runs)")


def _sensor_columns(model: ChainModel, points) -> np.ndarray | None:
    """Columns of the model's contact points at the sensors (None if not all are)."""
    origin = np.asarray(model.table.contact_origin, dtype=int)
    where = {int(p): j for j, p in enumerate(origin)}
    cols = [where.get(int(p)) for p in points]
    return None if any(c is None for c in cols) else np.asarray(cols, dtype=int)


def _sensor_profile(model: ChainModel, points) -> np.ndarray:
    """The configured steady tension at the sensors, (q,) N."""
    full = model if model.table.I0 == 1 else build_model(model.config)
    return full.steady_state().tension[np.asarray(points, dtype=int)]


def fit_map(phi: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The least-squares map from features to corrections, and its band (pure).

    Parameters
    ----------
    phi : ndarray, (S, f)
        Features of every sample (the last column the constant 1).
    r : ndarray, (S, n), N
        The corrections to fit.

    Returns
    -------
    weights : ndarray, (f, n)
        ``argmin ||phi W - r||`` column by column (columns scaled to unit spread first, so
        that newtons and radians per second weigh alike in the conditioning).
    sigma : ndarray, (n,), N
        Half the 95.45 % quantile of the absolute residual in each column.
    """
    scale = phi.std(axis=0)
    scale[scale == 0] = 1.0
    w, *_ = np.linalg.lstsq(phi / scale, r, rcond=None)
    w = w / scale[:, None]
    # The band: half the fit residual's 95.45 % quantile at each point (a normal error's
    # 2 sigma); the residual is not normal near the sprockets, where its RMS gave 99.4 %.
    sigma = 0.5 * np.quantile(np.abs(r - phi @ w), _TWO_SIGMA, axis=0)
    return w, sigma


def fit_calibration(model: ChainModel, layout: SensorLayout, *,
                    settings: CalibrationSettings | None = None, say=None) -> Calibration:
    """Fit the model-error correction on virtual-prototype runs of the configuration.

    Parameters
    ----------
    model : ChainModel
        The observer's model (full or lumped), with its configuration.
    layout : SensorLayout
        The record's sensors (points, rate, noise levels).
    settings : CalibrationSettings, optional
    say : callable, optional
        Called with a line of text per virtual run.

    Returns
    -------
    Calibration

    Raises
    ------
    DataError
        Without a configuration, or with fewer samples than features.
    """
    if model.config is None:
        raise DataError("a calibration needs the model's configuration (build_model(cfg))")
    settings = settings or CalibrationSettings()
    cfg = model.config
    element_table(cfg)  # validates the conveyor before the runs
    t0 = _time.perf_counter()
    duration = settings.duration or float(cfg.drive.ramp_time) + 4.0
    pts = np.asarray(model.table.contact_origin, dtype=int)
    profile = _sensor_profile(model, layout.points)
    configs = calibration_configs(cfg, settings.spread, settings.vary)
    feats, targets = [], []
    for k, (name, c) in enumerate(configs.items()):
        t1 = _time.perf_counter()
        truth = simulate(build_model(c), duration=duration, plant=settings.plant,
                         solver="rk4", sample_rate=layout.rate).to_xarray()
        data = synthesize(truth, layout, rng=np.random.default_rng(settings.seed + k))
        base = interpolate_estimate(model, data, layout)
        act = truth["tension"].sel(contact_point=pts).interp(time=data.time).values
        feats.append(calibration_features(data, profile))
        targets.append(act - base.tension)
        if say is not None:
            say(f"calibration run {k + 1}/{len(configs)} ({name}): "
                f"{_time.perf_counter() - t1:.1f} s")
    phi = np.vstack(feats)
    r = np.vstack(targets)
    if phi.shape[0] <= phi.shape[1]:
        raise DataError(f"the calibration runs have {phi.shape[0]} samples for "
                        f"{phi.shape[1]} features: make them longer")
    w, sigma = fit_map(phi, r)
    return Calibration(points=tuple(int(p) for p in layout.points), rate=float(layout.rate),
                       contact_point=pts, weights=w, sigma=sigma,
                       feature_mean=phi.mean(axis=0), runs=tuple(configs),
                       settings=settings, fit_s=_time.perf_counter() - t0)


def calibrated_estimate(model: ChainModel, data: SensorData, layout: SensorLayout, *,
                        calibration: Calibration | None = None,
                        settings: CalibrationSettings | None = None, say=None,
                        **_ignored) -> BaselineResult:
    """The calibrated estimate of a record: fit (unless given) and apply.

    Parameters
    ----------
    model : ChainModel
    data : SensorData
    layout : SensorLayout
    calibration : Calibration, optional
        A correction fitted before (:func:`fit_calibration`) for this layout; fitted here
        when ``None`` (7 virtual-prototype runs).
    settings : CalibrationSettings, optional
    say : callable, optional

    Returns
    -------
    BaselineResult
    """
    if calibration is None:
        calibration = fit_calibration(model, layout, settings=settings, say=say)
    return calibration.apply(model, data, layout)


BASELINES["calibrated"] = calibrated_estimate
