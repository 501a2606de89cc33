"""The calibrated estimate's band at the record's operating point (``band = "operating-point"``).

The in-sample band of a calibration (:mod:`.calibration`, step 4) pools the residuals of
all its virtual runs: at a contact point whose error grows with the load (the sprockets'
points with less coal), a record at the configured operating point is covered too widely
and one at the design's edge too narrowly. This band is instead **each virtual run's own
in-sample band** (half the 95.45 % quantile of its residual under the map fitted on all
runs, ``(k, n)``), read at the record's operating point:

1. Each virtual run's step from the configuration along each varied quantity, in design
   units (:func:`design_steps`: ``(f - 1) / spread``, +-1 at the design's runs).
2. The record's step is estimated from what it measures (:func:`operating_summary`: the
   mean over the steady samples of the sensors' mean deviation from the configured
   profile, the encoders' mean speed and the summed drive torque, and a constant), by the
   least-squares map from the runs' summaries to their steps (:func:`fit_step_map`; on the
   multibody plant's paper conveyor it recovers the truths' steps to 0.01 of a design
   unit, e.g. -1.19 for 30 % less coal with the 0.25 spread; on the runs themselves
   within 0.02 on the multibody paper, 9-pocket and 15.2 m conveyors, but up to 0.65 on
   the 6-pocket one, where it confuses coal with pretension: there a record off the
   configuration gets the band of the wrong direction, which this benchmark does not
   test).
3. The band (:func:`operating_point_band`) is the configured run's band widened along
   each quantity toward the band of the design run on the record's side by the record's
   step, ``sigma = s_0 + sum_j |u_j| max(s_{j, sign u_j} - s_0, 0)`` (linear, extrapolated
   past the design). Only widening: where the run on the record's side has the narrower
   band the quantity adds nothing, so that quantities moved at once do not cancel (with
   the signed increments, measured on the multibody plant's truth with 30 % less coal,
   point 73 came out at 89.2 % against 91.3 % with only the widening ones; the signed
   form is the interpolation of the runs' bands, the widening one an upper envelope).

What it gave is in :mod:`.calibration`'s docstring (step 4).
"""

from __future__ import annotations

import numpy as np

from ..errors import DataError
from .calibration_fit import half_quantile

__all__ = ["design_steps", "fit_operating_band", "fit_step_map", "operating_point_band",
           "operating_summary"]


def operating_summary(phi: np.ndarray, q: int) -> np.ndarray:
    """What a record's operating point is read from (pure), ``(4,)``.

    Parameters
    ----------
    phi : ndarray, (T, f)
        Features of :func:`.calibration.calibration_features` over the steady samples
        (deviations in the first ``q`` columns, the two speeds and the two torques at
        ``8 q .. 8 q + 3``).
    q : int
        The number of tension sensors.

    Returns
    -------
    ndarray, (4,)
        ``[1, mean deviation (N), mean speed (rad/s), summed torque (N m)]``, means over
        the samples.
    """
    m = np.asarray(phi, dtype=float).mean(axis=0)
    return np.array([1.0, m[:q].mean(), m[8 * q:8 * q + 2].mean(), m[8 * q + 2:8 * q + 4].sum()])


def design_steps(names, vary: tuple[str, ...], spread: float) -> np.ndarray:
    """Each virtual run's step along each varied quantity in design units (pure),
    ``(k, len(vary))``: ``(f - 1) / spread`` for a run named ``"<quantity> x<f>"``
    (:func:`.calibration_runs.calibration_configs`), 0 for ``"configured"``.

    Raises
    ------
    DataError
        A run name that is neither.
    """
    out = np.zeros((len(names), len(vary)))
    for i, name in enumerate(names):
        if name == "configured":
            continue
        what, _, factor = name.partition(" x")
        if what not in vary or not factor:
            raise DataError(f"calibration run {name!r}: expected 'configured' or "
                            f"'<one of {', '.join(vary)}> x<factor>'")
        out[i, vary.index(what)] = (float(factor) - 1.0) / spread
    return out


