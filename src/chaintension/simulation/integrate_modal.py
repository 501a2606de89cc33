"""Modal simulation of the linear plant: the ``modal`` integrator, for very long loops.

Explicit integrators are held to steps below ``2.8 / omega_max`` (about 0.1 ms for link-level
stiffness) whatever the loop length, so a 16,000-element loop costs ``O(n)`` work ten
thousand times per simulated second. The smooth inputs of a conveyor (drive ramps, torques,
resistance) excite only the low modes; the high ones respond quasi-statically. So:

1. the ``r`` lowest undamped modes of ``K phi = omega**2 M phi`` (sparse shift-invert
   Lanczos) and the rigid-body mode carry the dynamics: with ``x = Phi eta``,
   ``eta'' + Phi^T (C + C_drive) Phi eta' + Omega**2 eta = Phi^T F u(t)``, the droop
   drives' feedback included (it couples the modes, so the reduced matrix is dense but
   small);
2. that ``2 r + 1``-state system is discretised exactly at the sample interval, the inputs
   held first-order as in the ``exact`` integrator;
3. the truncated modes add their static response (residual flexibility) to the elongation
   tensions, from one sparse solve per input column done once.

Cost per sample: ``O(r**2)`` for the reduced step plus ``O(n r)`` to rebuild every
element's state (a matrix product over all samples). It is an approximation of the linear
model whose error is the truncated modes' dynamics; :func:`modal_mode_count` picks ``r``
and the tests measure the error against ``exact``.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from tqdm.auto import tqdm

from ..errors import SimulationError
from ..model.chain import ChainModel
from ..model.modes import lowest_modes, static_elongation

__all__ = ["modal_integrate", "modal_blocks", "modal_mode_count", "linear_form_on_grid"]


def linear_form_on_grid(plant, times: np.ndarray, solver: str):
    """The plant's linear form and the sample interval, for solvers that need both.

    Raises
    ------
    SimulationError
        If the plant is nonlinear or the sample times are not equally spaced.
    """
    form = plant.linear_form()
    if form is None:
        raise SimulationError(f"solver {solver!r} needs a linear plant; plant {plant.name!r} "
                              "is nonlinear (use rk4, bdf or radau)")
    dt = np.diff(times)
    if not np.allclose(dt, dt[0], rtol=1e-9, atol=0):
        raise SimulationError(f"solver {solver!r} needs equally spaced sample times")
    return form, float(dt[0])


def modal_mode_count(model: ChainModel, sample_rate: float, *, cap: int = 48) -> int:
    """Modes kept by the ``modal`` integrator: those below a quarter of the sample rate,
    at least 32 (or all of a short loop), at most ``cap`` (48: the rebuild of every
    element costs ``O(n r)`` per sample and bounds the speed of a 16,000-element loop)."""
    t = model.table
    c = float(np.sqrt(np.median(t.stiffness / t.mass)))
    count = int(0.25 * sample_rate / (c / model.n))
    return int(min(model.n - 1, max(32, min(cap, count))))


def modal_blocks(plant, times: np.ndarray, *, z0: np.ndarray, step: float | None,
                 rtol: float, progress: bool, block: int, modes: int | None = None,
                 out: np.ndarray | None = None) -> Iterator[tuple[int, np.ndarray]]:
    """Integrate a linear plant in its lowest modes, ``block`` samples at a time.

    Yields ``(start, states)`` with ``states`` the ``[s; v]`` of samples
    ``start .. start + len(states) - 1``, shape ``(<= block, 2 n)``. The array is a view
    into one buffer reused for every block: valid until the next block is asked for (copy
    it to keep it); ``block`` >= 1 (:func:`chaintension.simulation.integrate.integrate_blocks`
    checks it). The set-up (modes, discretisation, static correction) is done before
    the first block is asked for, so bad arguments fail at the call. Memory is
    ``O(block n + r**2)`` whatever the duration: only the ``2 r + 1`` reduced states are
    stepped, and each block of elements is rebuilt from them by one matrix product.
    With ``out`` (shape ``(T, 2 n)``) the blocks are written into it instead, and the
    yielded arrays are its rows.
    """
    form, h = linear_form_on_grid(plant, times, "modal")
    model: ChainModel = plant.model
    t = model.table
    n = t.n
    r = modes or modal_mode_count(model, 1.0 / h)
    omega, phi = lowest_modes(model, r)  # (r + 1,), (n, r + 1): rigid first
    w = omega[1:]
    a_ss = form.A
    # force per unit input on each element, and the velocity feedback (droop drives)
    f_in = (t.mass[:, None] * form.B[n:].toarray())  # (n, m)
    vv = a_ss[n:, n:]
    c_full = -(sp.diags_array(t.mass) @ vv)  # C + C_drive, sparse (n, n)
    m_in = f_in.shape[1]
    cr = phi.T @ (c_full @ phi)  # (r + 1, r + 1)
    big = 2 * r + 1  # [omega eta_flex (r); eta' (r + 1)]
    ie = np.arange(r)
    iv = r + np.arange(r + 1)
    a = np.zeros((big, big))
    a[ie, iv[1:]] = w
    a[iv[1:], ie] = -w
    a[np.ix_(iv, iv)] = -cr
    b = np.zeros((big, m_in))
    b[iv] = phi.T @ f_in
    gen = np.zeros((big + 2 * m_in, big + 2 * m_in))
    gen[:big, :big] = a
    gen[:big, big:big + m_in] = b
    gen[big:big + m_in, big + m_in:] = np.eye(m_in)
    e = sla.expm(gen * h)
    ph, g0, g1 = e[:big, :big], e[:big, big:big + m_in], e[:big, big + m_in:]

    # initial reduced state from z0 = [s; v]
    s0, v0 = z0[:n], z0[n:]
    ksd = t.stiffness[:, None] * (np.roll(phi[:, 1:], -1, axis=0) - phi[:, 1:])  # (n, r)
    xi = np.zeros(big)
    xi[iv] = phi.T @ (t.mass * v0)
    if np.any(s0):
        eta = np.linalg.lstsq(ksd, s0, rcond=None)[0]
        xi[ie] = eta * w

    # rebuild every element: kept modes + static response of the truncated ones
    rows = model.sprocket_rows()
    loads = np.hstack([f_in, np.zeros((n, 2))])
    d_spr = c_full[rows][:, rows].toarray().diagonal() - (
        t.damping[rows] + np.roll(t.damping, 1)[rows])  # drive part of C on the sprockets
    loads[rows, m_in + np.arange(2)] = 1.0
    full_static = t.stiffness[:, None] * static_elongation(model, loads)
    kept = (ksd / w**2) @ (phi[:, 1:].T @ loads)
    corr = full_static - kept  # (n, m + 2)
    # every element's [s, v] is linear in [reduced state, inputs]: one weight matrix, one
    # matrix product per block of samples written straight into the buffer
    fb = -(phi[rows].T * np.clip(d_spr, 0.0, None)) @ corr[:, m_in:].T  # droop feedback
    weight = np.zeros((big + m_in, 2 * n))
    weight[ie, :n] = (ksd / w).T
    weight[iv, :n] = fb
    weight[iv, n:] = phi.T
    weight[big:, :n] = corr[:, :m_in].T

    block = min(block, times.size)

    def blocks(xi=xi):
        x = np.empty((block, big + m_in))
        buf = np.empty((block, 2 * n)) if out is None else None
        with tqdm(total=times.size, disable=not progress, delay=2.0, mininterval=1.0,
                  desc=f"{plant.name}/modal", unit="sample") as bar:
            for a0 in range(0, times.size, block):
                a1 = min(times.size, a0 + block)
                u = form.inputs(times[a0:min(times.size, a1 + 1)])  # one beyond: the slope
                for j in range(a1 - a0):
                    x[j, :big] = xi
                    if a0 + j + 1 < times.size:
                        xi = ph @ xi + g0 @ u[j] + g1 @ ((u[j + 1] - u[j]) / h)
                x[:a1 - a0, big:] = u[:a1 - a0]
                dest = buf[:a1 - a0] if out is None else out[a0:a1]
                np.matmul(x[:a1 - a0], weight, out=dest)
                bar.update(a1 - a0)
                yield a0, dest

    return blocks()


def modal_integrate(plant, times: np.ndarray, *, z0: np.ndarray, step: float | None,
                    rtol: float, progress: bool, modes: int | None = None) -> np.ndarray:
    """Integrate a linear plant in its lowest modes (see the module docstring).

    Returns the states ``[s; v]`` at ``times``, shape ``(T, 2 n)``: :func:`modal_blocks`
    gathered into one array.
    """
    n2 = plant.model.n * 2
    out = np.empty((times.size, n2))
    for _ in modal_blocks(plant, times, z0=z0, step=step, rtol=rtol, progress=progress,
                          block=max(1, int(8e6 // n2)), modes=modes, out=out):
        pass
    return out
