"""Run an observer over sensor data: streaming (:class:`Estimator`) and batch (:func:`estimate`).

Batch estimation is the streaming estimator applied row by row, so both give the same
numbers (complete records take a vectorised path with the same result).
:func:`chaintension.observe.pipeline.estimate_from_data` adds the choice of filter for the
data and packages the result.

Sensor faults are flagged by :class:`chaintension.observe.faults.FaultMonitor` (its module says how)
and a flagged channel is no longer used.
"""

from __future__ import annotations

import dataclasses
import time as _time
from dataclasses import dataclass

import numpy as np
import xarray as xr
from tqdm.auto import tqdm

from ..config import config_to_toml
from ..errors import DataError, plain
from ..io.sensor_table import SensorData
from ..model.drives import DRIVES
from .availability import REDESIGN_AFTER_S, BoundedCache, SteadyRegimes
from .contact_tension import TensionStd, bulk_tension, tension_rows
from .design import ObserverDesign
from .fault_record import record_screen, would_flag
from .faults import FaultMonitor, FaultSettings, channel_limits, noisy_channels
from .filter import FilterState, initial_state, innovation_variance, predict, update

__all__ = ["FaultSettings", "Estimator", "EstimateSample", "EstimateResult", "estimate",
           "run_rows"]


@dataclass(frozen=True, eq=False)
class EstimateSample:
    """The estimate at one sample time.

    Attributes
    ----------
    time : float, s
    tension, tension_std : ndarray, (n_obs,), N
        Estimated tension and its 1 sigma at every contact point of the observer model.
    residual : ndarray, (p,)
        Measurement minus prediction (N for tension, rad/s for speed); 0 where missing.
    measured : ndarray of bool, (p,)
        Which measurements were used in the update.
    speed : ndarray, (2,), rad/s
        Estimated sprocket speeds.
    pretension : float, N
    resistance : ndarray, (2,)
        Estimated resistance multipliers of the return and carrying strands.
    state : ndarray, (N,)
        Posterior scaled state of the observer.
    """

    time: float
    tension: np.ndarray
    tension_std: np.ndarray
    residual: np.ndarray
    measured: np.ndarray
    speed: np.ndarray
    pretension: float
    resistance: np.ndarray
    state: np.ndarray | None = None


