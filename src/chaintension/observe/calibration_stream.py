"""The calibrated estimator over a stream: block by block, causal (the live service's).

:meth:`.calibration.Calibration.apply` corrects a whole record. Three of its steps read
the whole record, which a live stream does not have:

- the pocket phase is referred to the record's own torque ripple (:func:`.phase.pocket_phase`);
- the band is read at the record's operating point, the mean of its steady samples
  (:meth:`~.calibration.Calibration.operating_step`), and widened by the held-out-sensor
  check's ratio over the record (:meth:`~.calibration.Calibration.check_ratio`);
- the interpolation base's band at a missing reading uses the spread of the record's gaps.

:class:`CalibratedStream` takes each of them over the samples seen so far instead: the
phase's reference from :class:`.phase.StreamPhase`; the operating point, the check
ratio and the gaps' spread (:class:`.baseline.GapSpread`) from sums carried over the
blocks, so that the band of a block is read at the end of the block. Everything else is
the batch's own code on the block with the samples in front of it that it needs (the
features' lagged differences, the held-out residuals' moving means, the sprocket angle),
and the sensor check carries the sensors it flagged (``already`` of
:func:`.sensor_check.flag_sensors`). So:

- blocks of any size give the same numbers as one block of the whole stream (tested to
  1e-9);
- without the phase features the stream is the batch (tested): the same tension at
  every sample, the sensor check's flag at the same sample, the last block's band;
- with them, the phase is not known until its reference holds
  :data:`PHASE_SETTLE_PERIODS` pocket periods of samples at half the nominal speed or
  more (0.7 s on the paper conveyor, known 1.2 s into its 1 s ramp): the phase features
  are 0 there and the band the base's, as at a missing reading. After it the
  tension differs from the batch's by the references' difference (measured on the paper
  conveyor: ``benchmarks/calibrated_stream.py``).

The base is the calibration's (``settings.base``): the interpolation baseline, or an
:class:`.estimator.Estimator` of the base observer carried from block to block, its
readings of a flagged sensor taken as missing from the flag on, as in the batch.
"""

from __future__ import annotations

import dataclasses
import time as _time

import numpy as np

from ..errors import DataError
from ..io.layout import SensorLayout
from ..io.sensor_table import SensorData
from ..model.chain import ChainModel
from .baseline import BaselineResult, GapSpread, interpolate_estimate
from .calibration import Calibration
from .calibration_band import operating_point_band
from .calibration_check import bias_sensitivity, complete_samples, sensor_residuals
from .calibration_features import (
    FEATURE_LAGS,
    calibration_features,
    held_out_weights,
    phase_spec,
    sensor_columns,
    sensor_positions,
    sensor_profile,
)
from .design import design_observer
from .estimator import Estimator, run_rows
from .phase import StreamPhase
from .resolution import FullResolution
from .sensor_check import (
    FLAG_SIGMA,
    FLAG_WINDOW,
    LONG_WINDOW,
    flag_sensors,
    judged_samples,
    moving_mean,
    window_samples,
)

__all__ = ["PHASE_SETTLE_PERIODS", "CalibratedStream"]

#: The stream's pocket phase is taken as known once its reference holds this many pocket
#: periods of samples at half the nominal speed or more (:class:`.phase.StreamPhase`);
#: before, the phase features are 0 and the sensor check does not judge (its held-out
#: maps were fitted with the phase).
PHASE_SETTLE_PERIODS = 2


def _joined(a: SensorData | None, b: SensorData) -> SensorData:
    """``a`` then ``b`` (``b`` alone without ``a``)."""
    if a is None:
        return b
    angle = None
    if a.angle is not None or b.angle is not None:
        angle = np.vstack([a.angle if a.angle is not None else np.full((a.time.size, 2), np.nan),
                           b.angle if b.angle is not None else np.full((b.time.size, 2), np.nan)])
    return dataclasses.replace(
        b, time=np.concatenate([a.time, b.time]), tension=np.vstack([a.tension, b.tension]),
        speed=np.vstack([a.speed, b.speed]), torque=np.vstack([a.torque, b.torque]),
        angle=angle)


