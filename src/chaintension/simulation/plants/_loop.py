"""What the sprocket-loop truth plants (``prototype``, ``multibody``) share: the model they
accept, the take-up that settles the chain at the pretension, the RK4 step from a spectrum
bound, a torque schedule sampled for the compiled kernels, the speed drives' servo torque,
the outputs sampled along the loop, and the plant methods that are the same for both
(:class:`LoopPlant`)."""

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


def servo_torque(drive, times: np.ndarray, angle: np.ndarray, omega: np.ndarray,
                 angle0: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> np.ndarray:
    """The prescribed-speed drives' servo reaction per strand, N m, ``(T, 2)``: PD on the
    sprocket angle and speed against the ramped reference, ``driven (kp (angle0 + a(t) -
    angle) + kd (w(t) - omega))`` with ``w(t)`` the speed ramped over ``ramp_time`` and
    ``a(t)`` its integral.

    Parameters
    ----------
    drive : DriveModel
        ``ramp_time`` (s), ``speed`` (rad/s), ``driven`` (which sprockets drive).
    times : ndarray, (T,), s
    angle, omega : ndarray, (T, 2)
        The sprockets' angles (rad) and speeds (rad/s).
    angle0 : ndarray, (T, 2), rad
        The servo's reference angle at ``t = 0`` (carried in the state).
    kp, kd : ndarray, (2,)
        The gains, N m/rad and N m s/rad.
    """
    rt = drive.ramp_time
    t = np.asarray(times, dtype=float)
    if rt <= 0:
        frac, ang = np.ones_like(t), t
    else:
        frac = np.clip(t / rt, 0.0, 1.0)
        ang = np.where(t < rt, t**2 / (2 * rt), t - rt / 2)
    return drive.driven * (kp * (angle0 + (ang * drive.speed)[:, None] - angle)
                           + kd * ((frac * drive.speed)[:, None] - omega))


def on_contact_points(model: ChainModel, loop: float, s_tension: np.ndarray,
                      tension: np.ndarray, s_speed: np.ndarray, speed: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """A loop plant's tensions and tangential speeds, known at its own positions along the
    loop, interpolated (periodic) at the model's contact and element positions, each
    ``(T, n)``.

    ``loop`` is the plant's loop length (m; the model's positions are scaled to it),
    ``s_tension`` and ``tension`` ``(T, m)`` where and what the tension is, ``s_speed`` and
    ``speed`` ``(T, k)`` the same of the tangential speed.
    """
    t = model.table
    scale = loop / t.loop_length
    cp, ep = t.contact_position * scale, t.element_position * scale
    n_t = s_tension.shape[0]
    out_t = np.empty((n_t, t.n))
    out_v = np.empty((n_t, t.n))
    for r in range(n_t):
        out_t[r] = np.interp(cp, s_tension[r], tension[r], period=loop)
        out_v[r] = np.interp(ep, s_speed[r], speed[r], period=loop)
    return out_t, out_v


class LoopPlant:
    """The methods of a sprocket-loop plant that do not depend on how it models the chain
    (a base of ``PrototypePlant`` and ``MultibodyPlant``). A subclass has ``n_states``,
    ``initial_state()``, ``spectrum_bound()``, ``_z0`` (the settled state, or None) and
    ``_schedule`` (a prescribed torque schedule, or None) with the kernels' ``_st``,
    ``_sm``."""

    def _ensure_settled(self) -> None:
        if self._z0 is None:
            self.initial_state()

    def stable_step(self) -> float:
        """Largest stable RK4 step (s) from :meth:`spectrum_bound`."""
        return rk4_step_for(self.spectrum_bound())

    def linear_form(self) -> None:
        return None

    def _prepare_schedule(self, times: np.ndarray) -> None:
        if self._schedule is None:
            return
        self._st, self._sm = sampled_schedule(self._schedule, times)

    def _run_arguments(self, times, z0, step) -> tuple[np.ndarray, np.ndarray]:
        """``times`` and ``z0`` as the kernels take them, checked (:meth:`rk4_native`)."""
        times = np.ascontiguousarray(times, dtype=float)
        z0 = np.ascontiguousarray(z0, dtype=float)
        if z0.shape != (self.n_states,):
            raise SimulationError(f"z0 has shape {z0.shape}, expected ({self.n_states},)")
        if not (np.isfinite(step) and step > 0):
            raise SimulationError(f"step = {step!r}: expected a number > 0")
        return times, z0
