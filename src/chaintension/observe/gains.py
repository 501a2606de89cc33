"""Observer gains: steady-state Kalman (Riccati) and Luenberger (pole placement).

Both are written in the *filter* form used by :mod:`chaintension.observe.filter`:

.. math::

    \\hat x_{k|k} = \\hat x_{k|k-1} + K (y_k - H \\hat x_{k|k-1} - y_0), \\qquad
    \\hat x_{k+1|k} = \\Phi \\hat x_{k|k} + \\Gamma \\tau_k,

so that the error of the prediction evolves by ``Phi (I - K H)``.

Kalman: with process noise ``Q_d`` and (scaled, unit) measurement noise ``R = I`` the
prior covariance solves the discrete algebraic Riccati equation

.. math::

    P = \\Phi P \\Phi^T - \\Phi P H^T (H P H^T + R)^{-1} H P \\Phi^T + Q_d,

and ``K = P H^T (H P H^T + R)^{-1}`` (scipy's ``solve_discrete_are`` on the scaled system).

Luenberger: ``L`` with ``eig(Phi - L H)`` at the requested poles (scipy's ``place_poles``,
Kautz-Nichols-Van Dooren / Tits-Yang), ``K = Phi^{-1} L``. Its error covariance under the
same noise model (a discrete Lyapunov equation) gives the reported 1-sigma.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from scipy.signal import place_poles

from ..errors import ChaintensionError
from .system import ObserverSystem

__all__ = ["Gain", "ObserverError", "design_kalman", "design_luenberger",
           "default_observer_poles", "LUENBERGER_MAX_CONDITION"]

#: Largest eigenvector condition number accepted from pole placement.
LUENBERGER_MAX_CONDITION = 1e8


class ObserverError(ChaintensionError, ValueError):
    """An observer cannot be designed as asked (unobservable, ill-conditioned)."""


@dataclass(frozen=True, eq=False)
class Gain:
    """A designed observer gain.

    Attributes
    ----------
    method : str
    K : ndarray, (N, p)
        Update gain in scaled units.
    P_prior, P_post : ndarray, (N, N)
        Steady prior and posterior error covariance (scaled state).
    poles : ndarray of complex, (N,)
        Eigenvalues of the prediction-error dynamics ``Phi (I - K H)``.
    design_s : float
        Wall time of the design, s.
    """

    method: str
    K: np.ndarray
    P_prior: np.ndarray
    P_post: np.ndarray
    poles: np.ndarray
    design_s: float

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(self.poles)))


def _posterior(system: ObserverSystem, k: np.ndarray, p_prior: np.ndarray) -> np.ndarray:
    ikh = np.eye(system.n_states) - k @ system.H
    p = ikh @ p_prior @ ikh.T + k @ k.T  # Joseph form, R = I in scaled units
    return (p + p.T) / 2


def design_kalman(system: ObserverSystem, outputs: np.ndarray | None = None) -> Gain:
    """Steady-state discrete Kalman gain from the Riccati equation (scaled coordinates).

    Parameters
    ----------
    system : ObserverSystem
    outputs : ndarray of bool, (p,), optional
        Design for these outputs only (the others absent: a dead or dropped sensor); the
        gain's columns for the others are zero. Default: all.

    Raises
    ------
    ObserverError
        If the Riccati equation has no stabilising solution (the sensors do not make the
        model detectable).
    """
    t0 = time.perf_counter()
    keep = np.ones(system.n_outputs, bool) if outputs is None else np.asarray(outputs, bool)
    phi, h, qd = system.Phi, system.H[keep], system.Qd
    r = np.eye(h.shape[0])
    which = "" if keep.all() else (" without " + ", ".join(
        n for n, k in zip(system.names, keep, strict=True) if not k))
    try:
        p = sla.solve_discrete_are(phi.T, h.T, qd, r)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ObserverError(
            f"kalman{which}: the Riccati equation has no stabilising solution ({exc}); the "
            "sensor layout does not make the model detectable: add tension sensors "
            "(see `chaintension observability`)") from None
    p = (p + p.T) / 2
    s = h @ p @ h.T + r
    k = np.zeros((system.n_states, system.n_outputs))
    k[:, keep] = sla.solve(s, h @ p, assume_a="pos").T
    poles = np.linalg.eigvals(phi - phi @ k @ system.H)
    if np.max(np.abs(poles)) >= 1:
        raise ObserverError(f"kalman{which}: the steady-state filter is not stable (spectral "
                            f"radius {np.max(np.abs(poles)):.6f}); the layout is not "
                            "detectable")
    return Gain(method="kalman", K=k, P_prior=p, P_post=_posterior(system, k, p), poles=poles,
                design_s=time.perf_counter() - t0)


def default_observer_poles(system: ObserverSystem, *, contraction: float = 0.9) -> np.ndarray:
    """The plant's discrete poles pulled toward the origin by ``contraction``.

    Repeated poles (the marginal modes at 1, near-degenerate pairs) are spread slightly so
    that pole placement from few outputs is possible at all.
    """
    z = np.linalg.eigvals(system.Phi) * contraction
    order = np.argsort(np.abs(z))
    z = z[order]
    out = z.copy()
    for j in range(1, out.size):
        close = np.abs(out[:j] - out[j]) < 1e-6
        if close.any():
            out[j] = out[j] * (1 - 1e-4 * (1 + close.sum()))
    return out


def design_luenberger(system: ObserverSystem, poles: np.ndarray | None = None) -> Gain:
    """Luenberger gain by pole placement: ``eig(Phi - L H) = poles``.

    Parameters
    ----------
    system : ObserverSystem
    poles : ndarray of complex, (N,), optional
        Requested discrete poles of the prediction error (conjugate pairs complete);
        default :func:`default_observer_poles`.

    Raises
    ------
    ObserverError
        When placement is ill-conditioned: the placed poles miss the requested ones, the
        closed loop's eigenvectors are nearly dependent (condition above
        :data:`LUENBERGER_MAX_CONDITION`, so the poles are not robust and the gain is huge),
        or the closed loop is unstable. The message says which and suggests the Kalman
        observer or a lumped model.
    """
    t0 = time.perf_counter()
    phi, h = system.Phi, system.H
    n, p = system.n_states, system.n_outputs
    poles = default_observer_poles(system) if poles is None else np.asarray(poles, complex)
    if poles.shape != (n,):
        raise ObserverError(f"luenberger: expected {n} poles, got {poles.shape}")
    if np.any(np.abs(poles) >= 1):
        raise ObserverError("luenberger: requested poles must lie inside the unit circle")
    why = (f"pole placement of {n} poles from {p} outputs")
    try:
        with warnings.catch_warnings():
            # YT's convergence warning is about its robustness objective, not the poles:
            # the result is judged below by the poles it reaches and its conditioning
            warnings.simplefilter("ignore", UserWarning)
            res = place_poles(phi.T, h.T, poles, method="YT", maxiter=1)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise ObserverError(f"luenberger: {why} failed: {exc}. Use the kalman observer, or a "
                            "lumped model (--I0) with fewer states") from None
    ell = res.gain_matrix.T
    closed = phi - ell @ h
    vals, vecs = np.linalg.eig(closed)
    cond = float(np.linalg.cond(vecs))
    req = np.sort_complex(poles)
    got = np.sort_complex(vals)
    miss = float(np.max(np.abs(req - got)))
    if not np.isfinite(cond) or cond > LUENBERGER_MAX_CONDITION:
        raise ObserverError(
            f"luenberger: {why} is ill-conditioned: the closed loop's eigenvector matrix has "
            f"condition {cond:.2e} (> {LUENBERGER_MAX_CONDITION:.0e}), so the placed poles are "
            f"not robust and the gain (norm {np.linalg.norm(ell):.2e}) amplifies noise. Use "
            "the kalman observer, or a lumped model (--I0) with fewer states")
    if miss > 1e-6 or np.max(np.abs(vals)) >= 1:
        raise ObserverError(
            f"luenberger: {why} missed the requested poles by {miss:.2e}; the layout may not "
            "make the model observable. Use the kalman observer or more sensors")
    k = np.linalg.solve(phi, ell)
    # error covariance of this gain under the model's noise: discrete Lyapunov equation
    a_err = phi - phi @ k @ h
    q_err = system.Qd + (phi @ k) @ (phi @ k).T
    p_prior = sla.solve_discrete_lyapunov(a_err, q_err)
    p_prior = (p_prior + p_prior.T) / 2
    return Gain(method="luenberger", K=k, P_prior=p_prior,
                P_post=_posterior(system, k, p_prior), poles=vals,
                design_s=time.perf_counter() - t0)