class CalibratedStream:
    """A :class:`~.calibration.Calibration` applied to a stream, block by block (see the
    module docstring).

    Parameters
    ----------
    calibration : Calibration
    model : ChainModel
        The model the calibration's base estimates (its I0).
    layout : SensorLayout
        The stream's sensors (:func:`chaintension.observe.record_layout`).
    design : ObserverDesign, optional
        The base observer's design (an observer base); designed here when not given.

    Raises
    ------
    DataError
        If the calibration was not fitted for this conveyor, model or layout
        (:meth:`~.calibration.Calibration.check`).
    """

    def __init__(self, calibration: Calibration, model: ChainModel, layout: SensorLayout,
                 *, design=None) -> None:
        calibration.check(model, layout)
        self.calibration = cal = calibration
        self.model = model
        self.layout = layout
        st = cal.settings
        q = len(cal.points)
        self._profile = sensor_profile(model, cal.points)
        self._phase = phase_spec(model, st)
        self._idx = sensor_columns(model, cal.points)
        k = (1 + len(FEATURE_LAGS)) * q
        self._fill = cal.feature_mean[k:k + 4]
        self._lift = FullResolution.of(model) if cal.base_points is not None else None
        self._estimator = None
        if st.base != "interpolate":
            design = design or design_observer(model, layout, method=st.base,
                                               modes=st.base_modes)
            self._estimator = Estimator(design)
        rate = float(cal.rate)
        # the samples in front of a block its rows need: the longest feature lag
        self._lag = max(max(1, int(round(lag * rate))) for lag in FEATURE_LAGS)
        self._check = st.check and cal.check_weights is not None
        self._scales = []
        if self._check and cal.check_mean_rms is not None:
            self._scales.append((window_samples(FLAG_WINDOW, rate),
                                 np.maximum(cal.check_mean_rms, 1e-9)))
            if cal.check_long_rms is not None:
                self._scales.append((window_samples(LONG_WINDOW, rate),
                                     np.maximum(cal.check_long_rms, 1e-9)))
        self._held_out = held_out_weights(*sensor_positions(model, cal.points))
        self._sens = bias_sensitivity(model, cal.points, cal.check_weights) \
            if self._scales else None
        phased = self._phase is not None and self._phase.harmonics > 0
        self._phase_est = self._phase_chk = None
        if phased:
            z = min(self._phase.pockets)
            settle = int(np.ceil(PHASE_SETTLE_PERIODS * rate * 2 * np.pi
                                 / (z * abs(self._phase.speed))))
            self._phase_est, self._phase_chk = (
                StreamPhase(self._phase.pockets, self._phase.speed, 0.0, settle)
                for _ in range(2))
        # carried from block to block
        self._gaps = GapSpread(q)
        self._seen = 0  # samples so far
        self._t_first: float | None = None
        self._raw: SensorData | None = None  # the last samples as read
        self._used: SensorData | None = None  # ... as the features read them
        self._psi_est = np.empty((0, 2))
        self._psi_chk = np.empty((0, 2))
        self._res = np.empty((0, q))  # the held-out residuals' last samples
        self.flagged = np.zeros(q, bool)
        self.fault_time = np.full(q, -1.0)
        self._res2 = np.zeros(q)  # sum of squared residuals over complete samples
        self._n_complete = 0
        # the operating point's sums: [steady & complete, complete, all] rows of phi
        self._op = np.zeros((3, 4))
        self._op_n = np.zeros(3)

    # ------------------------------------------------------------------ the checks
    def _residuals(self, block: SensorData) -> np.ndarray:
        """The held-out residuals of the block's samples, ``(T, q)`` N (NaN where the
        pocket phase is not known yet: not judged)."""
        cal = self.calibration
        zero = dataclasses.replace(block, speed=np.nan_to_num(block.speed),
                                   torque=np.nan_to_num(block.torque))
        psi = None
        if self._phase_chk is not None:
            self._psi_chk = np.vstack([self._psi_chk, self._phase_chk.advance(zero)])
            psi = self._psi_chk
        joined = _joined(self._raw, block)
        n = block.time.size
        res = sensor_residuals(self.model, joined, cal.points, cal.check_weights,
                               self._phase, psi=psi, start=joined.time.size - n,
                               weights=self._held_out)
        if psi is not None:
            res[np.isnan(psi[-n:]).any(axis=1)] = np.nan
        return res

    def _flags(self, block: SensorData, res: np.ndarray) -> np.ndarray:
        """The sensors the check flags in this block, at which row, ``(q,)`` int."""
        q = len(self.calibration.points)
        if not self._scales:
            return np.full(q, -1)
        n = block.time.size
        both = np.vstack([self._res, res])
        known = np.isfinite(both).all(axis=1).astype(float)  # the phase known there
        means = []
        for k, _ in self._scales:
            m = moving_mean(both, k)[-n:]
            m[moving_mean(known, k)[-n:] < 1.0 - 1e-12] = np.nan  # a whole window known
            m[np.isnan(np.asarray(block.tension, dtype=float))] = np.nan
            m[~judged_samples(block, self.model.config, k, offset=self._seen,
                              first_time=self._t_first)] = np.nan
            means.append(m)
        longest = max(k for k, _ in self._scales)
        self._res = both[-(longest - 1):] if longest > 1 else both[:0]
        return flag_sensors(np.array(means), np.array([s for _, s in self._scales]),
                            self._sens, threshold=FLAG_SIGMA, already=self.flagged)

    # ------------------------------------------------------------------ one block
    def step(self, block: SensorData) -> BaselineResult:
        """The corrected estimate of the next block of the stream.

        Parameters
        ----------
        block : SensorData
            The stream's next samples: its sensors, at its rate, after the samples of
            the previous block.

        Returns
        -------
        BaselineResult
            As :meth:`.calibration.Calibration.apply`'s, over the block: ``fault`` and
            ``fault_at`` say every sensor the check has flagged so far and when; ``attrs``
            the operating step, the check's ratio and the band's factor so far.

        Raises
        ------
        ValueError
            An empty block.
        DataError
            A block of other sensors than the calibration's.
        """
        cal, st = self.calibration, self.calibration.settings
        n = block.time.size
        if n == 0:
            raise ValueError("an empty block")
        if tuple(int(p) for p in block.points) != cal.points:
            raise DataError(f"a block measures contact points "
                            f"{[int(p) for p in block.points]}, the calibration's sensors "
                            f"are at {list(cal.points)}")
        t0 = _time.perf_counter()
        if self._t_first is None:
            self._t_first = float(block.time[0])
        flag_row = np.full(len(cal.points), -1)
        if self._check:
            res = self._residuals(block)
            flag_row = self._flags(block, res)
        for j in np.flatnonzero(flag_row >= 0):
            self.flagged[j] = True
            self.fault_time[j] = float(block.time[flag_row[j]])
        ten = np.array(block.tension, dtype=float)
        for j in np.flatnonzero(self.flagged):  # from the flag on: missing
            ten[max(flag_row[j], 0):, j] = np.nan
        used = dataclasses.replace(block, tension=ten)
        # complete as the batch counts it: a flagged sensor's samples are missing
        complete = complete_samples(used)
        if self._check:
            counted = complete & np.isfinite(res).all(axis=1)
            self._res2 += np.sum(res[counted] ** 2, axis=0)
            self._n_complete += int(counted.sum())
        base = interpolate_estimate(self.model, used, self.layout, gaps=self._gaps)
        state = None
        if self._estimator is not None:
            r = run_rows(self._estimator, used, 0, n)
            base = dataclasses.replace(base, tension=r.tension, tension_std=r.tension_std,
                                       run_s=base.run_s + r.run_s)
            state = r.state
        # the features: the batch's on the block behind the samples it needs
        y = ten if self._idx is None else np.where(np.isnan(ten), base.tension[:, self._idx],
                                                    ten)
        stq = np.hstack([block.speed, block.torque]).astype(float)
        stq = np.where(np.isnan(stq), self._fill, stq)
        filled = dataclasses.replace(block, tension=y, speed=stq[:, :2], torque=stq[:, 2:])
        psi = None
        if self._phase_est is not None:
            self._psi_est = np.vstack([self._psi_est, self._phase_est.advance(filled)])
            psi = self._psi_est
        joined = _joined(self._used, filled)
        phi = calibration_features(joined, self._profile, fill_speed_torque=self._fill,
                                   phase=self._phase, psi=psi, start=joined.time.size - n)
        if cal.state_basis is not None:
            phi = np.hstack([phi, cal.state_basis.features(state)])
        out_model, base_t, base_std = self.model, base.tension, base.tension_std
        if self._lift is not None:
            out_model = self._lift.full
            base_t, base_std = self._lift.tension(base_t), self._lift.std(base_std)
        tension = base_t + phi @ cal.weights
        # the band: at the operating point and with the check's ratio so far
        q = len(cal.points)
        summ = np.column_stack([phi[:, :q].mean(axis=1), phi[:, 8 * q:8 * q + 2].mean(axis=1),
                                phi[:, 8 * q + 2:8 * q + 4].sum(axis=1)])
        steady = complete & (block.time >= float(self.model.config.drive.ramp_time)) \
            if self.model.config is not None else complete
        for i, rows in enumerate((steady, complete, np.ones(n, bool))):
            self._op[i, 1:] += summ[rows].sum(axis=0)
            self._op_n[i] += rows.sum()
        ratio = None
        if self._check and self._n_complete:
            rec = self._res2 / self._n_complete
            ratio = float(np.sqrt(np.sum(rec) / max(np.sum(cal.check_rms**2), 1e-30)))
        factor = 1.0 if ratio is None else max(1.0, ratio)
        sigma, step = cal.sigma, None
        if st.band == "operating-point" and cal.step_map is not None:
            i = next(i for i in range(3) if self._op_n[i] > 0)
            summary = np.concatenate([[1.0], self._op[i, 1:] / self._op_n[i]])
            step = summary @ cal.step_map
            sigma = operating_point_band(cal.run_sigma, cal.run_step, step)
        std = np.broadcast_to(factor * sigma, tension.shape).copy()
        missing = ~complete
        if psi is not None:  # before the phase is known: the base's band, as a gap's
            missing |= np.isnan(psi[-n:]).any(axis=1)
        if missing.any():
            std[missing] = np.maximum(std[missing], base_std[missing])
        # what the next block needs in front of it
        keep = self._lag
        self._raw = _joined(self._raw, block).rows(-keep)
        self._used = _joined(self._used, filled).rows(-keep)
        self._psi_est = self._psi_est[-keep:]
        self._psi_chk = self._psi_chk[-keep:]
        self._seen += n
        attrs = {"calibration_plant": st.plant, "calibration_band": st.band,
                 "calibration_band_factor": float(factor), "calibration_stream": 1}
        if ratio is not None:
            attrs["calibration_check_ratio"] = ratio
        if step is not None:
            attrs["calibration_operating_step"] = ", ".join(
                f"{v} {u:+.3f}" for v, u in zip(st.vary, step, strict=True))
        attrs["calibration_flagged"] = ", ".join(
            f"{cal.points[j]}@{self.fault_time[j]:.3f}s"
            for j in np.flatnonzero(self.flagged)) or "none"
        fault = np.zeros(base.measured.shape[1], bool)  # the channels: tensions, speeds
        fault_at = np.full(fault.size, -1.0)
        fault[:q], fault_at[:q] = self.flagged, self.fault_time
        return dataclasses.replace(
            base, name="calibrated", model=out_model, tension=tension, tension_std=std,
            fault=fault, fault_at=fault_at,
            run_s=base.run_s + _time.perf_counter() - t0, attrs=attrs,
            description="estimated link tension (a stream's calibrated estimate: "
                        f"interpolation plus a correction fitted on virtual {st.plant} runs)")
