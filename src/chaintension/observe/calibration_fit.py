"""The correction's least squares and the 1 sigma from its residuals (pure).

:func:`fit_map` fits the map of :mod:`.calibration` (``r = phi W``, column by column) and
its in-sample band; :func:`held_out_residuals` gives each virtual run's residual under the
map fitted on the others; :func:`band_of_kind` the 1 sigma of the ``fit``, ``held-out``
and ``fit+bias`` kinds (``CalibrationSettings.band``) from them; :func:`half_quantile` the
rule all bands share: half the 95.45 % quantile of the absolute residual, a normal error's
2 sigma, which holds the share of a skewed residual that an RMS would not.
"""

from __future__ import annotations

import numpy as np

from ..errors import DataError

__all__ = ["TWO_SIGMA", "band_of_kind", "fit_map", "half_quantile", "held_out_residuals"]

#: The fraction of a normal variable within 2 sigma.
TWO_SIGMA = 0.9545


#: :func:`fit_map` fits this many columns of the corrections at a time.
FIT_CHUNK = 256


def fit_map(phi: np.ndarray, r, *, chunk: int = FIT_CHUNK
            ) -> tuple[np.ndarray, np.ndarray]:
    """The least-squares map from features to corrections, and its band (pure).

    Parameters
    ----------
    phi : ndarray, (S, f)
        Features of every sample (the last column the constant 1).
    r : ndarray, (S, n), N, or list of ndarray, each (S_k, n)
        The corrections to fit (a list: each run's, in the order of ``phi``'s rows; they
        are not stacked whole).
    chunk : int
        Columns fitted at a time.

    Returns
    -------
    weights : ndarray, (f, n)
        ``argmin ||phi W - r||`` column by column (columns scaled to unit spread first, so
        that newtons and radians per second weigh alike in the conditioning).
    sigma : ndarray, (n,), N
        Half the 95.45 % quantile of the absolute residual in each column.

    Notes
    -----
    The least squares is ``numpy.linalg.lstsq``'s (the SVD of the scaled features,
    singular values under ``eps max(S, f)`` of the largest dropped), with the SVD made once
    and applied to ``chunk`` columns of ``r`` at a time, and each chunk's residual and
    quantile made there: beyond ``r`` the memory is ``O(S (f + chunk))``, not the several
    ``(S, n)`` copies of a whole-matrix solve, residual and quantile (on face-300, 3950
    contact points and 7 runs of 9 s, ``r`` is 2 GB and the whole-matrix fit took the
    calibration to 23.5 GB). Tested against ``lstsq`` on the whole matrix.
    """
    parts = list(r) if isinstance(r, list | tuple) else [np.asarray(r)]
    n = parts[0].shape[1]
    if sum(p.shape[0] for p in parts) != phi.shape[0]:
        raise ValueError(f"{phi.shape[0]} feature rows, "
                         f"{sum(p.shape[0] for p in parts)} correction rows")
    scale = phi.std(axis=0)
    # a constant column (a speed held, the constant itself) keeps its own size: its std is
    # rounding (1e-16 of its value), and divided by it the column would be 1e16 and make
    # every other column look singular to the least squares
    level = np.abs(phi).max(axis=0)
    flat = scale <= 1e-9 * level
    scale[flat] = np.where(level[flat] > 0, level[flat], 1.0)
    a = phi / scale
    u, sv, vt = np.linalg.svd(a, full_matrices=False)
    keep = sv > np.finfo(float).eps * max(a.shape) * (sv[0] if sv.size else 0.0)
    u, solve = u[:, keep], vt[keep].T / sv[keep]  # W_scaled = solve @ (u^T r)
    w = np.empty((phi.shape[1], n))
    sigma = np.empty(n)
    for c0 in range(0, n, max(1, int(chunk))):
        cols = slice(c0, c0 + max(1, int(chunk)))
        rc = np.vstack([p[:, cols] for p in parts])
        w[:, cols] = (solve @ (u.T @ rc)) / scale[:, None]
        # The band: half the fit residual's 95.45 % quantile at each point (a normal
        # error's 2 sigma); the residual is not normal near the sprockets, where its RMS
        # gave 99.4 %.
        sigma[cols] = 0.5 * np.quantile(np.abs(rc - phi @ w[:, cols]), TWO_SIGMA, axis=0)
    return w, sigma


def held_out_residuals(feats: list[np.ndarray], targets: list[np.ndarray]
                       ) -> list[np.ndarray]:
    """Each run's residual under the map fitted on the other runs (pure).

    Parameters
    ----------
    feats : list of ndarray, each (S_k, f)
        The features of each run.
    targets : list of ndarray, each (S_k, n)
        The corrections of each run.

    Returns
    -------
    list of ndarray, each (S_k, n)
        ``targets[k] - feats[k] @ W_{-k}``, ``W_{-k}`` fitted by :func:`fit_map` without
        run ``k`` (needs two runs or more).
    """
    if len(feats) < 2:
        raise DataError("a held-out residual needs at least two runs")
    out = []
    for k in range(len(feats)):
        phi = np.vstack([f for j, f in enumerate(feats) if j != k])
        w, _ = fit_map(phi, [t for j, t in enumerate(targets) if j != k])
        out.append(targets[k] - feats[k] @ w)
    return out


def band_of_kind(kind: str, feats: list[np.ndarray], targets: list[np.ndarray],
                 sigma_fit: np.ndarray) -> np.ndarray:
    """The 1 sigma of ``settings.band`` (module docstring, step 4), ``(n,)`` N; with one
    run there is nothing to hold out and the fit's is used."""
    if kind == "fit" or len(feats) < 2:
        return sigma_fit
    held = held_out_residuals(feats, targets)
    if kind == "held-out":
        return half_quantile(held)
    bias = np.sqrt(np.mean([h.mean(axis=0) ** 2 for h in held], axis=0))
    return np.hypot(sigma_fit, bias)


def half_quantile(residuals: list[np.ndarray]) -> np.ndarray:
    """Half the 95.45 % quantile of the absolute residuals pooled over runs, per column."""
    return 0.5 * np.quantile(np.abs(np.vstack(residuals)), TWO_SIGMA, axis=0)
