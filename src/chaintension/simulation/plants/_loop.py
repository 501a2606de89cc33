"""What the sprocket-loop truth plants (``prototype``, ``multibody``) share: the model they
accept, the take-up that settles the chain at the pretension, the RK4 step from a spectrum
bound, and a torque schedule sampled for the compiled kernels."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ...errors import SimulationError
from ...model.chain import ChainModel
from ..stability import rk4_stability_radius

#: How far from the configured pretension the settled mean static tension may be (a
#: share of it). The secant iteration reaches 1e-4 where the settling is sound and
#: gravity is small beside the pretension; at 3 kN on the paper conveyor the prototype's
#: settled mean is 2.83 kN (5.6 % off). A settling that lost the chain is at 0 or far
#: beyond.
TAKE_UP_TOLERANCE = 0.25


def loop_config(model: ChainModel, name: str):
    """The configuration of ``model`` if plant ``name`` can wrap it on both sprockets: built
    from a configuration, full resolution (I0 = 1), equal pockets head and tail."""
    cfg = model.config
    if cfg is None:
        raise SimulationError(f"plant {name!r} needs a model built from a configuration")
    if model.table.I0 != 1:
        raise SimulationError(f"plant {name!r} needs the full model, got I0 = "
                              f"{model.table.I0}")
    if cfg.sprocket_head.pockets != cfg.sprocket_tail.pockets:
        raise SimulationError(
            f"plant {name!r} needs equal pockets on head and tail, got "
            f"{cfg.sprocket_head.pockets} and {cfg.sprocket_tail.pockets}")
    return cfg


def settle_take_up(z: np.ndarray, par: np.ndarray, *, rest_index: int, stiffness: float,
                   target: float, settle: Callable[[np.ndarray, float], np.ndarray],
                   mean_tension: Callable[[np.ndarray], float]) -> np.ndarray:
    """Settle the loop from ``z`` at rest and set the take-up (the rest length
    ``par[rest_index]``, m, changed in place) so that the mean static tension is ``target``
    (N): 0.06 s of settling per try, a secant iteration (at most 5 tries, to 1e-4 of the
    target), then 0.04 s more. Returns the settled state.

    Raises
    ------
    SimulationError
        When the settled mean tension is not within :data:`TAKE_UP_TOLERANCE` of the
        target (a settling that lost the chain's tension: every run from it would be a
        slack chain, not the configured one)."""
    z = settle(z, 0.06)
    l_prev, t_prev = par[rest_index], mean_tension(z)
    par[rest_index] = l_prev + (t_prev - target) / stiffness
    for _ in range(4):
        z = settle(z, 0.06)
        t_now = mean_tension(z)
        if abs(t_now - target) < 1e-4 * target:
            break
        slope = (t_now - t_prev) / (par[rest_index] - l_prev)
        l_prev, t_prev = par[rest_index], t_now
        par[rest_index] = l_prev - (t_now - target) / (slope if slope < 0 else -stiffness)
    z = settle(z, 0.04)
    t_end = mean_tension(z)
    if not abs(t_end - target) <= TAKE_UP_TOLERANCE * target:
        raise SimulationError(f"the take-up did not reach the pretension: mean static "
                              f"tension {t_end:.4g} N after settling, target {target:.4g} N")
    return z


def rk4_step_for(lam: np.ndarray) -> float:
    """Largest stable RK4 step (s) for the eigenvalue estimates ``lam`` (1/s)."""
    lam = lam[np.abs(lam) > 0]
    return float(np.min(rk4_stability_radius(np.angle(lam)) / np.abs(lam)))


def sampled_schedule(schedule, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A torque schedule at ``times``: ``(times (T,), torques (T, 2) N m)`` for the
    kernels' linear interpolation."""
    st = np.asarray(times, dtype=float).copy()
    sm = np.array([np.asarray(schedule(float(t)), dtype=float) for t in st]).reshape(-1, 2)
    return st, sm