class Estimator:
    """Streaming estimation: feed samples one at a time with :meth:`step`.

    Parameters
    ----------
    design : ObserverDesign
    faults : FaultSettings, optional
    redesign_after_s : float, s
        A channel missing this long leaves the steady design (:mod:`.availability`).
    background_designs : bool
        Make the steady design of a new set of sensors in a worker process and go on with
        the current one meanwhile (a live stream: no stall of seconds when sensors are
        flagged); default: at once (a batch estimate, independent of timing).

    Examples
    --------
    >>> est = Estimator(design)                                    # doctest: +SKIP
    >>> for t, y, u in stream:                                     # doctest: +SKIP
    ...     sample = est.step(t, y, u)
    """

    def __init__(self, design: ObserverDesign, *, faults: FaultSettings | None = None,
                 redesign_after_s: float = REDESIGN_AFTER_S,
                 background_designs: bool = False) -> None:
        self.design = design
        self.faults = faults or FaultSettings()
        sysm = design.system
        self._state: FilterState = initial_state(sysm, design.gain,
                                                 time_varying=design.time_varying)
        self._cache = BoundedCache()
        self._t_prev: float | None = None
        self._u_prev = np.zeros(2)
        p = sysm.n_outputs
        self.monitor = FaultMonitor(self.faults, noisy_channels(sysm), sysm.dt,
                                    **_monitor_inputs(sysm, self.faults))
        self._std = TensionStd(sysm.tension_rows)
        self._rows = tension_rows(sysm)
        self._steady_std = None if design.time_varying else self._std(design.gain.P_post)
        # steady Kalman: one design per set of long-available sensors (observe.availability)
        self.regimes = (SteadyRegimes(sysm, design.gain, self._std,
                                      background=background_designs)
                        if not design.time_varying and design.gain.method == "kalman" else None)
        self._redesign_after = float(redesign_after_s)
        self._missing_since = np.full(p, np.nan)
        self._t_offset = sysm.model.table.pretension

    def step(self, t: float, y: np.ndarray, u: np.ndarray, *,
             tensions: bool = True) -> EstimateSample:
        """Take one sample and return the estimate at its time.

        Parameters
        ----------
        t : float, s
            Sample time; later than the previous one, on the observer's grid (a gap of
            several intervals is predicted across).
        y : ndarray, (q + 2,)
            Tensions at the sensors (N, in the layout's order), then head and tail sprocket
            speeds (rad/s); NaN where missing.
        u : ndarray, (2,)
            Drive torques per strand, N m; NaN holds the previous value.
        tensions : bool
            Reconstruct the tension at every contact point (``False``: ``tension`` is
            ``None``, for callers that reconstruct many samples at once from ``state``).

        Raises
        ------
        DataError
            On a wrong shape, a time that is not a finite number or not after the previous
            one, or an infinite reading (the filter's state would never recover from it).
        """
        sysm = self.design.system
        try:
            t = float(t)
        except (TypeError, ValueError):
            raise DataError(f"Estimator.step: time {plain(t)} is not a number") from None
        if not np.isfinite(t):
            raise DataError(f"Estimator.step: time {t!r} s is not finite")
        y = np.asarray(y, dtype=float)
        u = np.asarray(u, dtype=float)
        if y.shape != (sysm.n_outputs,):
            raise DataError(f"Estimator.step: y has shape {y.shape}, expected "
                            f"({sysm.n_outputs},): {', '.join(sysm.names)}")
        if u.shape != (2,):
            raise DataError(f"Estimator.step: u has shape {u.shape}, expected (2,) torques")
        if np.isinf(y).any():
            j = int(np.flatnonzero(np.isinf(y))[0])
            raise DataError(f"Estimator.step: time {t!r} s: {sysm.names[j]} = "
                            f"{float(y[j])!r} is infinite (use NaN for a missing sample)")
        if np.isinf(u).any():
            j = int(np.flatnonzero(np.isinf(u))[0])
            raise DataError(f"Estimator.step: time {t!r} s: torque_{DRIVES[j]} = "
                            f"{float(u[j])!r} is infinite (use NaN to hold the previous value)")
        if self._t_prev is not None:
            steps = int(round((t - self._t_prev) / sysm.dt))
            if steps < 1:
                raise DataError(f"Estimator.step: time {t!r} s is not after the previous "
                                f"sample ({self._t_prev!r} s) by at least one interval")
            self._state = predict(sysm, self._upd, self._u_prev, steps=steps)
        u = np.where(np.isnan(u), self._u_prev, u)
        self._u_prev = u
        self.monitor.drive(t, u)

        available = ~np.isnan(y)
        y_s = np.where(available, y, 0.0) / sysm.y_sigma
        pred = sysm.H @ self._state.x + sysm.y_offset + sysm.Du @ u
        # outliers (monitor.screen) are left out of this update, like missing samples
        outlier = self.monitor.screen(t, y, y_s - pred, available)
        mask = available & ~self.flagged & ~outlier
        self._missing_since = np.where(available, np.nan,
                                       np.where(np.isnan(self._missing_since), t,
                                                self._missing_since))
        regime = None
        if self.regimes is not None:
            gone = self.flagged | (~available & (t - self._missing_since >= self._redesign_after))
            regime = self.regimes.regime(~gone)
            upd = update(sysm, regime.gain, self._state, y_s, mask, u=u, cache=regime.cache)
        else:
            upd = update(sysm, self.design.gain, self._state, y_s, mask, u=u, cache=self._cache)
        self._upd = upd
        self.monitor.observe(t, y, y_s - pred, available & ~outlier, upd.innovation_var)

        x = upd.x
        tension = (self._t_offset + self._rows @ x + sysm.tension_u @ u) if tensions else None
        if regime is not None:
            std = self.regimes.std(regime, mask & regime.keep)
        else:
            std = self._steady_std if upd.P is None else self._std(upd.P)
        residual = np.where(available, (y_s - pred) * sysm.y_sigma, 0.0)
        speed = (sysm.H[-2:] @ x + sysm.Du[-2:] @ u) * sysm.y_sigma[-2:]
        self._t_prev = t
        return EstimateSample(time=float(t), tension=tension, tension_std=std,
                              residual=residual, measured=mask, speed=speed,
                              pretension=float(sysm.pretension(x)),
                              resistance=sysm.resistance(x), state=x)

    @property
    def flagged(self) -> np.ndarray:
        """Channels flagged faulty so far, (p,) bool."""
        return self.monitor.flagged

    @property
    def fault_time(self) -> np.ndarray:
        """Time of each channel's flag, (p,) s (-1 where none)."""
        return self.monitor.fault_time


