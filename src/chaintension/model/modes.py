"""Natural frequencies and spectral bounds of the chain model, with sparse eigensolvers.

The undamped modes solve ``K phi = omega**2 M phi`` with the ring Laplacian ``K`` and the
diagonal ``M``. We work with the symmetric ``M^{-1/2} K M^{-1/2}``, which stays sparse
(``O(n)`` non-zeros), and ARPACK (``scipy.sparse.linalg.eigsh``): shift-invert about a small
negative shift for the lowest modes (``K`` itself is singular: the rigid-body mode), and
plain Lanczos for the highest one.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import ModelError, plain
from .chain import ChainModel

__all__ = ["natural_frequencies", "max_angular_frequency", "damped_spectrum_bound",
           "all_modes", "lowest_modes", "static_elongation", "check_count"]


def check_count(name: str, value, largest: int) -> int:
    """Validate a number of modes: an integer in ``1 .. largest``, else :class:`ModelError`."""
    if (isinstance(value, bool) or not isinstance(value, (int, np.integer))
            or not 1 <= value <= largest):
        raise ModelError(f"{name} = {plain(value)}: expected an integer in 1..{largest}")
    return int(value)


def _symmetric_stiffness(model: ChainModel) -> sp.csc_array:
    m = sp.diags_array(1.0 / np.sqrt(model.table.mass))
    return (m @ model.stiffness_matrix() @ m).tocsc()


def natural_frequencies(model: ChainModel, count: int = 20) -> np.ndarray:
    """The lowest undamped natural frequencies of the linear model, Hz.

    Parameters
    ----------
    model : ChainModel
    count : int
        How many to return, the rigid-body zero left out.

    Returns
    -------
    ndarray, shape (count,), Hz, ascending

    Raises
    ------
    ModelError
        If ``count < 1`` or ``count > n - 1``.
    """
    n = model.n
    check_count("count", count, n - 1)
    ks = _symmetric_stiffness(model)
    k = count + 1
    if n <= 400 or k >= n - 1:
        lam = np.linalg.eigvalsh(ks.toarray())  # small: dense is exact and cheap
    else:
        # lowest non-zero eigenvalue ~ (2 pi / n)**2 k / m; shift well below it
        scale = float(np.median(model.table.stiffness / model.table.mass))
        sigma = -1e-2 * scale * (np.pi / n) ** 2
        lam = spla.eigsh(ks, k=k, sigma=sigma, which="LM", return_eigenvectors=False)
    lam = np.sort(np.clip(lam, 0.0, None))[1:k]
    return np.sqrt(lam) / (2 * np.pi)


def max_angular_frequency(model: ChainModel) -> float:
    """Highest undamped natural angular frequency ``omega_max``, rad/s.

    Exact (dense) up to 400 elements. Above, the top of a ring Laplacian's spectrum is
    tightly clustered and Lanczos needs many seconds at 16,000 elements, so we take the
    smaller of Gershgorin's bound on ``M^{-1/2} K M^{-1/2}`` (an upper bound, exact for a
    uniform ring: ``4 k / m``) and a loose Lanczos estimate raised by its tolerance.
    Either way the value is never below the true one, so a step chosen from it is stable.
    """
    ks = _symmetric_stiffness(model)
    if model.n <= 400:
        return float(np.sqrt(np.linalg.eigvalsh(ks.toarray())[-1]))
    gersh = float(np.max(np.abs(ks).sum(axis=1)))
    try:
        lam = float(spla.eigsh(ks, k=1, which="LA", return_eigenvectors=False, tol=1e-3,
                               maxiter=200, ncv=32)[0])
        # |lambda_true - lambda| <= tol * |lambda| for the returned Ritz value
        gersh = min(gersh, lam * (1 + 2e-3))
    except spla.ArpackNoConvergence:
        pass
    return float(np.sqrt(gersh))


def damped_spectrum_bound(model: ChainModel, *, extra_real: np.ndarray | None = None,
                          samples: int = 120) -> np.ndarray:
    """Eigenvalues that bound the linearised spectrum, for choosing explicit steps.

    With stiffness-proportional damping ``c = beta k`` the system is classically damped and
    mode ``omega`` has eigenvalues ``-beta omega**2 / 2 +- i omega sqrt(1 - (beta omega / 2)**2)``
    exactly; we sample that curve on ``[0, omega_max]`` with the largest ``beta`` of the
    table. Local dissipative terms (droop drive feedback, the friction regularisation's
    slope) add real eigenvalues of at most ``-d_i / m_i``; pass them as ``extra_real``.

    Returns
    -------
    ndarray of complex, shape (2 samples + len(extra_real),), 1/s
    """
    t = model.table
    beta = float(np.max(t.damping / t.stiffness))
    if not np.isfinite(beta) or beta < 0:
        raise ModelError(f"damping time beta = {beta!r} is not a finite number >= 0")
    w = np.linspace(0.0, max_angular_frequency(model), samples)
    re = -beta * w**2 / 2
    im = w * np.sqrt(np.clip(1 - (beta * w / 2) ** 2, 0.0, None))
    over = beta * w / 2 > 1  # overdamped: two real roots
    root = np.sqrt(np.clip((beta * w / 2) ** 2 - 1, 0.0, None)) * w
    lam = np.concatenate([re + 1j * im, np.where(over, re - root, re - 1j * im)])
    if extra_real is not None:
        lam = np.concatenate([lam, -np.abs(np.asarray(extra_real, dtype=float))])
    return lam


def all_modes(model: ChainModel) -> tuple[np.ndarray, np.ndarray]:
    """Every undamped mode, ascending, mass-normalised: ``omega`` (n,) rad/s and ``phi``
    (n, n). Dense ``eigh`` of ``M^{-1/2} K M^{-1/2}``, so ``O(n**3)`` (a few seconds at
    n = 4000): for the PBH test and small models."""
    m = model.table.mass
    lam, vec = np.linalg.eigh(_symmetric_stiffness(model).toarray())
    return np.sqrt(np.clip(lam, 0.0, None)), vec / np.sqrt(m)[:, None]


def lowest_modes(model: ChainModel, count: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``count + 1`` lowest undamped modes, rigid mode first, mass-normalised.

    Dense ``eigh`` for small models (``n <= 400``), else ARPACK in shift-invert mode about a
    small negative shift (sparse LU of the banded cyclic matrix: ``O(n)`` memory).

    Returns
    -------
    omega : ndarray, (count + 1,), rad/s
    phi : ndarray, (n, count + 1)
        ``phi.T M phi = I``.
    """
    n = model.n
    check_count("count", count, n - 1)
    k = count + 1
    if n <= 400 or k >= n - 1:
        omega, phi = all_modes(model)
        return omega[:k], phi[:, :k]
    m = model.table.mass
    ks = _symmetric_stiffness(model)
    scale = float(np.median(model.table.stiffness / model.table.mass))
    sigma = -1e-2 * scale * (np.pi / n) ** 2
    v0 = np.random.default_rng(0).standard_normal(n)  # reproducible Lanczos start
    lam, vec = spla.eigsh(ks, k=k, sigma=sigma, which="LM", v0=v0)
    order = np.argsort(lam)
    lam, vec = lam[order], vec[:, order]
    return np.sqrt(np.clip(lam, 0.0, None)), vec / np.sqrt(m)[:, None]


def static_elongation(model: ChainModel, forces: np.ndarray) -> np.ndarray:
    """Static contact elongations ``D x`` under element forces, with inertia relief.

    Solves ``K x = f - M 1 (1^T f) / (1^T M 1)`` (the net force accelerates the loop as a
    rigid body; the rest deforms it) by sparse LU with element 0 held (positions are defined
    up to a rigid shift, elongations are not).

    Parameters
    ----------
    forces : ndarray, (n, m), N

    Returns
    -------
    ndarray, (n, m), m: elongation of every contact point per load case.
    """
    f = np.atleast_2d(np.asarray(forces, dtype=float).T).T
    m = model.table.mass
    relieved = f - np.outer(m, f.sum(axis=0)) / m.sum()
    k = model.stiffness_matrix().tocsc()
    x = np.zeros_like(relieved)
    x[1:] = spla.splu(k[1:, 1:]).solve(relieved[1:])
    return model.difference() @ x
