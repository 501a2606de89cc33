"""Judging estimates against truth: RMS error per contact point, overall and relative.

``RMS_j = sqrt(mean_t (T_hat_j - T_j)**2)`` over a time window (MODEL.md section 8; the
paper's steady window is 1 s to 4.1 s), with the truth taken at the estimate's contact
points (full-model numbering) and interpolated to its times.

The truth is judged in its band: low-pass filtered at 20 Hz, zero-phase
(:mod:`chaintension.simulation.band`), the band an observer at the sensor rate can carry;
what the truth has above it (the multibody plants' meshing impacts) is reported apart, as
its peak envelope at each contact point (``ErrorSummary.above_band_peak``), with the
share of the raw truth's samples the estimate's 2-sigma band holds. ``band=None`` judges
against the raw truth.

Windows: :func:`run_windows` splits a record into the start-up (until the configured drive
ramp ends) and steady running (after it), from the configuration an estimate carries, so
that a conveyor with a long soft start is not judged inside it.

Whether the model adds information: :func:`compare_to_baseline` judges an estimate beside
the model-free baseline (:mod:`chaintension.observe.baseline`) on the same window: both
RMS, the skill ``1 - RMS / RMS_baseline`` (> 0: the model helps) and the contact points
where the baseline is better.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import xarray as xr

from ..config import config_from_toml
from ..errors import DataError
from ..io.sensor_table import SensorData
from ..model.chain import build_model
from ..observe.pipeline import estimate_from_data
from ..simulation.band import TRUTH_BAND, truth_in_band
from ..simulation.run import PAPER_STEADY_WINDOW, run_windows

__all__ = ["BaselineComparison", "ErrorSummary", "STEADY_WINDOW", "TRUTH_BAND",
           "baseline_estimate", "compare_to_baseline", "rms_error", "run_windows"]

#: The paper's steady window, s.
STEADY_WINDOW = PAPER_STEADY_WINDOW


@dataclass(frozen=True)
class ErrorSummary:
    """RMS estimation error over a window.

    Attributes
    ----------
    contact_point : ndarray of int, (m,)
    rms : ndarray, (m,), N
        RMS error at each contact point.
    rms_overall : float, N
        RMS over all points and times.
    max_rms : float, N
        Worst contact point's RMS.
    max_error : float, N
        Largest absolute error anywhere in the window.
    mean_tension : float, N
        Mean actual tension in the window.
    coverage_2sigma : float
        Fraction of errors within the estimate's +-2 sigma (nan without ``tension_std``).
    coverage_points : ndarray, (m,), optional
        The same fraction at each contact point (a band calibrated overall can still be
        too narrow at some points); ``None`` without ``tension_std``.
    band : float or None, Hz
        The truth's band the errors are judged in (``None``: the raw truth).
    above_band_peak : ndarray, (m,), N, optional
        The truth's content above ``band`` at each contact point: its largest absolute
        value in the window (``None`` when judged against the raw truth).
    coverage_raw : float
        Fraction of the *raw* truth's samples within the estimate's +-2 sigma: whether the
        band also holds what lies above ``band`` (nan without ``tension_std`` or
        ``band``).
    """

    contact_point: np.ndarray
    rms: np.ndarray
    rms_overall: float
    max_rms: float
    max_error: float
    mean_tension: float
    coverage_2sigma: float
    coverage_points: np.ndarray | None = None
    band: float | None = None
    above_band_peak: np.ndarray | None = None
    coverage_raw: float = float("nan")

    @property
    def max_rms_relative(self) -> float:
        return self.max_rms / self.mean_tension

    @property
    def rms_relative(self) -> float:
        return self.rms_overall / self.mean_tension

    def __repr__(self) -> str:
        d = self.as_dict()
        return (f"ErrorSummary({self.contact_point.size} contact points: RMS "
                f"{d['rms_N']:.1f} N ({100 * d['rms_relative']:.3f} %), worst point "
                f"{d['max_rms_point']} {d['max_rms_N']:.1f} N, max |error| "
                f"{d['max_error_N']:.1f} N, within 2 sigma {100 * d['coverage_2sigma']:.1f} %)")

    def as_dict(self) -> dict:
        d = {"rms_N": self.rms_overall, "rms_relative": self.rms_relative,
             "max_rms_N": self.max_rms, "max_rms_relative": self.max_rms_relative,
             "max_rms_point": int(self.contact_point[int(np.argmax(self.rms))]),
             "max_error_N": self.max_error, "mean_tension_N": self.mean_tension,
             "coverage_2sigma": self.coverage_2sigma}
        if self.coverage_points is not None:
            j = int(np.argmin(self.coverage_points))
            d["coverage_2sigma_min"] = float(self.coverage_points[j])
            d["coverage_2sigma_min_point"] = int(self.contact_point[j])
        d["truth_band_Hz"] = self.band
        if self.above_band_peak is not None:
            j = int(np.argmax(self.above_band_peak))
            d["above_band_peak_N"] = float(self.above_band_peak[j])
            d["above_band_peak_point"] = int(self.contact_point[j])
            d["coverage_2sigma_raw"] = self.coverage_raw
        return d


def rms_error(estimate: xr.Dataset, truth: xr.Dataset, *,
              window: tuple[float, float] = STEADY_WINDOW,
              band: float | None = TRUTH_BAND) -> ErrorSummary:
    """RMS error of an estimate against a truth simulation over ``window`` (s).

    Parameters
    ----------
    estimate, truth : xarray.Dataset
        An estimate and a simulation in the result layout.
    window : tuple of float, s
    band : float or None, Hz
        The truth is low-pass filtered at ``band``, zero-phase, before it is compared
        (:func:`chaintension.simulation.band.band_limited`; over the window and a margin of
        ``max(0.25 s, 5 / band)`` on either side, so a long record is not filtered whole);
        ``None``: against the raw truth.

    Raises
    ------
    DataError
        If the estimate's contact points are not in the truth, or the window holds no sample.
    """
    pts = estimate["contact_point"].values.astype(int)
    have = set(int(p) for p in truth["contact_point"].values)
    missing = [p for p in pts if p not in have]
    if missing:
        raise DataError(f"truth has no contact point {missing[0]}: is it the same conveyor?")
    t = estimate["time"].values
    sel = (t >= window[0]) & (t <= window[1])
    if not sel.any():
        raise DataError(f"no estimate sample in the window {window[0]:g}-{window[1]:g} s")
    margin = None if band is None else max(0.25, 5.0 / band)
    act, act_raw, band = truth_in_band(truth, pts, t[sel], band, margin=margin)
    if np.isnan(act).any():
        raise DataError("the truth does not cover the estimate's time window")
    est = estimate["tension"].values[sel]
    err = est - act
    rms = np.sqrt((err**2).mean(axis=0))
    cover, cover_pts, cover_raw = float("nan"), None, float("nan")
    if "tension_std" in estimate:
        two = 2 * estimate["tension_std"].values[sel]
        inside = np.abs(err) <= two
        cover, cover_pts = float(inside.mean()), inside.mean(axis=0)
        if band is not None:
            cover_raw = float((np.abs(est - act_raw) <= two).mean())
    peak = np.abs(act_raw - act).max(axis=0) if band is not None else None
    return ErrorSummary(contact_point=pts, rms=rms, rms_overall=float(np.sqrt((err**2).mean())),
                        max_rms=float(rms.max()), max_error=float(np.abs(err).max()),
                        mean_tension=float(act.mean()), coverage_2sigma=cover,
                        coverage_points=cover_pts, band=band, above_band_peak=peak,
                        coverage_raw=cover_raw)


def baseline_estimate(estimate: xr.Dataset, data: SensorData) -> xr.Dataset:
    """The interpolation baseline (:mod:`chaintension.observe.baseline`) of a record, at
    full link resolution, for the conveyor in an estimate's configuration.

    Raises
    ------
    DataError
        If the estimate carries no configuration.
    """
    text = estimate.attrs.get("config")
    if not text:
        raise DataError("the estimate carries no conveyor configuration: give the baseline "
                        "as an estimate file (estimate --observer interpolate)")
    cfg = config_from_toml(text, source="the estimate's config")
    # the record was checked (or its check overridden) when it was estimated: say, not refuse
    return estimate_from_data(build_model(cfg), data, sensors=cfg.sensors,
                              method="interpolate", reading_check="warn").to_xarray()


@dataclass(frozen=True)
class BaselineComparison:
    """An estimate judged beside the model-free baseline on the same window.

    Attributes
    ----------
    estimate, baseline : ErrorSummary
    baseline_wins : ndarray of int
        Contact points where the baseline's RMS is lower than the estimate's.
    """

    estimate: ErrorSummary
    baseline: ErrorSummary
    baseline_wins: np.ndarray

    @property
    def skill(self) -> float:
        """``1 - RMS / RMS_baseline``: > 0 where the model adds information, 1 at no error."""
        return 1.0 - self.estimate.rms_overall / self.baseline.rms_overall

    def as_dict(self) -> dict:
        return {"baseline_rms_N": self.baseline.rms_overall,
                "baseline_rms_relative": self.baseline.rms_relative,
                "baseline_max_rms_N": self.baseline.max_rms,
                "skill": self.skill, "baseline_wins": int(self.baseline_wins.size),
                "baseline_wins_points": [int(p) for p in self.baseline_wins]}


def compare_to_baseline(estimate: xr.Dataset, baseline: xr.Dataset, truth: xr.Dataset, *,
                        window: tuple[float, float] = STEADY_WINDOW,
                        band: float | None = TRUTH_BAND) -> BaselineComparison:
    """Judge ``estimate`` and ``baseline`` against ``truth`` on ``window`` (s), in the
    truth's ``band`` (Hz; see :func:`rms_error`).

    Raises
    ------
    DataError
        If the two estimates are not at the same contact points (or as :func:`rms_error`).
    """
    pe = estimate["contact_point"].values.astype(int)
    pb = baseline["contact_point"].values.astype(int)
    if not np.array_equal(pe, pb):
        raise DataError(f"the baseline has {pb.size} contact points, the estimate {pe.size}: "
                        "estimate both at full link resolution")
    e = rms_error(estimate, truth, window=window, band=band)
    b = rms_error(baseline, truth, window=window, band=band)
    return BaselineComparison(estimate=e, baseline=b, baseline_wins=pe[b.rms < e.rms])