def fit_step_map(summaries: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """The least-squares map from the runs' :func:`operating_summary` ``(k, 4)`` to their
    steps ``(k, m)``: ``(4, m)``, columns scaled to unit spread first (newtons and radians
    per second weigh alike); with fewer runs than columns, the least-norm one."""
    s = np.asarray(summaries, dtype=float)
    scale = np.abs(s).max(axis=0)
    scale[scale == 0] = 1.0
    b, *_ = np.linalg.lstsq(s / scale, steps, rcond=None)
    return b / scale[:, None]


def operating_point_band(run_sigma: np.ndarray, run_step: np.ndarray,
                         step: np.ndarray) -> np.ndarray:
    """The band at an operating point from the runs' own bands (pure).

    Parameters
    ----------
    run_sigma : ndarray, (k, n), N
        Each run's in-sample band.
    run_step : ndarray, (k, m)
        Each run's step (:func:`design_steps`); the run with no step is the configured one.
    step : ndarray, (m,)
        The record's step.

    Returns
    -------
    ndarray, (n,), N
        ``s_0 + sum_j |u_j| / |t_j| max(s_{j, sign u_j} - s_0, 0)`` with ``s_0`` the
        configured run's band and ``s_{j, +-}`` the band of the run with the largest
        (smallest) step ``t_j`` along ``j``; a quantity without a run on the record's side
        adds nothing.

    Raises
    ------
    DataError
        Without a run of no step.
    """
    run_step = np.asarray(run_step, dtype=float)
    zero = np.flatnonzero(~run_step.any(axis=1))
    if zero.size == 0:
        raise DataError("the operating-point band needs the configured run (no step)")
    s0 = run_sigma[zero[0]]
    out = s0.copy()
    for j, u in enumerate(np.asarray(step, dtype=float)):
        col = run_step[:, j]
        side = np.flatnonzero(col > 0) if u > 0 else np.flatnonzero(col < 0)
        if side.size == 0 or u == 0:
            continue
        i = side[np.argmax(np.abs(col[side]))]
        out += abs(u) / abs(col[i]) * np.maximum(run_sigma[i] - s0, 0.0)
    return out


def fit_operating_band(runs, feats: list[np.ndarray], targets: list[np.ndarray],
                       w: np.ndarray, settings, ramp: float, q: int):
    """The operating-point band's parts from the virtual runs: their own in-sample bands
    ``(k, n)`` N under the map ``w`` ``(f, n)``, their steps ``(k, m)`` and the map from a
    record's operating summary to its step ``(4, m)``.

    ``runs`` are :func:`.calibration_runs.virtual_runs`' ``(name, truth, data)``,
    ``feats`` and ``targets`` each run's features ``(S_k, f)`` and corrections
    ``(S_k, n)``, ``settings`` the :class:`.calibration_runs.CalibrationSettings`, ``ramp``
    the drive ramp (s: the summary is taken after it), ``q`` the tension sensors. All
    ``None`` for runs not named as :func:`.calibration_runs.calibration_configs` names
    them, unless ``settings.band`` is ``"operating-point"``, which then raises
    :class:`DataError`."""
    try:
        steps = design_steps([n for n, _, _ in runs], settings.vary, settings.spread)
        if not (~steps.any(axis=1)).any():
            raise DataError("the operating-point band needs the configured run among the "
                            "calibration runs")
    except DataError:
        if settings.band == "operating-point":
            raise
        return None, None, None
    summaries = []
    for f, (_, _, data) in zip(feats, runs, strict=True):
        steady = data.time >= ramp
        summaries.append(operating_summary(f[steady] if steady.any() else f, q))
    run_sigma = np.array([half_quantile([t - f @ w]) for f, t in
                          zip(feats, targets, strict=True)])
    return run_sigma, steps, fit_step_map(np.array(summaries), steps)
