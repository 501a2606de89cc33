"""Observability of the estimation model by the Popov-Belevitch-Hautus test on its modes.

The rank of the observability matrix is useless at hundreds of states (its columns span
powers of ``A`` up to ``N - 1``). Instead we use the structure of the chain:

- With torque inputs the damping is stiffness-proportional (``c = beta k``), so the chain's
  modes are its undamped modes ``K phi = omega**2 M phi``: one symmetric eigenproblem of
  size ``n`` (not ``2n``). Mode ``j`` has eigenvalues ``lambda`` with
  ``lambda**2 + beta omega**2 lambda + omega**2 = 0`` and eigenvector
  ``[s; v] = [diag(k) D phi; lambda phi]``, whose outputs are
  ``(1 + beta lambda) k_p (D phi)_p`` at a tension sensor ``p`` and
  ``lambda phi_spr / R`` at an encoder.
- The eigenvalue 0 has the null space of the augmented ``A``: uniform velocity (seen by the
  encoders), uniform elongation tension (the pretension; seen by tension sensors) and a
  change of the two strands' resistances that leaves their sum balanced, with its static
  tension profile.

PBH: the pair is observable iff for every eigenvalue the outputs of its eigenvectors have
full rank. The *modal observability* ``mu_j`` of a group of (near-)equal eigenvalues is the
smallest singular value of their outputs, each output in units of its noise and each
eigenvector of unit energy; it says how many noise-sigmas a mode of unit energy shows in the
measurements. A group is unobservable when ``mu_j <= tol * max(mu)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..io.layout import SensorLayout, equal_interval_layout
from ..model.chain import ChainModel
from ..model.modes import all_modes
from .cost import SAY_ABOVE_S, describe_seconds, observability_seconds
from .system import _measurement_sigma, sensor_rows

__all__ = ["ObservabilityReport", "observability", "q_min", "OBSERVABILITY_TOL"]

#: Relative modal observability below which a mode counts as unobservable.
OBSERVABILITY_TOL = 1e-9


@dataclass(frozen=True)
class ObservabilityReport:
    """Result of :func:`observability`.

    Attributes
    ----------
    observable : bool
    frequencies : ndarray, (g,), Hz
        Undamped frequency of each mode group (0 for the zero eigenvalue block).
    mu : ndarray, (g,)
        Modal observability of each group (see the module docstring).
    condition : float
        ``max(mu) / min(mu)``: the spread of how well modes are seen (inf if unobservable).
    weakest : list of (float, float)
        The five least observable groups as ``(frequency_Hz, mu / max(mu))``.
    n_states : int
    points : tuple of int
    """

    observable: bool
    frequencies: np.ndarray
    mu: np.ndarray
    condition: float
    weakest: list
    n_states: int
    points: tuple


def _modes(model: ChainModel, say, what: str = "observability") -> tuple[np.ndarray, np.ndarray]:
    """:func:`all_modes`, said first when it will take more than a few seconds."""
    expect = observability_seconds(model.n)
    if say is not None and expect > SAY_ABOVE_S:
        say(f"{what}: dense eigenproblem of {model.n} elements, "
            f"{describe_seconds(expect)} (lump links with --I0 for a quicker answer)")
    return all_modes(model)


def observability(model: ChainModel, layout: SensorLayout, *,
                  tol: float = OBSERVABILITY_TOL, group_rtol: float = 1e-9,
                  say=None) -> ObservabilityReport:
    """PBH observability of the estimation model (chain + resistance states) for a layout.

    Parameters
    ----------
    model : ChainModel
        Full or lumped; sensors must sit at its contact points.
    layout : SensorLayout
        Tension sensors (and the two sprocket encoders, always present).
    tol : float
        Relative threshold on ``mu``.
    group_rtol : float
        Eigenvalues closer than this (relative) are tested together.
    say : callable, optional
        Told the eigenproblem's estimated time first when it is above a few seconds
        (:func:`chaintension.observe.cost.observability_seconds`; ``O(n**3)``).

    Returns
    -------
    ObservabilityReport
    """
    return _report(model, layout, _modes(model, say), tol=tol, group_rtol=group_rtol)


def _report(model: ChainModel, layout: SensorLayout, modes: tuple[np.ndarray, np.ndarray], *,
            tol: float, group_rtol: float) -> ObservabilityReport:
    """:func:`observability` on the model's modes ``(omega, phi)`` (of :func:`all_modes`)."""
    t = model.table
    n = t.n
    rows = sensor_rows(model, layout)
    sigma = _measurement_sigma(model, layout, rows)
    sig_t, sig_w = sigma[:-2], sigma[-2]
    spr = model.sprocket_rows()
    beta = float(np.max(t.damping / t.stiffness))
    omega, phi = modes
    dphi = np.roll(phi, -1, axis=0) - phi  # (D phi)
    # flexible modes (omega > 0); the first is the rigid mode, handled below
    flex = np.argsort(omega)[1:]
    w = omega[flex]
    lam = -beta * w**2 / 2 + 1j * w * np.sqrt(np.clip(1 - (beta * w / 2) ** 2, 0, None))
    modal_tension = t.stiffness[rows, None] * dphi[rows][:, flex]
    ten = (1 + beta * lam)[None, :] * modal_tension / sig_t[:, None]
    spd = lam[None, :] * phi[spr][:, flex] / t.radii[:, None] / sig_w
    out = np.vstack([ten, spd])  # (p, n-1)
    energy = np.sqrt(w**2 + np.abs(lam) ** 2)  # ||[s/sqrt(k); v sqrt(m)]|| of each mode
    out = out / energy[None, :]

    freqs, mus = [], []
    j = 0
    while j < w.size:
        k = j + 1
        while k < w.size and w[k] - w[j] <= group_rtol * max(w[j], 1e-300):
            k += 1
        sv = np.linalg.svd(out[:, j:k], compute_uv=False)
        mus.append(sv[-1] if sv.size >= k - j else 0.0)
        freqs.append(w[j] / (2 * np.pi))
        j = k

    # zero eigenvalue: null space of the augmented A (3 directions), as outputs
    comp = 1.0 / t.stiffness
    z_cols = []
    m_tot = t.mass.sum()
    z_cols.append(np.concatenate([np.zeros(rows.size), 1 / np.sqrt(m_tot) / t.radii / sig_w]))
    alpha = 1 / np.sqrt(comp.sum())
    z_cols.append(np.concatenate([np.full(rows.size, alpha) / sig_t, np.zeros(2)]))
    wres = model.strand_resistance()
    tot = wres.sum(axis=0)
    if tot.min() > 0:
        # w = (W_car, -W_ret) / norm balances the loop; D^T s = -(W_ret w_r + W_car w_c)
        wv = np.array([tot[1], -tot[0]]) / np.hypot(*tot)
        force = -(wres @ wv)
        # D^T s = f  <=>  s_{i-1} - s_i = f_i ; s_i = s_0 - sum_{1..i} f
        s = -np.concatenate([[0.0], np.cumsum(force[1:])])
        s -= (s * comp).sum() / comp.sum()  # remove its elongation component
        norm = np.sqrt((s**2 * comp).sum() + wv @ wv)
        z_cols.append(np.concatenate([s[rows] / sig_t, np.zeros(2)]) / norm)
    sv0 = np.linalg.svd(np.column_stack(z_cols), compute_uv=False)
    freqs.insert(0, 0.0)
    mus.insert(0, float(sv0[-1]))

    freqs, mus = np.array(freqs), np.array(mus)
    top = mus.max()
    observable = bool(np.all(mus > tol * top))
    order = np.argsort(mus)[:5]
    return ObservabilityReport(observable=observable, frequencies=freqs, mu=mus,
                               condition=float(top / mus.min()) if mus.min() > 0 else np.inf,
                               weakest=[(float(freqs[i]), float(mus[i] / top)) for i in order],
                               n_states=2 * n + 2, points=tuple(layout.points))


def q_min(model: ChainModel, layout: SensorLayout, *, q_max: int | None = None,
          tol: float = OBSERVABILITY_TOL, say=None) -> int | None:
    """Fewest equal-interval tension sensors (on the model's contact points) that make the
    model observable; ``None`` if none up to ``q_max`` (default: all contact points) do.

    ``layout`` supplies the rate and noise levels; its points are replaced. The modes are
    computed once for every ``q`` (they do not depend on the sensors); ``say`` as
    :func:`observability`.
    """
    modes = _modes(model, say, "q_min")
    for q in range(1, (q_max or model.n) + 1):
        lay = equal_interval_layout(model, q, layout)
        if _report(model, lay, modes, tol=tol, group_rtol=1e-9).observable:
            return q
    return None
