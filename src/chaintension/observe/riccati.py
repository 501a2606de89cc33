"""The filter Riccati equation by structure-preserving doubling, for design loops.

A sensor-placement search solves the steady Kalman filter's discrete algebraic Riccati
equation (DARE) hundreds of times on the same model with different measurement rows. For
the filter form

.. math::

    P = \\Phi P \\Phi^T - \\Phi P H^T (H P H^T + I)^{-1} H P \\Phi^T + Q_d

(unit measurement noise: the rows of ``H`` are in units of their noise, as in
:class:`chaintension.observe.system.ObserverSystem`), the structure-preserving doubling
algorithm (SDA) [1]_ [2]_ iterates, from ``A_0 = \\Phi^T``, ``G_0 = H^T H``, ``X_0 = Q_d``,

.. math::

    W_k = I + G_k X_k,\\quad
    A_{k+1} = A_k W_k^{-1} A_k,\\quad
    G_{k+1} = G_k + A_k W_k^{-1} G_k A_k^T,\\quad
    X_{k+1} = X_k + A_k^T X_k W_k^{-1} A_k,

and ``X_k -> P`` quadratically while ``A_k -> 0``: the error falls like ``rho**(2**k)``
with ``rho`` the spectral radius of the steady filter, so a filter with
``rho = 1 - 1e-6`` still converges in about 25 iterations. Each iteration is one LU
factorisation and a few matrix products (BLAS 3), which on the placement problems here
is 4.5 to 6 times faster than :func:`scipy.linalg.solve_discrete_are` (a QZ decomposition
of the ``2 N`` pencil) at the same accuracy (``tests/unit/test_placement.py`` checks that
the two agree; ``benchmarks/bench_placement.py`` times both). SciPy has no doubling
solver, hence this one; the one-off designs of :mod:`.gains` keep SciPy's.

References
----------
.. [1] E. K.-W. Chu, H.-Y. Fan, W.-W. Lin, C.-S. Wang, "Structure-preserving algorithms
   for periodic discrete-time algebraic Riccati equations", Int. J. Control 77(8),
   767-788, 2004.
.. [2] W.-W. Lin, S.-F. Xu, "Convergence analysis of structure-preserving doubling
   algorithms for Riccati-type matrix equations", SIAM J. Matrix Anal. Appl. 28(1),
   26-39, 2006.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from .gains import ObserverError

__all__ = ["solve_filter_dare"]


def solve_filter_dare(phi: np.ndarray, h: np.ndarray, qd: np.ndarray, *,
                      tol: float = 1e-11, max_iter: int = 64) -> np.ndarray:
    """Steady prior covariance of the Kalman filter by doubling (see the module docstring).

    Parameters
    ----------
    phi : ndarray, (N, N)
        State transition over one sample.
    h : ndarray, (p, N)
        Measurement rows in units of their noise (measurement covariance ``I``).
    qd : ndarray, (N, N)
        Discrete process-noise covariance, symmetric positive semidefinite.
    tol : float
        Relative change of ``X`` (1-norm) at which the iteration stops.
    max_iter : int

    Returns
    -------
    ndarray, (N, N)
        The stabilising solution ``P`` (symmetric).

    Raises
    ------
    ObserverError
        When the iteration does not converge: the measurements do not make the model
        detectable (no stabilising solution), or the shapes disagree.
    """
    phi = np.asarray(phi, float)
    h = np.asarray(h, float)
    qd = np.asarray(qd, float)
    n = phi.shape[0]
    if phi.shape != (n, n) or qd.shape != (n, n) or h.ndim != 2 or h.shape[1] != n:
        raise ObserverError(f"solve_filter_dare: Phi {phi.shape}, H {h.shape}, Qd {qd.shape}: "
                            f"expected (N, N), (p, N), (N, N)")
    a = phi.T.copy()
    g = h.T @ h
    x = (qd + qd.T) / 2
    eye = np.eye(n)
    for _ in range(max_iter):
        lu = sla.lu_factor(eye + g @ x, check_finite=False)
        wa = sla.lu_solve(lu, a, check_finite=False)
        wg = sla.lu_solve(lu, g, check_finite=False)
        x_new = x + a.T @ x @ wa
        g = g + a @ wg @ a.T
        a = a @ wa
        x_new = (x_new + x_new.T) / 2
        g = (g + g.T) / 2
        scale = np.abs(x_new).sum(axis=0).max()
        if not np.isfinite(scale):
            break
        change = np.abs(x_new - x).sum(axis=0).max() / max(scale, 1e-300)
        x = x_new
        # converged when X has stopped changing *and* the doubled transition (the steady
        # filter's error dynamics to the power 2**k) has died out: an undetectable mode with
        # no process noise leaves X bounded but A_k of order one
        if change < tol and np.abs(a).sum(axis=0).max() < 1e-6:
            return x
    raise ObserverError("the filter Riccati equation does not converge: the sensors do not "
                        "make the model detectable (add tension sensors)")
