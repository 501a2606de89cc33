"""Judging estimates against truth: RMS error per contact point, overall and relative.

``RMS_j = sqrt(mean_t (T_hat_j - T_j)**2)`` over a time window (MODEL.md section 8; the
paper's steady window is 1 s to 4.1 s), with the truth taken at the estimate's contact
points (full-model numbering) and interpolated to its times.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import xarray as xr

from ..errors import DataError

__all__ = ["ErrorSummary", "rms_error", "STEADY_WINDOW"]

#: The paper's steady window, s.
STEADY_WINDOW = (1.0, 4.1)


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
    """

    contact_point: np.ndarray
    rms: np.ndarray
    rms_overall: float
    max_rms: float
    max_error: float
    mean_tension: float
    coverage_2sigma: float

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
        return {"rms_N": self.rms_overall, "rms_relative": self.rms_relative,
                "max_rms_N": self.max_rms, "max_rms_relative": self.max_rms_relative,
                "max_rms_point": int(self.contact_point[int(np.argmax(self.rms))]),
                "max_error_N": self.max_error, "mean_tension_N": self.mean_tension,
                "coverage_2sigma": self.coverage_2sigma}


def rms_error(estimate: xr.Dataset, truth: xr.Dataset, *,
              window: tuple[float, float] = STEADY_WINDOW) -> ErrorSummary:
    """RMS error of an estimate against a truth simulation over ``window`` (s).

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
    act = truth["tension"].sel(contact_point=pts).interp(time=t[sel]).values
    if np.isnan(act).any():
        raise DataError("the truth does not cover the estimate's time window")
    est = estimate["tension"].values[sel]
    err = est - act
    rms = np.sqrt((err**2).mean(axis=0))
    cover = float("nan")
    if "tension_std" in estimate:
        cover = float((np.abs(err) <= 2 * estimate["tension_std"].values[sel]).mean())
    return ErrorSummary(contact_point=pts, rms=rms, rms_overall=float(np.sqrt((err**2).mean())),
                        max_rms=float(rms.max()), max_error=float(np.abs(err).max()),
                        mean_tension=float(act.mean()), coverage_2sigma=cover)
