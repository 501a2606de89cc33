"""A reduced observer by modal truncation with a static correction (beyond the paper).

The paper reduces its observer by merging links (:meth:`ChainModel.lumped`). The other
classical reduction keeps the lowest modes of the *full* model and represents the rest by
their quasi-static response (residual flexibility, "static correction"). At equal order it
tells which reduction estimates better.

With torque inputs the chain's damping is stiffness-proportional, so the undamped,
mass-normalised modes ``K phi_j = omega_j**2 M phi_j`` decouple it exactly:

.. math::

    \\ddot\\eta_j + \\beta \\omega_j^2 \\dot\\eta_j + \\omega_j^2 \\eta_j = \\phi_j^T f,
    \\qquad f = B_u \\tau - W_{ret} w_{ret} - W_{car} w_{car}.

State (``N = 2 r + 4``): the uniform elongation tension ``e`` (the pretension change), the
rigid-body velocity ``eta_0'``, ``(omega_j eta_j, eta_j')`` for the ``r`` lowest flexible
modes, and the two resistance multipliers: the same order as a lumped model with
``N' = r + 1`` elements. Tension at contact ``i``:

.. math::

    T_i = P + e + \\sum_{j \\le r} (k D \\phi_j)_i \\eta_j + (c D \\phi_j)_i \\dot\\eta_j
          + \\sum_{j > r} (k D \\phi_j)_i \\, \\phi_j^T f / \\omega_j^2 .

The last sum (the static correction) makes the tension depend instantly on the torques
(a feedthrough) and on the resistance states. The kept modes come from a sparse
shift-invert eigensolve and the correction from one sparse static solve per load case, so
nothing ``n x n`` is built: this is the large-scale observer (whole faces at link
resolution), its cost set by the number of kept modes, not by ``n``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..errors import ModelError
from ..io.layout import SensorLayout
from ..model.chain import ChainModel
from ..model.modes import check_count, lowest_modes, static_elongation
from .system import ObserverNoise, ObserverSystem, _measurement_sigma, assemble, sensor_rows

__all__ = ["modal_observer_system", "default_modes"]


def default_modes(model: ChainModel, rate: float, *, cap: int = 160,
                  small: int = 600) -> int:
    """How many modes the large-scale observer keeps.

    Short loops (``n <= small``, where a dense filter is affordable anyway) keep 70 % of
    their modes: measured on the paper's 146-element loop, 40 / 73 / 100 kept modes give
    1.37 / 1.15 / 1.08 times the dense filter's RMS error. Long loops keep the modes below a
    tenth of the sample rate (the wave content a 1 kHz sensor record can follow), at least
    24 and at most ``cap``: about 60 for a 300 m face.
    """
    n = model.n
    if n <= small:
        return int(min(n - 1, np.ceil(0.7 * n)))
    t = model.table
    c = float(np.sqrt(np.median(t.stiffness / t.mass)))  # links per second
    spacing_hz = c / n  # first-mode spacing ~ wave speed / loop length
    count = int(0.1 * rate / spacing_hz)
    return int(min(n - 1, max(24, min(cap, count))))



def modal_observer_system(model: ChainModel, layout: SensorLayout, *, modes: int,
                          noise: ObserverNoise | None = None,
                          static_correction: bool = True) -> ObserverSystem:
    """Estimation model of ``model`` truncated to its ``modes`` lowest flexible modes.

    Parameters
    ----------
    model : ChainModel
        The full (or any nodal) model whose modes are kept.
    layout : SensorLayout
    modes : int
        Flexible modes kept, ``1 .. n - 1``; ``n - 1`` keeps all (equal to the nodal model).
    noise : ObserverNoise, optional
    static_correction : bool
        Add the truncated modes' quasi-static response (default ``True``).

    Returns
    -------
    ObserverSystem
        ``2 modes + 4`` states, ``kind = "modal"``.

    Raises
    ------
    ModelError
        If ``modes`` is out of range or the model has drive damping in its modes' way
        (never: the observer's drives are torque inputs).
    """
    noise = noise or ObserverNoise()
    t = model.table
    n = t.n
    check_count("modes", modes, n - 1)
    beta = t.damping / t.stiffness
    if np.ptp(beta) > 1e-12 * max(beta.max(), 1e-300):
        raise ModelError("modal observer needs stiffness-proportional damping (c = beta k)")
    beta = float(beta[0])
    if noise.strand > 0:
        raise ModelError(f"ObserverNoise.strand = {noise.strand:g}: the per-strand uniform "
                         "noise is for nodal observers; the modal one takes force and "
                         "pretension noise")
    layout.check_loop(t.element_group.size)
    rows = sensor_rows(model, layout)
    sigma = _measurement_sigma(model, layout, rows)

    omega, phi = lowest_modes(model, modes)  # rigid mode first; sparse for large n
    keep = np.arange(1, modes + 1)
    w_k = omega[keep]
    dphi = np.roll(phi, -1, axis=0) - phi
    kd = t.stiffness[:, None] * dphi  # (n, r + 1): tension per unit modal coordinate
    cd = t.damping[:, None] * dphi

    f_tau = model.drive_input_matrix().toarray()  # (n, 2)
    f_w = -model.strand_resistance()  # (n, 2): force per unit resistance multiplier
    big_n = 2 * modes + 4
    ie, i0 = 0, 1
    ieta = 2 + 2 * np.arange(modes)
    idot = ieta + 1
    iw = np.array([big_n - 2, big_n - 1])

    a = np.zeros((big_n, big_n))
    b = np.zeros((big_n, 2))
    a[ieta, idot] = w_k
    a[idot, ieta] = -w_k
    a[idot, idot] = -beta * w_k**2
    # modal forces of the torques and of the resistance states
    a[i0, iw] = phi[:, 0] @ f_w
    b[i0] = phi[:, 0] @ f_tau
    a[np.ix_(idot, iw)] = phi[:, keep].T @ f_w
    b[idot] = phi[:, keep].T @ f_tau

    # the state is energy-normalised by construction; e_hat = e / scale_e
    scale_e = 1.0 / np.sqrt(float((1.0 / t.stiffness).sum()))

    # tension at every contact point, on the scaled state
    t_rows = np.zeros((n, big_n))
    t_rows[:, ie] = scale_e
    t_rows[:, ieta] = kd[:, keep] / w_k
    t_rows[:, idot] = cd[:, keep]
    t_u = np.zeros((n, 2))
    if static_correction and modes < n - 1:
        # residual flexibility of the truncated modes on the 4 load cases, without an n x n
        # matrix: the full static response (sparse solve) minus the kept modes' share
        loads = np.hstack([f_tau, f_w])
        full_static = t.stiffness[:, None] * static_elongation(model, loads)
        kept = (kd[:, keep] / w_k**2) @ (phi[:, keep].T @ loads)
        corr = full_static - kept
        t_u = corr[:, :2]
        t_rows[:, iw] = corr[:, 2:]
    spr = model.sprocket_rows()
    r = t.radii
    c = np.zeros((rows.size + 2, big_n))
    c[:rows.size] = t_rows[rows]
    c[rows.size:, i0] = phi[spr, 0] / r
    c[rows.size:, idot] = phi[spr][:, keep] / r[:, None]
    du = np.vstack([t_u[rows], np.zeros((2, 2))])
    y_offset = np.concatenate([np.full(rows.size, t.pretension), np.zeros(2)])

    qc = np.zeros((big_n, big_n))
    f_var = noise.force**2 * t.I0
    dots = np.concatenate([[i0], idot])
    modal = phi[:, np.concatenate([[0], keep])]
    qc[np.ix_(dots, dots)] = f_var * modal.T @ modal
    qc[ie, ie] = (noise.pretension / scale_e) ** 2  # d e_hat = d e / scale_e
    qc[iw, iw] = noise.resistance**2

    p_row = np.zeros(big_n)
    p_row[ie] = scale_e
    return assemble(model, layout, a_hat=a, b_hat=b, c_hat=c, du=du, qc_hat=qc,
                    scale=np.ones(big_n), sigma=sigma, y_offset=y_offset,
                    tension_rows=sp.csr_array(t_rows),
                    tension_u=t_u, pretension_row=p_row, noise=noise, kind="modal")
