"""The tension and its 1 sigma at every contact point from an observer's states.

:class:`TensionStd` reads the 1 sigma off a state covariance; :func:`bulk_tension` turns
many posterior states into tensions at once (one BLAS product where the rows are dense).
The estimator (:mod:`.estimator`) uses both on its streaming and its vectorised paths.
"""

from __future__ import annotations

import numpy as np

__all__ = ["TensionStd", "bulk_tension", "tension_rows"]


class TensionStd:
    """1-sigma of the tension at every contact point from a state covariance.

    ``diag(R P R^T)`` for the tension rows ``R``: nodal rows have 3 non-zeros
    (``s_i, v_i, v_{i+1}``), so it costs ``O(9 n)``; modal rows are dense (BLAS).
    """

    def __init__(self, rows) -> None:
        rows = rows.tocsr()
        rows.sort_indices()
        counts = np.diff(rows.indptr)
        width = int(counts.max())
        self._dense = rows.toarray() if width > 8 else None
        self._idx = np.zeros((rows.shape[0], width), dtype=int)
        self._val = np.zeros((rows.shape[0], width))
        for i in range(rows.shape[0]):
            sl = slice(rows.indptr[i], rows.indptr[i + 1])
            self._idx[i, :counts[i]] = rows.indices[sl]
            self._val[i, :counts[i]] = rows.data[sl]

    def __call__(self, p: np.ndarray) -> np.ndarray:
        if self._dense is not None:
            var = np.einsum("ij,ij->i", self._dense @ p, self._dense)
        else:
            block = p[self._idx[:, :, None], self._idx[:, None, :]]
            var = np.einsum("ia,iab,ib->i", self._val, block, self._val)
        return np.sqrt(np.maximum(var, 0.0))


def tension_rows(s):
    """The tension rows, dense where they are (modal rows: BLAS instead of sparse)."""
    rows = s.tension_rows
    return rows.toarray() if rows.nnz > 0.1 * rows.shape[0] * rows.shape[1] else rows


def bulk_tension(s, post: np.ndarray, u: np.ndarray, rows=None) -> np.ndarray:
    """Tension at every contact point for many posteriors, ``(T, n_obs)`` N; ``rows`` as
    :func:`tension_rows` gives them (made here when not given).

    Dense rows (the modal observer of a whole face: thousands of points, a few hundred
    states): one BLAS product written straight into the result, with the torque
    feedthrough and the pretension offset as extra columns of the state, so the only large
    array touched is the result itself (a temporary per term doubled the time on face-300).
    """
    rows = tension_rows(s) if rows is None else rows
    n_t, n_obs = post.shape[0], rows.shape[0]
    pre = s.model.table.pretension
    if isinstance(rows, np.ndarray):
        n = post.shape[1]
        coef = np.empty((n + 3, n_obs))
        coef[:n] = rows.T
        coef[n:n + 2] = np.asarray(s.tension_u).T
        coef[n + 2] = pre
        tension = np.empty((n_t, n_obs))
        chunk = max(1, int(2**22 // max(n + 3, 1)))  # the augmented states: ~32 MB a chunk
        aug = np.empty((min(chunk, n_t), n + 3))
        for a in range(0, n_t, chunk):
            b = min(n_t, a + chunk)
            m = b - a
            aug[:m, :n] = post[a:b]
            aug[:m, n:n + 2] = u[a:b]
            aug[:m, n + 2] = 1.0
            np.matmul(aug[:m], coef, out=tension[a:b])
        return tension
    tension = np.empty((n_t, n_obs))
    chunk = max(1, int(2e7 // max(n_obs, 1)))
    for a in range(0, n_t, chunk):
        b = min(n_t, a + chunk)
        tension[a:b] = (rows @ post[a:b].T).T + u[a:b] @ s.tension_u.T
    tension += pre
    return tension
