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
   (:func:`.calibration_runs.calibration_configs`; 7 runs with the default ``spread =
   0.25``). The runs span the operating range the configuration may be wrong by, so the map
   is not fitted to one operating point (fitted on the configured run alone, a truth 20 %
   below the configured pretension came out at 1.1 % RMS but 6 % at the worst contact
   point).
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
   seven lags at 1.4 %. Then the **sprocket phase** (``settings.phase_harmonics = K``,
   3 by default; :mod:`.phase`): for each sprocket ``cos k psi``, ``sin k psi``,
   ``k = 1..K``, ``psi`` the pocket phase (``z theta`` from the ``angle_*`` columns or the
   integrated speed, referred to the record's own torque ripple), plain and times the
   load term ``mean(d) / P`` and the speed term ``omega / omega_0 - 1``: ``12 K`` more
   columns (36). What the phase adds, measured on the multibody plant's paper conveyor
   (a map fitted on the seven virtual runs, judged on truths of other coal, pretension and
   speed; ``benchmarks/prototype_variants.py``): RMS 0.73-1.04 % without, 0.63-0.84 % with;
   the worst contact point 1.34-1.81 % without, 1.01-1.37 % with.
   The target is the virtual truth **in its band**, low-pass filtered at
   ``settings.truth_band`` (20 Hz, zero-phase, :mod:`chaintension.simulation.band`), the
   band estimates are judged in: the meshing impacts above it are no feature's linear
   function and, fitted to, pull the map off what it can carry (on the multibody plant the
   fit to the raw truth, judged in the band, was 1.8-2.6 % RMS against 0.7-1.0 %).
   With an observer as the base instead of the interpolation (``settings.base``, the
   dimension-minimized observers), the leading components of its posterior state follow
   (``settings.base_state``, 64 by default): the map then undoes the filter's own error,
   which the readings alone cannot (:mod:`.calibration_base` says why and what it gave).
4. The estimate is ``T_hat = T_baseline + W^T phi(t)``. Its 1 sigma at each contact point
   is half the 95.45 % quantile of the absolute residual there over the virtual runs, so
   that 2 sigma holds the share of the errors a normal error would (the residual is not
   normal near the sprockets). Which residual (``settings.band``):

   - ``"fit+bias"`` (the default until the operating-point band below, which meets the
     per-point bar on 7 of 8 multibody truths against its 1): the in-sample residual's
     band, combined (root sum of
     squares) at each point with the **operating-point bias**: the RMS over the runs of
     each run's *mean* residual under the map fitted on the other runs (leave one run
     out). The fit's residual is the error at an operating point the map has seen; the
     held-out runs' mean error is how far the map's mean at a point moves at an operating
     point it has not seen, which is what a record off the configuration adds.
   - ``"held-out"``: the whole residual of each run under the map fitted on the other
     runs. With the seven-run design it is an extrapolation (the run at 1.25 x the speed
     predicted from runs at 1 x at most) and too wide for a record inside the design: on
     the multibody plant's paper conveyor 99.2-99.8 % of the errors of truths of other
     load, pretension and speed lay inside 2 sigma, up to 100 % at some points; the
     in-sample band alone held 94.1-97.5 % overall but 89.1 % at the worst point of a
     truth with 30 % less coal; ``"fit+bias"`` 95.3-98.0 %, 90.5 % at the worst point
     (``benchmarks/prototype_variants.py``; the band's choice is a measured one).
   - ``"fit"``: the in-sample residual alone.
   - ``"operating-point"`` (default): each virtual run's own in-sample band, read at the record's
     operating point (:mod:`.calibration_band`): the record's step along coal, pretension
     and speed is estimated from its mean readings, speed and torque (a least-squares map
     fitted on the runs; within 0.01 of a design step on the multibody paper conveyor's
     truths), and the configured run's band is widened toward the band of the design run on
     the record's side by that step. Issue 12's bar (2-sigma coverage within 90-99 % at
     every contact point), multibody truths on multibody calibrations, min-max over
     points (``fit+bias`` before): tuned on paper 0.948-0.974 (0.956-0.995),
     coal-30%-off 0.913-0.962 (0.889-0.971), pretension-20%-off 0.949-0.983
     (0.944-0.997), speed-15%-off 0.941-0.973 (0.925-0.996); not tuned on
     pockets-9-coal+30%-off 0.955-0.986 (0.848-0.981), centre-15.2m-pretension-15%-off
     0.947-0.986 (0.950-0.989), pockets-6 0.943-0.977 (0.950-1.000), and all-off
     0.929-0.993 (0.911-0.991: still over at point 75), seen before the widening-only
     form was chosen. On the prototype plant 4 of 6 cases meet it (``fit+bias``: 5):
     pretension-20%-off 0.999 at point 1 (1.000), all-off 0.896 at point 72 (0.902).
     A point's coverage moves by about 0.2-0.3 % (up to 0.6 %) with the record's noise
     seed or between the steady window's halves, so the all-off misses are at the
     chance level. The map, and so the RMS and the worst point, are the same as with the
     other bands (``benchmarks/coverage_cache.py``, then ``benchmarks/coverage_bands.py
     --rules fit+bias,operating-point --noise``).
5. A held-out-sensor check on the record itself widens the band when the record is not
   like the virtual runs: for each tension sensor a map is fitted, on the same runs, from
   the features with that sensor's reading replaced by its neighbours' interpolation to
   the reading itself. On a record, each sensor is predicted so and the RMS of the misses,
   pooled over sensors, is divided by the same on the virtual runs (held out by run); the
   band is multiplied by that ratio where it exceeds 1 (:meth:`Calibration.check_ratio`).
   This is the model-form term: the virtual plant's error between sensors shows in how
   well it predicts a sensor it is not given.

The plant of the virtual runs is a setting (``CalibrationSettings.plant``, a key of
:data:`chaintension.simulation.plants.PLANTS`; the ``prototype`` by default), recorded in
the result's attributes with the band and the check's ratio.

What it is not: the truth's load, pretension or speed are never given to it; it uses the
record's tension sensors, the two encoders (speed, and angle where the record has it) and
the two drive torques. It carries the virtual prototype's physics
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
import datetime as _dt
import time as _time
from dataclasses import dataclass

import numpy as np

from .._version import __version__
from ..errors import DataError
from ..io.layout import SensorLayout
from ..io.sensor_table import SensorData
from ..model.chain import ChainModel
from ..simulation.band import truth_in_band
from .baseline import BASELINES, BaselineResult
from .calibration_band import fit_operating_band, operating_point_band, operating_summary
from .calibration_base import StateBasis, base_and_state, base_estimate, fit_state_basis
from .calibration_check import (
    bias_sensitivity,
    check_ratio,
    complete_samples,
    sensor_flags,
    sensor_residuals,
)
from .calibration_features import (
    FEATURE_LAGS,
    calibration_features,
    held_out_sensor,
    phase_spec,
    sensor_columns,
    sensor_positions,
    sensor_profile,
)
from .calibration_fit import band_of_kind, fit_map, held_out_residuals
from .calibration_runs import CalibrationSettings, calibration_key, virtual_runs
from .design import design_observer
from .resolution import FullResolution
from .sensor_check import (
    FLAG_SIGMA,
    FLAG_WINDOW,
    LONG_WINDOW,
    judged_samples,
    moving_mean_rms,
    window_samples,
)

__all__ = ["Calibration", "base_estimate", "calibrated_estimate", "calibration_features",
           "fit_calibration", "fit_map", "held_out_residuals"]


@dataclass(frozen=True, eq=False)
class Calibration:
    """A fitted model-error correction (see the module docstring).

    Attributes
    ----------
    points : tuple of int
        The sensor layout's contact points it was fitted for (full-model numbering).
    rate : float, Hz
    contact_point : ndarray of int, (n,)
        The contact points it estimates (full-model numbering): the model's, or with
        :attr:`base_points` every link of the full model.
    weights : ndarray, (f, n)
        ``W``: the correction is ``phi(t) @ W``, N; ``f = 8 q + 5 + 12 K`` features of the
        readings (:func:`calibration_features`) plus ``state_basis.size`` of the base
        observer's state.
    sigma : ndarray, (n,), N
        The 1 sigma at each contact point before the record's check: half the 95.45 %
        quantile of the absolute residual there over the virtual runs (held out or in
        sample, ``settings.band``).
    sigma_fit : ndarray, (n,), N
        The same from the in-sample residual (for comparison; equal to ``sigma`` with
        ``band = "fit"``).
    check_weights : ndarray, (8 q + 5, q) or None
        One map per tension sensor, fitted with that sensor held out, from the features
        (the held-out reading replaced by its neighbours' interpolation) to its reading
        minus that interpolation; ``None`` with one sensor or ``settings.check`` false.
    check_rms : ndarray, (q,) or None, N
        RMS over the virtual runs of each held-out sensor's residual, each run predicted
        by the maps fitted on the other runs.
    check_mean_rms : ndarray, (q,) or None, N
        The same for the residual's moving mean over
        :data:`.sensor_check.FLAG_WINDOW`: the scale of the sensor check
        (:mod:`.sensor_check`); ``None`` (no sensor check) in a file written before it.
    check_long_rms : ndarray, (q,) or None, N
        The same over :data:`.sensor_check.LONG_WINDOW`, where the check judges; ``None``
        (the short window alone) in a file written before it.
    base_points : ndarray of int, (m,) or None
        With ``settings.every_link`` and a lumped model: the lumped model's contact points,
        where the base estimates (full numbering); the base is carried from them to every
        link (:class:`.resolution.FullResolution`) before the correction. ``None``: the
        base estimates :attr:`contact_point` itself.
    run_sigma : ndarray, (k, n) or None, N
        Each virtual run's own in-sample band (half the 95.45 % quantile of its residual
        under the map), for ``band = "operating-point"`` (:mod:`.calibration_band`);
        ``None`` in a file written before it.
    run_step : ndarray, (k, m) or None
        Each run's step along ``settings.vary`` in design units
        (:func:`.calibration_band.design_steps`).
    step_map : ndarray, (4, m) or None
        From a record's :func:`.calibration_band.operating_summary` to its step.
    state_basis : StateBasis or None
        With ``settings.base_state`` and an observer base: the projection of the base
        observer's posterior state whose components are the last features
        (:mod:`.calibration_base`); ``None`` otherwise.
    feature_mean : ndarray, (8 q + 5,)
        The features' mean over the virtual runs (fills missing speeds and torques).
    runs : tuple of str
        The virtual conveyors fitted on.
    settings : CalibrationSettings
    fit_s : float
        Wall time of the runs and the fit, s.
    config_key : str
        :func:`calibration_key` of the configuration it was fitted for ("" : not checked).
    created : str
        When it was fitted (ISO 8601, UTC).
    version : str
        The chaintension version that fitted it.
    """

    points: tuple[int, ...]
    rate: float
    contact_point: np.ndarray
    weights: np.ndarray
    sigma: np.ndarray
    sigma_fit: np.ndarray
    check_weights: np.ndarray | None
    check_rms: np.ndarray | None
    feature_mean: np.ndarray
    runs: tuple[str, ...]
    settings: CalibrationSettings
    fit_s: float
    config_key: str = ""
    created: str = ""
    version: str = ""
    check_mean_rms: np.ndarray | None = None
    run_sigma: np.ndarray | None = None
    run_step: np.ndarray | None = None
    step_map: np.ndarray | None = None
    state_basis: StateBasis | None = None
    check_long_rms: np.ndarray | None = None
    base_points: np.ndarray | None = None

    def check(self, model: ChainModel, layout: SensorLayout) -> None:
        """Raise :class:`DataError` unless fitted for this conveyor (configuration key),
        this model's contact points and this sensor layout."""
        if (self.config_key and model.config is not None
                and calibration_key(model.config) != self.config_key):
            raise DataError(f"the calibration was fitted for another conveyor (configuration "
                            f"key {self.config_key[:12]}, this one "
                            f"{calibration_key(model.config)[:12]}): fit one for it "
                            "(chaintension calibrate)")
        if tuple(int(p) for p in layout.points) != self.points:
            raise DataError(f"the calibration was fitted for sensors at {list(self.points)}, "
                            f"the record has {[int(p) for p in layout.points]}")
        if abs(layout.rate - self.rate) > 1e-6 * self.rate:
            raise DataError(f"the calibration was fitted at {float(self.rate):g} Hz, the "
                            f"record is sampled at {float(layout.rate):g} Hz")
        pts = np.asarray(model.table.contact_origin, dtype=int)
        own = self.contact_point if self.base_points is None else self.base_points
        if not np.array_equal(pts, own):
            raise DataError(f"the calibration's base estimates {own.size} contact points, "
                            f"the model has {pts.size} (another I0 or conveyor)")

    def check_ratio(self, model: ChainModel, data: SensorData,
                    residuals: np.ndarray | None = None) -> float | None:
        """The held-out-sensor check on a record: how much worse than on the virtual runs
        the calibration predicts a sensor it is not given
        (:func:`.calibration_check.check_ratio`; ``None`` without check maps or without a
        complete sample).

        ``residuals``: :meth:`sensor_residuals` of ``data`` (or of a record equal to it
        wherever ``data`` is complete), if already at hand.
        """
        if self.check_weights is None or not complete_samples(data).any():
            return None
        if residuals is None:
            residuals = self.sensor_residuals(model, data)
        return check_ratio(data, residuals, self.check_rms)

    def sensor_residuals(self, model: ChainModel, data: SensorData) -> np.ndarray:
        """Each tension sensor's reading minus its prediction from the others (their
        interpolation plus the held-out map ``check_weights[:, i]``), ``(T, q)`` N
        (:func:`.calibration_check.sensor_residuals`).

        Raises
        ------
        DataError
            Without check maps (one sensor, or fitted with ``check = False``).
        """
        if self.check_weights is None:
            raise DataError("the calibration has no held-out-sensor maps (one sensor, or "
                            "fitted without the check)")
        return sensor_residuals(model, data, self.points, self.check_weights,
                                phase_spec(model, self.settings))

    def faulty_sensors(self, model: ChainModel, data: SensorData,
                       residuals: np.ndarray | None = None, *,
                       threshold: float = FLAG_SIGMA) -> np.ndarray:
        """The sensor check of :mod:`.sensor_check` on a record: the sample index at which
        each tension sensor is flagged, ``(q,)`` int, ``-1`` where not (all ``-1``
        without the check's scale, ``check_mean_rms``). Judged only where the chain runs
        (:func:`.sensor_check.judged_samples`), over :data:`.sensor_check.FLAG_WINDOW` and,
        with ``check_long_rms``, :data:`.sensor_check.LONG_WINDOW`; ``threshold`` in
        sigmas."""
        if self.check_mean_rms is None or self.check_weights is None:
            return np.full(len(self.points), -1)
        scales = [(FLAG_WINDOW, self.check_mean_rms)]
        if self.check_long_rms is not None:
            scales.append((LONG_WINDOW, self.check_long_rms))
        if residuals is None:
            residuals = self.sensor_residuals(model, data)
        return sensor_flags(model, data, residuals, scales, self.rate,
                            self.bias_sensitivity(model), threshold=threshold)

    def bias_sensitivity(self, model: ChainModel) -> np.ndarray:
        """``S[i, j]``: how much a constant bias on tension sensor ``j`` moves sensor
        ``i``'s residual of :meth:`sensor_residuals` (per newton of bias), ``(q, q)``
        (:func:`.calibration_check.bias_sensitivity`)."""
        return bias_sensitivity(model, self.points, self.check_weights)

    def operating_step(self, model: ChainModel, data: SensorData, phi: np.ndarray,
                       complete: np.ndarray | None = None) -> np.ndarray:
        """The record's step from the configuration along ``settings.vary`` in design
        units, ``(m,)``: :attr:`step_map` applied to the
        :func:`.calibration_band.operating_summary` of its features ``phi`` ``(T, f)``
        over the complete samples after the configured drive ramp (all complete samples
        if none is after it; all samples if none is complete)."""
        keep = np.ones(phi.shape[0], bool) if complete is None else complete.copy()
        if not keep.any():
            keep[:] = True
        steady = keep & (data.time >= float(model.config.drive.ramp_time))
        rows = steady if steady.any() else keep
        return operating_summary(phi[rows], len(self.points)) @ self.step_map

    def apply(self, model: ChainModel, data: SensorData, layout: SensorLayout
              ) -> BaselineResult:
        """The corrected estimate over a record: baseline plus ``phi(t) @ W``.

        Its 1 sigma is :attr:`sigma` (with ``band = "operating-point"``: the runs' bands
        read at the record's :meth:`operating_step`) times ``max(1, ratio)``, the ratio of
        :meth:`check_ratio` on this record (with ``settings.check``): the band widens when
        the record's held-out sensors are predicted worse than the virtual runs' were.
        With ``settings.check``, the sensor check first (:meth:`faulty_sensors`): a flagged
        sensor's readings from its flag on are taken as missing (its ``sensor_fault`` and
        ``fault_time`` say so).

        Returns
        -------
        BaselineResult
            Named ``"calibrated"``; its ``attrs`` say the calibration's plant, band, runs,
            the check's ratio, the factor the band was widened by and (``band =
            "operating-point"``) the record's operating step.
        """
        self.check(model, layout)
        t0 = _time.perf_counter()
        # the sensors' residuals once, for the sensor check and the band's check: they are
        # causal, so where the record stays complete after a flag they are the same
        residuals = (self.sensor_residuals(model, data)
                     if self.settings.check and self.check_weights is not None else None)
        flagged = (self.faulty_sensors(model, data, residuals) if self.settings.check
                   else np.full(len(self.points), -1))
        if (flagged >= 0).any():  # a flagged sensor's readings from its flag on: missing
            ten = np.array(data.tension, dtype=float)
            for j in np.flatnonzero(flagged >= 0):
                ten[flagged[j]:, j] = np.nan
            data = dataclasses.replace(data, tension=ten)
        base, state = base_and_state(model, data, layout, self.settings.base,
                                     modes=self.settings.base_modes,
                                     keep_state=self.state_basis is not None)
        k = (1 + len(FEATURE_LAGS)) * len(self.points)  # the speeds' column
        idx = sensor_columns(model, self.points)
        profile = sensor_profile(model, self.points)
        phase = phase_spec(model, self.settings)
        phi = calibration_features(data, profile, filled=base.tension[:, idx]
                                   if idx is not None else None,
                                   fill_speed_torque=self.feature_mean[k:k + 4], phase=phase)
        if self.state_basis is not None:
            phi = np.hstack([phi, self.state_basis.features(state)])
        out_model, base_t, base_std = model, base.tension, base.tension_std
        if self.base_points is not None:  # the lumped base carried to every link first
            lift = FullResolution.of(model)
            out_model, base_t, base_std = (lift.full, lift.tension(base.tension),
                                           lift.std(base.tension_std))
        tension = base_t + phi @ self.weights
        ratio = self.check_ratio(model, data, residuals) if self.settings.check else None
        factor = 1.0 if ratio is None else max(1.0, ratio)
        missing = ~complete_samples(data)
        sigma, step = self.sigma, None
        if self.settings.band == "operating-point" and self.step_map is not None:
            step = self.operating_step(model, data, phi, ~missing)
            sigma = operating_point_band(self.run_sigma, self.run_step, step)
        std = np.broadcast_to(factor * sigma, tension.shape).copy()
        if missing.any():
            std[missing] = np.maximum(std[missing], base_std[missing])
        attrs = {"calibration_plant": self.settings.plant,
                 "calibration_base": self.settings.base
                 + ("" if self.settings.base_modes is None
                    else f" ({self.settings.base_modes} modes)")
                 + ("" if self.state_basis is None
                    else f", {self.state_basis.size} state components"),
                 "calibration_band": self.settings.band,
                 "calibration_runs": ", ".join(self.runs),
                 "calibration_band_factor": float(factor)}
        if self.base_points is not None:
            attrs["calibration_base_I0"] = int(model.table.I0)
        if ratio is not None:
            attrs["calibration_check_ratio"] = float(ratio)
        if step is not None:
            attrs["calibration_operating_step"] = ", ".join(
                f"{v} {u:+.3f}" for v, u in zip(self.settings.vary, step, strict=True))
        fault = np.zeros(base.measured.shape[1], bool)
        fault_t = np.full(base.measured.shape[1], -1.0)
        for j in np.flatnonzero(flagged >= 0):
            fault[j], fault_t[j] = True, float(data.time[flagged[j]])
        attrs["calibration_flagged"] = ", ".join(
            f"{self.points[j]}@{fault_t[j]:.3f}s" for j in np.flatnonzero(fault)) or "none"
        return dataclasses.replace(
            base, name="calibrated", model=out_model, tension=tension, tension_std=std,
            fault=fault, fault_at=fault_t,
            run_s=base.run_s + _time.perf_counter() - t0, attrs=attrs,
            description="estimated link tension (interpolation between sensors plus a "
                        f"model-error correction fitted on virtual {self.settings.plant} "
                        "runs)")


def fit_calibration(model: ChainModel, layout: SensorLayout, *,
                    settings: CalibrationSettings | None = None, say=None,
                    runs: list | None = None) -> Calibration:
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
    runs : list, optional
        The runs of :func:`.calibration_runs.virtual_runs` for this configuration, layout
        and settings (made here when ``None``); the fit then costs the base estimates and
        the least squares.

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
    t0 = _time.perf_counter()
    if runs is None:
        runs = virtual_runs(cfg, layout, settings, say=say)
    pts = np.asarray(model.table.contact_origin, dtype=int)
    lift = (FullResolution.of(model) if settings.every_link and model.table.I0 > 1
            else None)
    out_pts = pts if lift is None else np.arange(lift.full.n)
    profile = sensor_profile(model, layout.points)
    pos, loop = sensor_positions(model, layout.points)
    q = len(layout.points)
    checking = settings.check and q >= 2
    design = (None if settings.base == "interpolate"
              else design_observer(model, layout, method=settings.base,
                                   modes=settings.base_modes))
    phase = phase_spec(model, settings)
    with_state = design is not None and settings.base_state > 0
    feats, targets, check_feats, check_targets, states = [], [], [], [], []
    for _, truth, data in runs:
        base, state = base_and_state(model, data, layout, settings.base, design=design,
                                     keep_state=with_state)
        states.append(state)
        feats.append(calibration_features(data, profile, phase=phase))
        targets.append(truth_in_band(truth, out_pts, data.time, settings.truth_band)[0]
                       - (base.tension if lift is None else lift.tension(base.tension)))
        if checking:
            held = [held_out_sensor(data, profile, pos, loop, i, phase) for i in range(q)]
            check_feats.append([phi for _, phi in held])
            check_targets.append([data.tension[:, i] - pred for i, (pred, _) in
                                  enumerate(held)])
    state_basis = fit_state_basis(states, settings.base_state) if with_state else None
    if state_basis is not None:
        feats = [np.hstack([f, state_basis.features(x)]) for f, x in
                 zip(feats, states, strict=True)]
    del states
    phi = np.vstack(feats)
    if phi.shape[0] <= phi.shape[1]:
        raise DataError(f"the calibration runs have {phi.shape[0]} samples for "
                        f"{phi.shape[1]} features: make them longer")
    w, sigma_fit = fit_map(phi, targets)  # the runs' corrections not stacked whole
    run_sigma, run_step, step_map = fit_operating_band(runs, feats, targets, w, settings,
                                                       float(cfg.drive.ramp_time), q)
    sigma = (operating_point_band(run_sigma, run_step, np.zeros(run_step.shape[1]))
             if settings.band == "operating-point"
             else band_of_kind(settings.band, feats, targets, sigma_fit))
    held_out = len(feats) >= 2
    check_w = check_rms = check_mean = check_long = None
    k_mean, k_long = (window_samples(w, layout.rate) for w in (FLAG_WINDOW, LONG_WINDOW))
    if checking:
        check_w = np.empty((check_feats[0][0].shape[1], q))
        check_rms, check_mean, check_long = np.empty(q), np.empty(q), np.empty(q)
        judged = [judged_samples(data, cfg, k_long) for _, _, data in runs]
        for i in range(q):
            fi = [cf[i] for cf in check_feats]
            ti = [ct[i][:, None] for ct in check_targets]
            check_w[:, i] = fit_map(np.vstack(fi), np.vstack(ti))[0][:, 0]
            res = held_out_residuals(fi, ti) if held_out else [
                t - f @ check_w[:, i:i + 1] for f, t in zip(fi, ti, strict=True)]
            check_rms[i] = np.sqrt(np.mean(np.vstack(res) ** 2))
            check_mean[i] = moving_mean_rms(res, k_mean)
            check_long[i] = moving_mean_rms(res, k_long, judged)
    return Calibration(points=tuple(int(p) for p in layout.points), rate=float(layout.rate),
                       contact_point=out_pts, base_points=None if lift is None else pts,
                       weights=w, sigma=sigma, sigma_fit=sigma_fit,
                       check_weights=check_w, check_rms=check_rms,
                       check_mean_rms=check_mean, check_long_rms=check_long,
                       run_sigma=run_sigma, run_step=run_step,
                       step_map=step_map, state_basis=state_basis,
                       feature_mean=phi.mean(axis=0), runs=tuple(n for n, _, _ in runs),
                       settings=settings, fit_s=_time.perf_counter() - t0,
                       config_key=calibration_key(cfg),
                       created=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                       version=__version__)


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