@dataclass(frozen=True, eq=False)
class EstimateResult:
    """Estimated tension over a whole sensor record, time-major.

    Attributes
    ----------
    design : ObserverDesign
    time : ndarray, (T,), s
    tension, tension_std : ndarray, (T, n_obs), N
    residual : ndarray, (T, p)
    measured : ndarray of bool, (T, p)
    speed : ndarray, (T, 2), rad/s
    pretension : ndarray, (T,), N
    resistance : ndarray, (T, 2)
    sensor_fault : ndarray of bool, (p,)
    fault_time : ndarray, (p,), s (-1 where no fault)
    run_s : float
        Wall time of the estimation loop, s.
    tuning : NoiseTuning or None
        How the process noise was fitted to the record, when it was
        (:func:`estimate_from_data` with ``tune_noise``).
    state : ndarray, (T, N), or None
        The posterior scaled state of every sample (:mod:`.system`'s ``x_hat``), kept only
        when asked (:func:`estimate`'s ``keep_state``; a calibration's correction reads it,
        :mod:`.calibration_base`), else ``None``.
    """

    design: ObserverDesign
    time: np.ndarray
    tension: np.ndarray
    tension_std: np.ndarray
    residual: np.ndarray
    measured: np.ndarray
    speed: np.ndarray
    pretension: np.ndarray
    resistance: np.ndarray
    sensor_fault: np.ndarray
    fault_time: np.ndarray
    run_s: float
    tuning: object = None
    state: np.ndarray | None = None

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second (> 1: faster than real time)."""
        span = float(self.time[-1] - self.time[0]) + self.design.system.dt
        return span / max(self.run_s, 1e-12)

    def to_xarray(self) -> xr.Dataset:
        """The estimate in the simulation's netCDF layout plus the observer's own variables."""
        from .._version import __version__

        sysm = self.design.system
        t = sysm.model.table
        sensors = list(sysm.names)
        sensor_point = [int(s.split("_")[1]) if s.startswith("tension_") else -1
                        for s in sensors]
        coords = {
            "time": ("time", self.time, {"units": "s"}),
            "contact_point": ("contact_point", t.contact_origin.astype(int)),
            "position": ("contact_point", t.contact_position, {"units": "m"}),
            "strand": ("contact_point", t.contact_strand.astype(str)),
            "sensor": ("sensor", sensors),
            "sensor_point": ("sensor", np.array(sensor_point)),
            "drive": ("drive", list(DRIVES)),
            "resistance_strand": ("resistance_strand", ["return", "carrying"]),
        }
        units = ["N"] * (len(sensors) - 2) + ["rad/s"] * 2
        data = {
            "tension": (("time", "contact_point"), self.tension,
                        {"units": "N", "long_name": "estimated link tension"}),
            "tension_std": (("time", "contact_point"), self.tension_std,
                            {"units": "N", "long_name": "1-sigma of the estimated tension"}),
            "residual": (("time", "sensor"), self.residual,
                         {"long_name": "measurement minus prediction (0 where not measured)",
                          "units": ", ".join(sorted(set(units)))}),
            "measured": (("time", "sensor"), self.measured.astype(np.int8),
                         {"long_name": "1 where the sample was used"}),
            "sensor_fault": (("sensor",), self.sensor_fault.astype(np.int8),
                             {"long_name": "1 where the channel was flagged faulty"}),
            "fault_time": (("sensor",), self.fault_time,
                           {"units": "s", "long_name": "time of the fault flag, -1 if none"}),
            "speed": (("time", "drive"), self.speed, {"units": "rad/s"}),
            "pretension": (("time",), self.pretension, {"units": "N"}),
            "resistance_factor": (("time", "resistance_strand"), self.resistance,
                                  {"long_name": "estimated resistance / configured"}),
        }
        attrs = {
            "title": "chaintension estimate",
            "observer": self.design.name,
            "I0": int(t.I0),
            "n_states": int(sysm.n_states),
            "design_s": float(self.design.design_s),
            "run_s": float(self.run_s),
            "realtime_factor": float(self.realtime_factor),
            "process_noise_force": float(sysm.noise.force),
            "process_noise_pretension": float(sysm.noise.pretension),
            "process_noise_resistance": float(sysm.noise.resistance),
            "chaintension_version": __version__,
        }
        if sysm.model.config is not None:
            attrs["config"] = config_to_toml(sysm.model.config)
        return xr.Dataset(data, coords=coords, attrs=attrs)

    def write(self, path):
        """Write :meth:`to_xarray` as netCDF-4 (compressed, atomically:
        :func:`chaintension.io.ncappend.write_netcdf`); returns the path."""
        from ..io.ncappend import write_netcdf

        return write_netcdf(self.to_xarray(), path)


def _check_data(design: ObserverDesign, data: SensorData) -> None:
    sysm = design.system
    pts = tuple(int(p) for p in data.points)
    if pts != sysm.layout.points:
        raise DataError(f"sensor data measure contact points {list(pts)} but the observer was "
                        f"designed for {list(sysm.layout.points)}")
    dt = data.dt
    if abs(dt - sysm.dt) > 1e-6 * sysm.dt:
        raise DataError(f"sensor data step {dt:g} s differs from the observer's "
                        f"{sysm.dt:g} s (rate {sysm.layout.rate:g} Hz)")


def estimate(design: ObserverDesign, data: SensorData, *, faults: FaultSettings | None = None,
             progress: bool = False, keep_state: bool = False) -> EstimateResult:
    """Estimate the tension over a whole sensor record (batch).

    Parameters
    ----------
    design : ObserverDesign
        Designed for the data's sensor points and rate (see :func:`estimate_from_data`
        to design one from the data).
    data : SensorData
    faults : FaultSettings, optional
    progress : bool
    keep_state : bool
        Keep every sample's posterior state in the result (``state``, ``(T, N)``; off by
        default: on a whole face it is as large as the tension itself).

    Returns
    -------
    EstimateResult
    """
    _check_data(design, data)
    faults = faults or FaultSettings()
    if not design.time_varying and _regular_and_complete(design, data):
        t0 = _time.perf_counter()
        fast = _steady_batch(design, data, faults)
        if fast is not None:
            res = fast(_time.perf_counter() - t0)
            return res if keep_state else dataclasses.replace(res, state=None)
    res = _streaming_batch(design, data, faults, progress)
    return res if keep_state else dataclasses.replace(res, state=None)


def _regular_and_complete(design: ObserverDesign, data: SensorData) -> bool:
    steps = np.diff(data.time) / design.system.dt
    return bool(np.all(np.abs(steps - 1) < 1e-6) and not np.isnan(data.measurements).any()
                and np.isfinite(data.torque).all())


def _steady_batch(design: ObserverDesign, data: SensorData, faults: FaultSettings):
    """The steady-gain filter over complete, regular data, vectorised.

    The prior obeys the LTI recursion ``x_{k+1} = Phi (I - K H) x_k + c_k`` with ``c_k``
    computed for all samples in one product, so the loop is one ``N x N`` matrix-vector
    product per sample; innovations, posteriors and the tension at every contact point then
    come from matrix products over all samples (``O(T N n)`` in BLAS, chunked).

    The fault monitor's outlier screen runs inside the loop, only at the few samples where
    the readings alone say a rejection is possible (out of range, or a jump beyond the gate:
    :func:`~chaintension.observe.fault_record.record_screen`); a rejected sample is updated
    without the channel, as :class:`Estimator` does. The monitor's other rules then run on
    the innovations afterwards; if they would flag a channel or declare a plant event (jumps
    on two tension channels within ``window_s``, a drive torque's move), ``None`` is
    returned and the streaming path (which drops the channel, or holds the flags, from then
    on) takes over. Same numbers as
    :class:`Estimator` otherwise (tested), outliers included.
    """
    s, g = design.system, design.gain
    n_t, p = data.time.size, s.n_outputs
    raw = data.measurements
    y = raw / s.y_sigma
    u = data.torque
    resid_in = y - s.y_offset - u @ s.Du.T  # innovation = resid_in - H x_prior
    phik = s.Phi @ g.K
    a_f = s.Phi - phik @ s.H
    c = resid_in @ phik.T + u @ s.Gamma.T
    var = innovation_variance(s.H, g.P_prior)
    inputs = _monitor_inputs(s, faults)
    out_of_range, gate = record_screen(faults, raw, noisy_channels(s),
                                       limits=inputs["limits"], sigma=inputs["sigma"])
    check = out_of_range.any(axis=1)
    with np.errstate(invalid="ignore"):
        check[1:] |= (np.abs(np.diff(raw, axis=0)) > gate).any(axis=1)
    z_gate = faults.z_gate
    outliers = np.zeros((n_t, p), bool)
    rejected: dict[int, np.ndarray] = {}  # sample -> its posterior without the outliers
    cache: dict = {}
    prior = np.empty((n_t, s.n_states))
    x = s.x0.copy()
    pending = np.zeros(p, bool)  # the channel's last reading was rejected
    accepted = np.full(p, np.nan)  # its last accepted reading (where pending)
    last_jump = np.full(p, -np.inf)  # time of the channel's last jump beyond the gate
    for k in range(n_t):
        prior[k] = x
        if not (check[k] or pending.any()):
            x = a_f @ x + c[k]
            continue
        # FaultMonitor.screen: the previous update's innovation variance (1 where the
        # channel was left out) gates the innovation
        nu_k = resid_in[k] - s.H @ x
        out = out_of_range[k].copy()
        if k > 0:
            last = np.where(pending, accepted, raw[k - 1])
            var_prev = np.where(outliers[k - 1], 1.0, var)
            with np.errstate(invalid="ignore"):
                jumps = (np.abs(raw[k] - last) > gate) & (np.abs(nu_k) > z_gate
                                                          * np.sqrt(var_prev)) & ~out
            if jumps.any():
                last_jump[jumps] = data.time[k]
                if (last_jump[:-2] >= data.time[k] - faults.window_s).sum() >= 2:
                    return None  # jumps on two tension channels: a plant event (stream)
                out |= jumps
        accepted = np.where(out & ~pending, raw[k - 1] if k > 0 else np.nan, accepted)
        pending = out
        if not out.any():
            x = a_f @ x + c[k]
            continue
        outliers[k] = out
        upd = update(s, g, FilterState(x=x, P=None), y[k], ~out, u=u[k], cache=cache)
        rejected[k] = upd.x
        x = s.Phi @ upd.x + s.Gamma @ u[k]
    nu = resid_in - prior @ s.H.T
    post = prior + nu @ g.K.T
    for k, xk in rejected.items():
        post[k] = xk

    if faults.enabled:
        with np.errstate(over="ignore", invalid="ignore"):  # a 1e300 reading: an outlier
            e2 = nu**2 / var
        if would_flag(faults, data.time, e2, raw, noisy_channels(s), s.dt,
                      outliers=outliers, sigma=inputs["sigma"], rest=inputs["rest"],
                      u=u, load=inputs["load"]):
            return None

    rows = s.tension_rows
    n_obs = rows.shape[0]
    tension = bulk_tension(s, post, u)
    steady_std = TensionStd(rows)
    std = np.broadcast_to(steady_std(g.P_post), (n_t, n_obs))
    if rejected and g.method == "kalman":  # one measurement fewer: a wider band there
        std = np.array(std)
        regimes = SteadyRegimes(s, g, steady_std)
        for k in rejected:
            std[k] = regimes.std(regimes.full, ~outliers[k])
    residual = nu * s.y_sigma
    speed = (post @ s.H[-2:].T + u @ s.Du[-2:].T) * s.y_sigma[-2:]
    measured = ~outliers

    def finish(run_s: float) -> EstimateResult:
        return EstimateResult(design=design, time=data.time.copy(), tension=tension,
                              tension_std=std, residual=residual, measured=measured,
                              speed=speed, pretension=s.pretension(post),
                              resistance=s.resistance(post),
                              sensor_fault=np.zeros(s.n_outputs, bool),
                              fault_time=np.full(s.n_outputs, -1.0), run_s=run_s,
                              state=post)

    return finish


def _monitor_inputs(s, faults: FaultSettings) -> dict:
    """What the fault monitor knows of the conveyor: each channel's physical range, its
    noise, and the pretension and nominal speed for the at-rest test."""
    cfg = s.model.config
    load = None if cfg is None else (float(cfg.drive.rated_torque / cfg.chain.strands),
                                     float(cfg.drive.ramp_time))
    return {"limits": channel_limits(s, faults), "sigma": s.y_sigma,
            "rest": (float(s.model.table.pretension), float(s.model.drive.speed)),
            "load": load}


def _streaming_batch(design: ObserverDesign, data: SensorData, faults: FaultSettings,
                     progress: bool) -> EstimateResult:
    """:class:`Estimator` over the record, sample by sample; the tensions of all samples
    are then rebuilt from the posteriors at once (one matrix product instead of one per
    sample), the same numbers as :meth:`Estimator.step` gives."""
    est = Estimator(design, faults=faults)
    with tqdm(total=data.time.size, disable=not progress, delay=2.0, mininterval=1.0,
              desc=f"estimate/{design.name}", unit="sample") as bar:
        return run_rows(est, data, 0, data.time.size, bar=bar)


def run_rows(est: Estimator, data: SensorData, start: int, stop: int, *,
             bar=None) -> EstimateResult:
    """Feed rows ``start .. stop - 1`` of ``data`` to ``est`` and gather the estimate.

    The estimator carries its state from the rows it was given before, so consecutive
    calls over consecutive rows give the numbers of one call over all of them.
    ``sensor_fault`` and ``fault_time`` are as at the last row.
    """
    design = est.design
    y_all = data.measurements[start:stop]
    n_t = stop - start
    n_obs = design.system.model.n
    p = design.system.n_outputs
    post = np.empty((n_t, design.system.n_states))
    out_s = np.empty((n_t, n_obs))
    res = np.empty((n_t, p))
    meas = np.empty((n_t, p), dtype=bool)
    speed = np.empty((n_t, 2))
    pre = np.empty(n_t)
    resist = np.empty((n_t, 2))
    u_used = np.empty((n_t, 2))
    t0 = _time.perf_counter()
    for k in range(n_t):
        s = est.step(data.time[start + k], y_all[k], data.torque[start + k], tensions=False)
        post[k], out_s[k], res[k], meas[k] = s.state, s.tension_std, s.residual, s.measured
        speed[k], pre[k], resist[k] = s.speed, s.pretension, s.resistance
        u_used[k] = est._u_prev
        if bar is not None and k % 500 == 0:
            bar.update(min(500, n_t - k))
    out_t = bulk_tension(design.system, post, u_used, rows=est._rows)
    run_s = _time.perf_counter() - t0
    return EstimateResult(design=design, time=data.time[start:stop].copy(), tension=out_t,
                          tension_std=out_s, residual=res, measured=meas, speed=speed,
                          pretension=pre, resistance=resist, sensor_fault=est.flagged.copy(),
                          fault_time=est.fault_time.copy(), run_s=run_s, state=post)
