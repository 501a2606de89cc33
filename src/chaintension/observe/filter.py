"""The observer's step as pure functions: ``update`` with a sample, ``predict`` to the next.

The state of a running estimate is a :class:`FilterState` (prior mean and, for the
time-varying Kalman filter, prior covariance), passed through the functions and returned
anew. Measurements may be missing: ``mask`` selects the rows that are used.

- Steady-state observers (``kalman``, ``luenberger``) keep their designed gain. With rows
  missing they use the gain for that subset computed from the steady prior covariance,
  ``K_S = P H_S^T (H_S P H_S^T + I)^{-1}`` (the covariance is frozen: exact for one missing
  sample; for long outages :class:`chaintension.observe.estimator.Estimator` passes the steady
  design without the missing sensors, :mod:`.availability`).
- The time-varying Kalman filter (``kalman-tv``) propagates its covariance: Joseph-form
  update, ``P = Phi P Phi^T + Q_d`` prediction (dense, ``O(N**3)`` per step).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .gains import Gain
from .system import ObserverSystem

__all__ = ["FilterState", "Update", "initial_state", "update", "predict",
           "innovation_variance"]


@dataclass(frozen=True, eq=False)
class FilterState:
    """A running estimate before the next sample.

    Attributes
    ----------
    x : ndarray, (N,)
        Prior mean, scaled state.
    P : ndarray, (N, N) or None
        Prior covariance (time-varying filter only; ``None`` for steady gains).
    """

    x: np.ndarray
    P: np.ndarray | None


@dataclass(frozen=True, eq=False)
class Update:
    """The result of :func:`update` at one sample.

    Attributes
    ----------
    x : ndarray, (N,)
        Posterior mean, scaled state.
    P : ndarray, (N, N) or None
        Posterior covariance when it changes from step to step (``None``: the gain's
        steady posterior holds).
    innovation : ndarray, (p,)
        ``y - H x_prior - y0`` in units of the sensor noise; 0 where not measured.
    innovation_var : ndarray, (p,)
        Its predicted variance (same units); 1 where not measured.
    """

    x: np.ndarray
    P: np.ndarray | None
    innovation: np.ndarray
    innovation_var: np.ndarray


def initial_state(system: ObserverSystem, gain: Gain, *, time_varying: bool) -> FilterState:
    """At rest with the nominal pretension and resistance; covariance the steady prior."""
    return FilterState(x=system.x0.copy(), P=gain.P_prior.copy() if time_varying else None)


def _subset_gain(p_prior: np.ndarray, h: np.ndarray) -> np.ndarray:
    ph = p_prior @ h.T
    s = h @ ph + np.eye(h.shape[0])
    return np.linalg.solve(s, ph.T).T


def update(system: ObserverSystem, gain: Gain, state: FilterState, y: np.ndarray,
           mask: np.ndarray, *, u: np.ndarray | None = None,
           cache: dict | None = None) -> Update:
    """Correct the prior with the measured rows of ``y``.

    Parameters
    ----------
    system : ObserverSystem
    gain : Gain
    state : FilterState
    y : ndarray, (p,)
        Measurements in units of their noise (``y_raw / y_sigma``); rows outside ``mask``
        are ignored (may be NaN).
    mask : ndarray of bool, (p,)
    u : ndarray, (2,), optional
        Drive torques at this sample (N m per strand), for models with feedthrough.
    cache : dict, optional
        Memo of subset gains by mask, for steady gains.
    """
    h = system.H
    pred = h @ state.x + system.y_offset
    if u is not None:
        pred = pred + system.Du @ u
    nu = np.zeros(h.shape[0])
    nu[mask] = y[mask] - pred[mask]
    if state.P is not None:  # time-varying Kalman filter
        hs = h[mask]
        ph = state.P @ hs.T
        s = hs @ ph + np.eye(hs.shape[0])
        k = np.linalg.solve(s, ph.T).T if hs.shape[0] else np.zeros((h.shape[1], 0))
        # Joseph form (I - K H) P (I - K H)^T + K K^T, expanded to O(N^2 p) operations
        kph = k @ ph.T
        p_post = state.P - kph - kph.T + k @ s @ k.T
        var = np.ones(h.shape[0])
        var[mask] = np.diag(s)
        return Update(x=state.x + k @ nu[mask], P=(p_post + p_post.T) / 2, innovation=nu,
                      innovation_var=var)
    if mask.all():
        x = state.x + gain.K @ nu
        return Update(x=x, P=None, innovation=nu, innovation_var=_steady_var(gain, h, cache))
    key = mask.tobytes()
    if cache is not None and key in cache:
        k = cache[key]
    else:
        k = _subset_gain(gain.P_prior, h[mask]) if gain.method == "kalman" else gain.K[:, mask]
        if cache is not None:
            cache[key] = k
    var = np.where(mask, _steady_var(gain, h, cache), 1.0)
    return Update(x=state.x + k @ nu[mask], P=None, innovation=nu, innovation_var=var)


def innovation_variance(h: np.ndarray, p_prior: np.ndarray) -> np.ndarray:
    """Predicted variance of each innovation from a prior covariance, ``diag(H P H^T) + 1``
    (scaled units: unit measurement noise), shape (p,)."""
    return np.einsum("ij,jk,ik->i", h, p_prior, h) + 1.0


def _steady_var(gain: Gain, h: np.ndarray, cache: dict | None) -> np.ndarray:
    if cache is not None and "var" in cache:
        return cache["var"]
    var = innovation_variance(h, gain.P_prior)
    if cache is not None:
        cache["var"] = var
    return var


def predict(system: ObserverSystem, upd: Update, torque: np.ndarray, *,
            steps: int = 1) -> FilterState:
    """Propagate a posterior ``steps`` sample intervals with the torques held (ZOH).

    Parameters
    ----------
    torque : ndarray, (2,)
        Drive torques per strand, N m.
    """
    x = upd.x
    p = upd.P
    for _ in range(steps):
        x = system.Phi @ x + system.Gamma @ torque
        if p is not None:
            p = system.Phi @ p @ system.Phi.T + system.Qd
    return FilterState(x=x, P=None if p is None else (p + p.T) / 2)
