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


#: Halvings of a settling's step tried when the settling leaves the chain off its path (a
#: blow-up that stays finite). The multibody plant's paper conveyor at 70-75 kN pretension
#: blew up at 0.8 x the stable step and settled at 0.4 x (the contacts' Hunt-Crossley
#: damping grows with the wrap's floor reaction, which the ideal path's interpenetration
#: at the start of the settling makes larger than the spectrum bound's ``T_max sin(pi/z)``).
SETTLE_HALVINGS = 3
#: A settled link centre (or joint) farther than this many pitches outside the ideal path's
#: bounding box means the settling blew up.
SETTLE_REACH_PITCHES = 10.0


def path_box(z: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The bounding box ``(lo (2,), hi (2,))`` m of the ``n`` positions of a state whose
    first ``2 n`` entries are ``x (n), y (n)`` (both sprocket-loop plants' layout)."""
    xy = np.asarray(z[:2 * n], dtype=float).reshape(2, n)
    return xy.min(axis=1), xy.max(axis=1)


def on_path(z: np.ndarray, n: int, box: tuple[np.ndarray, np.ndarray], reach: float
            ) -> bool:
    """Whether the ``n`` positions of ``z`` are finite and within ``reach`` (m) of ``box``."""
    lo, hi = box
    xy = np.asarray(z[:2 * n], dtype=float).reshape(2, n)
    return bool(np.isfinite(xy).all() and (xy >= lo[:, None] - reach).all()
                and (xy <= hi[:, None] + reach).all())


def settle_on_path(run: Callable[[float], np.ndarray | None], step: float, *, n: int,
                   box: tuple[np.ndarray, np.ndarray], reach: float, name: str
                   ) -> np.ndarray:
    """A settling run at ``step`` (s), retried at half the step up to
    :data:`SETTLE_HALVINGS` times while it leaves the path: its final state, where every
    one of the ``n`` positions is finite and within ``reach`` (m) of ``box``
    (:func:`on_path`; ``box`` the :func:`path_box` of the ideal path).

    ``run(h)`` settles at step ``h`` and returns the final state, or ``None`` when the
    state became non-finite.

    Raises
    ------
    SimulationError
        When the settling left the path at every step tried.
    """
    h = step
    for _ in range(SETTLE_HALVINGS + 1):
        z = run(h)
        if z is not None and on_path(z, n, box, reach):
            return z
        h /= 2
    raise SimulationError(f"{name}: the settling blew up (the chain left its path at every "
                          f"step down to {2 * h:.3g} s)")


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
