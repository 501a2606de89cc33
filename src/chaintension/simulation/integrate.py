"""Time integrators behind one registry (:data:`INTEGRATORS`).

Every integrator has the signature ``integrate(plant, times, *, z0, step, rtol, progress)``
and returns the states at ``times``, shape ``(len(times), n_states)``.

- ``rk4``: classical fixed-step fourth-order Runge-Kutta (the paper's method). The step is
  chosen from the plant's spectrum bound when not given; a step outside RK4's stability
  region is refused with the bound in the message. ``O(n)`` per step.
- ``exact``: exact discretisation of a linear plant, the input held first-order
  (piecewise linear between samples: exact for constants, steps on the sample grid and the
  start-up ramp; zero-order hold is the special case of constant inputs). Small systems
  (``2n + 8 <= DENSE_EXACT_LIMIT``) compute ``expm`` once, dense, and step by matrix-vector
  products (``O(n**2)`` per step, no step limit); larger ones apply the matrix exponential
  of the sparse augmented generator to each step's state with ``expm_multiply``
  (Al-Mohy and Higham's truncated Taylor method), which stays sparse and ``O(n)`` per
  matrix-vector product. Both work in energy-normalised coordinates.
- ``modal``: the linear plant in its lowest modes with a static correction for the rest,
  discretised exactly (:mod:`chaintension.simulation.integrate_modal`): an approximation for very
  long loops (``O(r**2 + n r)`` per sample instead of ``O(n)`` ten thousand times).
- ``bdf``, ``radau``: scipy's stiff implicit solvers with the plant's sparse analytic
  Jacobian (sparse LU inside), adaptive in step; for the nonlinear plants.

References
----------
.. [1] A. H. Al-Mohy and N. J. Higham, "Computing the action of the matrix exponential",
   SIAM J. Sci. Comput. 33(2), 488-511, 2011.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Iterator

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.integrate import solve_ivp
from tqdm.auto import tqdm

from ..errors import SimulationError
from .integrate_modal import linear_form_on_grid, modal_blocks, modal_integrate
from .plants.base import Plant
from .stability import rk4_stability_radius

__all__ = ["INTEGRATORS", "BLOCK_INTEGRATORS", "integrate", "integrate_blocks",
           "rk4_stable_step", "DENSE_EXACT_LIMIT", "rk4_stability_radius"]

#: Largest augmented system size for which ``exact`` builds a dense matrix exponential.
DENSE_EXACT_LIMIT = 1600

#: Fraction of the stability bound used when ``rk4`` picks its own step.
RK4_SAFETY = 0.8


def _progress(total: float, enabled: bool, desc: str):
    return tqdm(total=total, disable=not enabled, delay=2.0, mininterval=1.0, desc=desc,
                unit="s sim",
                bar_format="{l_bar}{bar}| {n:.3g}/{total:.3g} s [{elapsed}<{remaining}]")


#: Stability bounds already computed, per plant (a plant's parameters are fixed once built;
#: block-wise integration asks for the bound once per block).
_BOUNDS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def rk4_stable_step(plant: Plant) -> float:
    """Largest RK4 step (s) that keeps every eigenvalue of the plant's bound stable.

    Computed once per plant object and remembered.
    """
    try:
        return _BOUNDS[plant]
    except (KeyError, TypeError):
        pass
    bound = _rk4_stable_step(plant)
    try:
        _BOUNDS[plant] = bound
    except TypeError:  # a plant that cannot be weakly referenced: not remembered
        pass
    return bound


def _rk4_stable_step(plant: Plant) -> float:
    lam = plant.spectrum_bound()
    lam = lam[np.abs(lam) > 0]
    if lam.size == 0:
        return np.inf
    # many eigenvalues share a direction (all the real ones): scan each direction once
    angle, inverse = np.unique(np.round(np.angle(lam), 9), return_inverse=True)
    radius = rk4_stability_radius(angle)[inverse]
    return float(np.min(radius / np.abs(lam)))


def _check_times(times: np.ndarray) -> np.ndarray:
    times = np.asarray(times, dtype=float)
    if times.ndim != 1 or times.size < 2:
        raise SimulationError(f"times: expected at least 2 sample times, got shape {times.shape}")
    if np.any(np.diff(times) <= 0):
        raise SimulationError("times must increase strictly")
    return times


def _rk4(plant: Plant, times: np.ndarray, *, z0: np.ndarray, step: float | None,
         rtol: float, progress: bool) -> np.ndarray:
    bound = rk4_stable_step(plant)
    if step is not None:
        if step <= 0:
            raise SimulationError(f"step = {step!r}: expected a number > 0")
        if step > bound:
            raise SimulationError(
                f"step = {step:.4g} s is too large for RK4 on this model: the stability bound "
                f"from the highest eigenvalue is {bound:.4g} s")
        target = step
    else:
        target = RK4_SAFETY * bound
    if hasattr(plant, "rk4_native"):
        return plant.rk4_native(times, z0=z0, step=target, progress=progress)
    f = plant.rhs
    out = np.empty((times.size, z0.size))
    out[0] = z = z0.copy()
    with _progress(float(times[-1] - times[0]), progress, f"{plant.name}/rk4") as bar:
        for k in range(times.size - 1):
            t0, t1 = times[k], times[k + 1]
            sub = max(1, int(np.ceil((t1 - t0) / target - 1e-9)))
            h = (t1 - t0) / sub
            t = t0
            for j in range(sub):
                k1 = f(t, z)
                k2 = f(t + h / 2, z + (h / 2) * k1)
                k3 = f(t + h / 2, z + (h / 2) * k2)
                k4 = f(t + h, z + h * k3)
                z = z + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)
                t = t0 + h * (j + 1)
            out[k + 1] = z
            bar.update(t1 - t0)
    if not np.all(np.isfinite(out[-1])):
        raise SimulationError("rk4: the solution blew up (non-finite state); try a smaller step")
    return out


def _exact(plant: Plant, times: np.ndarray, *, z0: np.ndarray, step: float | None,
           rtol: float, progress: bool) -> np.ndarray:
    form, h = linear_form_on_grid(plant, times, "exact")
    s = form.state_scale
    nz = s.size
    a = sp.diags_array(1.0 / s) @ form.A @ sp.diags_array(s)
    b = sp.diags_array(1.0 / s) @ form.B
    m = b.shape[1]
    u = form.inputs(times)
    du = np.diff(u, axis=0) / h
    # generator of xi = [z; w; w'] with w the (piecewise linear) input
    gen = sp.block_array([[a, b, None],
                          [None, sp.csr_array((m, m)), sp.eye_array(m)],
                          [None, None, sp.csr_array((m, m))]], format="csr") * h
    out = np.empty((times.size, nz))
    zh = z0 / s
    out[0] = z0
    dense = gen.shape[0] <= DENSE_EXACT_LIMIT
    if dense:
        e = sla.expm(gen.toarray())
        phi, g0, g1 = e[:nz, :nz], e[:nz, nz:nz + m], e[:nz, nz + m:]
    with _progress(float(times[-1] - times[0]), progress, f"{plant.name}/exact") as bar:
        for k in range(times.size - 1):
            if dense:
                zh = phi @ zh + g0 @ u[k] + g1 @ du[k]
            else:
                xi = np.concatenate([zh, u[k], du[k]])
                zh = spla.expm_multiply(gen, xi)[:nz]
            out[k + 1] = zh * s
            bar.update(h)
    return out


def _implicit(method: str) -> Callable[..., np.ndarray]:
    def run(plant: Plant, times: np.ndarray, *, z0: np.ndarray, step: float | None,
            rtol: float, progress: bool) -> np.ndarray:
        model = plant.model
        n = model.n
        v_ref = max(model.drive.speed * float(model.table.radii.mean()), 1e-3)
        atol = rtol * np.concatenate([np.full(n, max(model.table.pretension, 1.0)),
                                      np.full(n, v_ref)])
        span = float(times[-1] - times[0])
        with _progress(span, progress, f"{plant.name}/{method.lower()}") as bar:
            last = [float(times[0])]

            def f(t, z):
                if t > last[0]:
                    bar.update(t - last[0])
                    last[0] = t
                return plant.rhs(t, z)

            kwargs = {} if step is None else {"max_step": step}
            sol = solve_ivp(f, (times[0], times[-1]), z0, method=method, t_eval=times,
                            jac=plant.jacobian, rtol=rtol, atol=atol, **kwargs)
        if not sol.success:
            raise SimulationError(f"{method}: the solver failed: {sol.message}")
        return sol.y.T.copy()

    return run


#: Integrators by name; the CLI's ``--solver`` choices.
INTEGRATORS: dict[str, Callable[..., np.ndarray]] = {
    "rk4": _rk4,
    "exact": _exact,
    "bdf": _implicit("BDF"),
    "radau": _implicit("Radau"),
    "modal": modal_integrate,
}


def integrate(plant: Plant, times: np.ndarray, *, solver: str = "rk4",
              z0: np.ndarray | None = None, step: float | None = None, rtol: float = 1e-6,
              progress: bool = False) -> np.ndarray:
    """Integrate a plant and return its states at the sample times.

    Parameters
    ----------
    plant : Plant
    times : ndarray, shape (T,), s
        Strictly increasing sample times; the first is the initial time.
    solver : str
        A key of :data:`INTEGRATORS`.
    z0 : ndarray, shape (2n,), optional
        Initial state (default: the plant's, at rest).
    step : float, optional, s
        ``rk4``: the fixed step (default: 0.8 of the stability bound, shortened to divide
        the sample interval); implicit solvers: the largest step. Ignored by ``exact``.
    rtol : float
        Relative tolerance of the implicit solvers.
    progress : bool
        Show a progress bar (after two seconds of wall time).

    Returns
    -------
    ndarray, shape (T, 2n)

    Raises
    ------
    SimulationError
        On an unknown solver, bad times, a too-large RK4 step, ``exact`` on a nonlinear
        plant, or a failed solve.
    """
    times, z0 = _check_call(plant, times, solver, z0)
    return INTEGRATORS[solver](plant, times, z0=z0, step=step, rtol=rtol, progress=progress)


def _check_call(plant: Plant, times, solver: str, z0) -> tuple[np.ndarray, np.ndarray]:
    if solver not in INTEGRATORS:
        raise SimulationError(f"unknown solver {solver!r}; expected one of: "
                              f"{', '.join(INTEGRATORS)}")
    times = _check_times(times)
    z0 = plant.initial_state() if z0 is None else np.asarray(z0, dtype=float).copy()
    if z0.shape != (plant.n_states,):
        raise SimulationError(f"z0 has shape {z0.shape}, expected ({plant.n_states},)")
    return times, z0


def _restarted_blocks(plant: Plant, times: np.ndarray, *, solver: str, z0: np.ndarray,
                      step: float | None, rtol: float, progress: bool,
                      block: int) -> Iterator[tuple[int, np.ndarray]]:
    """Any integrator, block by block: each block starts from the last state of the one
    before. Exact for ``rk4`` and ``exact`` (their steps never cross a sample time); the
    implicit solvers restart their step-size control at each block. The first block is
    integrated at once, so that a refused step or a nonlinear plant fails here."""
    run = INTEGRATORS[solver]
    first = run(plant, times[:max(2, block)], z0=z0, step=step, rtol=rtol, progress=False)

    def blocks():
        with _progress(float(times[-1] - times[0]), progress,
                       f"{plant.name}/{solver}") as bar:
            for a0 in range(0, first.shape[0], block):
                yield a0, first[a0:a0 + block]
            bar.update(float(times[first.shape[0] - 1] - times[0]))
            last = first[-1]
            for a0 in range(first.shape[0], times.size, block):
                a1 = min(times.size, a0 + block)
                states = run(plant, times[a0 - 1:a1], z0=last, step=step, rtol=rtol,
                             progress=False)[1:]
                last = states[-1]
                bar.update(float(times[a1 - 1] - times[a0 - 1]))
                yield a0, states

    return blocks()


#: Integrators with a block-wise form of their own (memory bounded by the block, set-up
#: done once); the others run block by block through :func:`_restarted_blocks`.
BLOCK_INTEGRATORS: dict[str, Callable[..., Iterator[tuple[int, np.ndarray]]]] = {
    "modal": modal_blocks,
}


def integrate_blocks(plant: Plant, times: np.ndarray, *, solver: str = "rk4",
                     z0: np.ndarray | None = None, step: float | None = None,
                     rtol: float = 1e-6, progress: bool = False,
                     block: int = 1000) -> Iterator[tuple[int, np.ndarray]]:
    """Integrate a plant and yield its states a block of samples at a time.

    Same arguments as :func:`integrate`, plus ``block`` (samples per block, >= 1). Memory
    stays ``O(block n)`` whatever the number of samples.

    Yields
    ------
    start : int
        Index in ``times`` of the block's first sample.
    states : ndarray, shape (b, 2n)
        The states of samples ``start .. start + b - 1``; consecutive blocks cover
        ``times`` exactly once, in order. The array may be reused for the next block:
        copy it to keep it.

    Raises
    ------
    SimulationError
        As :func:`integrate`, and for ``block < 1``; raised before the first block.
    """
    times, z0 = _check_call(plant, times, solver, z0)
    if not (isinstance(block, (int, np.integer)) and block >= 1):
        raise SimulationError(f"block = {block!r}: expected a number of samples >= 1")
    kwargs = {"z0": z0, "step": step, "rtol": rtol, "progress": progress,
              "block": int(block)}
    if solver in BLOCK_INTEGRATORS:
        return BLOCK_INTEGRATORS[solver](plant, times, **kwargs)
    return _restarted_blocks(plant, times, solver=solver, **kwargs)
