"""The rigid-link truth plant (MODEL.md §7.4): a planar chain of rigid round links on
toothed sprockets, the links joined by tension-only compliant bearings, with Hunt-Crossley
contact at the wheels.

Model (choices)
---------------
- **Links.** One strand of ``N = 2 Ns + 2 z`` links, as the ``prototype`` plant. Each link
  is a planar rigid body (centre ``x, y``, rotation ``theta``) of mass ``m_l = pitch *
  m_chain`` and the rotary inertia of a round link about the drive-plane normal: the wire's
  centre-line is a stadium (straight legs ``p - b``, end arcs of radius ``(b + d) / 2``, with
  ``b`` the inner width, :data:`~._multibody_kernel.INNER_WIDTH` ``d``), its mass spread
  evenly along it; a **vertical** link (odd index) lies in the drive plane (polar moment of
  the stadium), a **horizontal** link (even index) across it (moment about its transverse
  axis: only the spread along the link counts).
- **Bearings.** Where two links interlock, the end wire of the horizontal link (in the drive
  plane a circle of radius ``d / 2``, centre ``(p + d) / 2`` from the link centre) sits in
  the end arc of the vertical link (inner radius ``b / 2``, centre ``p / 2 - b / 2`` from its
  centre). The bearing is a tension-only Kelvin-Voigt rod between the two centres:
  ``T = max(k (l - l0) + c l', 0)`` while the wire is on the arc's side of its centre
  (``hooked``; slack otherwise), with the configured ``k = EA / pitch`` and ``c = beta k``
  (the link's elastic stretch lumped in its bearing: the same meaning as in the other
  plants) and ``l0 = (b - d) / 2`` less the take-up. The links turn freely about the
  bearing: a joint articulates by the wire rolling round the arc.
- **Sprocket contact.** Only the horizontal links touch the wheels (the vertical links run
  in the teeth's groove): each of their two end wires, a circle of radius ``d / 2``, against
  the nearest pocket's floor (the seated horizontal link's chord, :func:`seat_angles`; the
  wheel body solid below it), its tooth flanks (arcs about the neighbouring pocket's
  nearest end wire through the seated one, less a clearance of
  :data:`~._multibody_kernel.FLANK_CLEARANCE` ``d``: the path of a wire that swings in on
  its vertical link) or the tooth tips (:data:`~._multibody_kernel.TOOTH_TIP` ``d`` above
  the link centre-line) where the arcs reach that high (where the arcs of a tooth's two
  sides meet lower, as on 7 pockets of ``paper``, the tooth is pointed there), each
  surface offset by the wire radius; the force acts at the contact point on the wire's
  surface
  (so it turns the link). Normal law (Hunt-Crossley, linear stiffness): ``F_n = k_c pen
  (1 + alpha pen')``, never pulling, ``k_c = k``: a normal impact at speed ``v`` rebounds
  with the restitution :func:`restitution` ``(alpha v)`` (about ``1 - 2 alpha v / 3`` for
  ``alpha v << 1``: faster impacts lose more), ``alpha`` chosen (:func:`hunt_crossley_alpha`)
  to give :data:`~._multibody_kernel.RESTITUTION` at
  :data:`~._multibody_kernel.RESTITUTION_SPEED` (assumed, not measured). Regularised
  Coulomb friction ``mu_s = 0.1``, ``tanh(v / 0.1 m/s)`` of the slip at the contact point.
  A wire is tested only against the nearest pocket (each pocket's sector holds its floor,
  both flanks and half of each tip, so this is the whole profile) and only when within
  reach of a sprocket: ``O(N)`` per right-hand side.
- **Troughs, coal, scrapers.** The horizontal links' end wires slide on the decks (the
  vertical links run in the chain channel), with the prototype's deck law and a friction
  coefficient that charges each horizontal link with the dry mass of a vertical one, so the
  friction along a strand is MODEL.md's ``W``. Scrapers and coal ride on the horizontal
  links (a scraper a point mass at a link's centre; the coal of two pitches per horizontal
  link, ramped in at the trough ends, momentum flux neglected, as the prototype).
- **Sprockets, drives, initial state, energy.** As the ``prototype`` plant: rigid wheels
  about fixed centres, droop, torque (or a schedule) or prescribed speed (PD servo, its
  torque the constraint's reaction, reference on absolute time); the chain laid on the
  ideal path, settled with the drives off and extra damping, the take-up (``l0``) set by a
  secant iteration to the configured pretension (settled without friction, so that the
  chain at rest has one tension up to gravity); energy integrals stepped with the state.

State ``z = [x (N), y (N), theta (N), vx (N), vy (N), omega (N), phi_head, phi_tail,
omega_head, omega_tail, E_drive_head, E_drive_tail, D_link, W_trough, W_sprocket,
W_gravity, S_coal, phi_ref_head, phi_ref_tail]`` (SI; link centres and rotations, then the
prototype's tail). The right-hand side and the fixed-step RK4 loop run in numba.
"""

from __future__ import annotations

import functools

import numpy as np
from tqdm.auto import tqdm

from ...errors import SimulationError
from ...model.chain import ChainModel
from ...model.elements import STANDARD_GRAVITY
from . import _multibody_kernel as _kern
from ._drive import DriveForces
from ._loop import (
    SETTLE_REACH_PITCHES,
    LoopPlant,
    loop_config,
    on_contact_points,
    path_box,
    servo_torque,
    settle_on_path,
    settle_take_up,
)
from ._multibody_kernel import (
    _A,
    _AH,
    _ALPHA,
    _AV,
    _BAND,
    _C,
    _CC,
    _CFX,
    _CFY,
    _CT,
    _DMODE,
    _DRH,
    _DRT,
    _G,
    _GH,
    _GT,
    _HC,
    _JH,
    _JT,
    _K,
    _KC,
    _KDH,
    _KDT,
    _KPH,
    _KPT,
    _KT,
    _L0,
    _LOCK,
    _MUC,
    _MUCOAL,
    _MUS,
    _MV,
    _NANCHOR,
    _NENERGY,
    _NPAR,
    _RAMPT,
    _RAMPW,
    _RE,
    _RF,
    _RHO,
    _RSEARCH,
    _RTIP,
    _SPEED,
    _TAH,
    _TAT,
    _TSH,
    _TST,
    _VE,
    _VES,
    _XA,
    _XB,
    _XT,
    _YL,
    _YU,
    _Z,
    _bearing_tensions,
    _contact_forces,
    _rhs,
    _rk4_run,
)
from ._prototype_kernel import _loop_coordinate
from .base import PlantOutputs, TorqueSchedule, register_plant
from .round_link import (
    hunt_crossley_alpha,
    ideal_path_state,
    restitution,
    round_link_inertia,
    seat_angles,
)

__all__ = ["MultibodyPlant", "hunt_crossley_alpha", "restitution", "round_link_inertia",
           "seat_angles"]

#: The settling's RK4 step, as a fraction of :meth:`MultibodyPlant.stable_step`.
SETTLE_STEP = 0.8
#: Steps per period of a link on a wheel contact, ``2 pi sqrt(m_min / 2 k_c)``: the RK4
#: step is capped there so that a meshing impact is resolved (measured on a 54-link loop:
#: 8 steps per period missed the mean torque by 14 %, 10, 12, 16 and 32 agree to 1e-4).
STEPS_PER_CONTACT = 12


@functools.cache
def _hunt_crossley_default() -> float:
    return hunt_crossley_alpha(_kern.RESTITUTION, _kern.RESTITUTION_SPEED)


@register_plant("multibody")
class MultibodyPlant(LoopPlant):
    """Planar chain of rigid links on toothed sprockets (MODEL.md §7.4); see the module
    docstring.

    Parameters
    ----------
    model : ChainModel
        Built from a configuration (``model.config`` is needed); unlumped.
    torque : callable, optional
        Prescribed torques per strand ``torque(t) -> (2,)`` N m (overrides the drives).

    Attributes
    ----------
    n_links : int
        ``N = 2 Ns + 2 z`` links of the loop (even index: horizontal).
    link_dry_mass : ndarray, shape (N,), kg
        Chain and scraper mass of each link.
    link_inertia : ndarray, shape (N,), kg m^2
    polygon_radius : float, m
        Radius ``R_q`` of the circle of the seated end wires' centres.
    seat_angles : tuple of float, rad
        ``(psi, chi)`` of :func:`seat_angles`.
    """

    name = "multibody"

    def __init__(self, model: ChainModel, *, torque: TorqueSchedule | None = None) -> None:
        cfg = loop_config(model, "multibody")
        self.model = model
        self.drives = DriveForces(model, torque, allow_speed=True)
        self._schedule = torque
        ch, cv, fr = cfg.chain, cfg.conveyor, cfg.friction
        p, d, zp = ch.pitch, ch.wire_diameter, cfg.sprocket_head.pockets
        b = _kern.INNER_WIDTH * d
        ns = cfg.links_per_strand
        self.pockets = zp
        self.links_per_strand = ns
        self.n_links = nl = 2 * ns + 2 * zp
        self.pitch = p
        self.length = ns * p
        self.radius = zp * p / np.pi
        self.seat_angles = psi, chi = seat_angles(p, d, zp)
        self.polygon_radius = rq = (p + d) / 2 / np.sin(psi)
        rf = rq * np.cos(psi)
        k = ch.axial_stiffness / p
        m_link = p * ch.mass_per_metre
        mdry = np.full(nl, m_link)
        n_scr = max(1, int(round(nl * p / cv.scraper_spacing)))
        if cv.scraper_mass > 0:  # on the horizontal (even) links
            at = 2 * (np.round(np.arange(n_scr) * nl / n_scr / 2).astype(int) % (nl // 2))
            np.add.at(mdry, at, cv.scraper_mass / ch.strands)
        self.link_dry_mass = mdry
        horiz = np.arange(nl) % 2 == 0
        self.link_inertia = np.where(
            horiz, round_link_inertia(m_link, p, d, b, in_plane=False),
            round_link_inertia(m_link, p, d, b, in_plane=True))
        kt = m_link * _kern.DECK_FREQUENCY**2
        par = np.zeros(_NPAR)
        par[_K], par[_C] = k, ch.damping_time * k
        par[_L0] = (b - d) / 2 - cv.pretension / k
        par[_G] = STANDARD_GRAVITY
        par[_KC], par[_CC] = k, 0.0
        par[_HC] = _hunt_crossley_default()
        par[_MUS], par[_VES] = _kern.SPROCKET_FRICTION, _kern.SPROCKET_SLIP_SPEED
        par[_KT], par[_CT] = kt, 2 * _kern.DECK_DAMPING * np.sqrt(kt * m_link)
        par[_VE] = fr.regularisation_speed
        par[_AH], par[_AV], par[_RE] = (p + d) / 2, (p - b) / 2, d / 2
        par[_RF], par[_RTIP] = rf, rf + (_kern.TOOTH_TIP + 0.5) * d
        par[_A] = par[_AH]
        par[_Z] = zp
        # flanks: arcs about the neighbouring pocket's nearest end wire, through the seated
        # end wire less the clearance (the path of a wire that swings in on its vertical link)
        nb = 2 * np.pi / zp - psi
        par[_CFX], par[_CFY] = rq * np.sin(nb), rq * np.cos(nb)
        par[_RHO] = p - d - _kern.FLANK_CLEARANCE * d
        par[_XT] = self.length
        par[_JH] = cfg.sprocket_head.inertia / ch.strands
        par[_JT] = cfg.sprocket_tail.inertia / ch.strands
        par[_XA], par[_XB], par[_RAMPW] = p / 2, self.length - p / 2, p / 4
        par[_YU], par[_YL], par[_BAND] = rf, -rf, rf
        par[_MUC], par[_MUCOAL], par[_MV] = fr.chain_trough, fr.coal_trough, m_link
        par[_RSEARCH] = (par[_RTIP] + par[_RE]) / np.cos(np.pi / zp)
        dm = model.drive
        par[_DMODE] = {"droop": 0.0, "torque": 1.0 if torque is None else 2.0,
                       "speed": 3.0}[self.drives.mode]
        wb = _kern.SPEED_SERVO_BANDWIDTH
        j_eff = np.array([par[_JH], par[_JT]]) + np.pi * self.radius**3 * ch.mass_per_metre
        par[_KPH], par[_KPT] = j_eff * wb**2
        par[_KDH], par[_KDT] = 2 * _kern.SPEED_SERVO_DAMPING * j_eff * wb
        par[_SPEED], par[_RAMPT] = dm.speed, dm.ramp_time
        par[_GH], par[_GT] = dm.gain
        par[_DRH], par[_DRT] = dm.driven.astype(float)
        par[_TSH], par[_TST] = dm.torque_steady * dm.driven
        par[_TAH], par[_TAT] = dm.torque_accel * dm.driven
        par[_ALPHA] = 200.0
        self._par = par
        # coal per horizontal link (two pitches) along the face, x = distance from the head
        if cfg.load.profile:
            xs, kg = (np.array(v, dtype=float) for v in zip(*cfg.load.profile))
        else:
            xs, kg = np.array([0.0]), np.array([cfg.load.coal_per_metre])
        self._cx, self._cm = xs, 2 * p * kg / ch.strands
        self._st = np.zeros(2)
        self._sm = np.zeros((2, 2))
        self._z0: np.ndarray | None = None
        self._box: tuple[np.ndarray, np.ndarray] | None = None
        self._reach = SETTLE_REACH_PITCHES * p

    # ------------------------------------------------------------------ protocol
    @property
    def n_states(self) -> int:
        """``6 N + 4`` mechanical states, 7 energy integrals and the two servo references."""
        return 6 * self.n_links + 4 + _NENERGY + _NANCHOR

    @property
    def rest_length(self) -> float:
        """Bearing rest length ``l0`` (m) set by the take-up (settles the chain if needed)."""
        self._ensure_settled()
        return float(self._par[_L0])

    def _ideal_state(self) -> np.ndarray:
        """The links on the ideal path (:func:`.round_link.ideal_path_state`)."""
        return ideal_path_state(self.links_per_strand, self.pockets, self.length,
                                self.seat_angles, self.polygon_radius, self._par[_RF],
                                self.n_states)

    def _run(self, times, z, h, out, par) -> bool:
        return _rk4_run(times, z, h, out, par, self.link_dry_mass, self.link_inertia,
                        self._cx, self._cm, self._st, self._sm)

    def _settle(self, z: np.ndarray, duration: float) -> np.ndarray:
        par = self._par.copy()
        par[_LOCK] = 1.0
        par[_MUS] = par[_MUC] = par[_MUCOAL] = 0.0  # frictionless: one tension at rest
        out = np.empty((2, z.size))
        nl = self.n_links

        def run(h):
            return out[-1] if self._run(np.array([0.0, duration]), z, h, out, par) else None

        zs = settle_on_path(run, SETTLE_STEP * self.stable_step(), n=nl,
                            box=self._path_box(), reach=self._reach, name="multibody").copy()
        zs[3 * nl:6 * nl] = 0.0
        zs[6 * nl + 2:] = 0.0
        zs[6 * nl + 4 + _NENERGY:] = zs[6 * nl:6 * nl + 2]  # the servo reference at t = 0
        return zs

    def _mean_static_tension(self, z: np.ndarray) -> float:
        return float(np.mean(_bearing_tensions(z, self._par, self.n_links)))

    def _path_box(self) -> tuple[np.ndarray, np.ndarray]:
        """The ideal path's bounding box of the link centres (cached)."""
        if self._box is None:
            self._box = path_box(self._ideal_state(), self.n_links)
        return self._box

    def initial_state(self) -> np.ndarray:
        """The chain wrapped on both sprockets at the pretension, settled at rest (drives
        off, extra damping, 0.06 s per try; the take-up by a secant iteration on the mean
        bearing tension). Cached; the first call also compiles the kernels (cached on
        disk)."""
        if self._z0 is not None:
            return self._z0.copy()
        z = settle_take_up(self._ideal_state(), self._par, rest_index=_L0,
                           stiffness=self._par[_K], target=self.model.table.pretension,
                           settle=self._settle, mean_tension=self._mean_static_tension)
        self._z0 = z
        return z.copy()

    def rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        """``dz/dt`` (Python-callable wrapper of the numba kernel)."""
        self._ensure_settled()
        z = np.ascontiguousarray(z, dtype=float)
        dz = np.empty_like(z)
        self._prepare_schedule(np.array([0.0, max(float(t), 1e-9)]))
        _rhs(float(t), z, dz, self._par, self.link_dry_mass, self.link_inertia, self._cx,
             self._cm, self._st, self._sm)
        return dz

    @property
    def jacobian(self):
        """Not available: raises :class:`~chaintension.errors.SimulationError` as soon as a
        solver asks for it (a property, so that ``bdf``/``radau`` fail before they start)."""
        raise SimulationError("bdf/radau not supported for the multibody plant, use rk4")

    def spectrum_bound(self) -> np.ndarray:
        """Eigenvalue estimates bounding the linearised spectrum, 1/s.

        Translation of a link between two bearings, on the floor and the deck:
        ``omega**2 <= (4 k + 2 k_c + k_t) / m_min``; rotation of a seated horizontal link
        (both end wires on the floor, the bearings at the wrap's bend ``pi / z``):
        ``(2 k_c + 2 k_t + 2 k sin(pi / z)**2) a_h**2 / I_min``; both sampled with twice the
        bearings' damping time (a link between two bearings) as in
        :func:`chaintension.model.modes.damped_spectrum_bound`.
        The Hunt-Crossley damping ``alpha F`` of a contact carrying the floor reaction of
        the largest tension, ``F = T_max sin(pi / z)``, on both end wires adds the roots of
        ``m s**2 + 2 alpha F s + 2 k_c``;
        the real extras are the friction regularisations' slopes, the deck damping and the
        drives. Checked against the eigenvalues of a finite-difference Jacobian at rest
        (``tests/unit/test_multibody.py``).
        """
        par = self._par
        m = float(self.link_dry_mass.min())
        inertia = float(self.link_inertia.min())
        k, kc, kt = par[_K], par[_KC], par[_KT]
        t_max = 1.25 * max(float(np.max(np.abs(self.model.steady_state().tension))),
                           self.model.table.pretension)
        beta = 2 * par[_C] / k  # a link between two bearings
        wmax = max(np.sqrt((4 * k + 2 * kc + kt) / m),
                   np.sqrt((2 * kc + 2 * kt + 2 * k * np.sin(np.pi / self.pockets) ** 2)
                           * par[_AH] ** 2 / inertia))
        w = np.linspace(0.0, wmax, 200)
        re = -beta * w**2 / 2
        im = w * np.sqrt(np.clip(1 - (beta * w / 2) ** 2, 0.0, None))
        over = beta * w / 2 > 1
        root = np.sqrt(np.clip((beta * w / 2) ** 2 - 1, 0.0, None)) * w
        lam = np.concatenate([re + 1j * im, np.where(over, re - root, re - 1j * im)])
        f_n = t_max * np.sin(np.pi / self.pockets)
        c_hc = 2 * (par[_HC] * f_n + par[_CC])
        hc = np.roots([m, c_hc, 2 * kc]).astype(complex)
        extra = [2 * max(par[_MUC], par[_MUCOAL]) * par[_G] / par[_VE],
                 par[_MUS] * f_n / (par[_VES] * m), par[_CT] / m,
                 par[_MUS] * f_n * par[_RE] ** 2 / (par[_VES] * inertia),
                 (par[_GH] + 1e-30) / par[_JH], (par[_GT] + 1e-30) / par[_JT]]
        if par[_DMODE] == 3.0:
            extra += [par[_KDH] / par[_JH], par[_KDT] / par[_JT]]
        w_sp = np.sqrt((self.pockets + 1) * kc * self.polygon_radius**2
                       / min(par[_JH], par[_JT]))
        servo = ([1j * np.sqrt(par[_KPH] / par[_JH]), 1j * np.sqrt(par[_KPT] / par[_JT])]
                 if par[_DMODE] == 3.0 else [])
        return np.concatenate([lam, hc, -np.abs(np.array(extra)), [1j * w_sp], servo])

    @property
    def max_step(self) -> float:
        """The step cap (s) that resolves a wheel contact (:data:`STEPS_PER_CONTACT`)."""
        m = float(self.link_dry_mass.min())
        return 2 * np.pi * np.sqrt(m / (2 * self._par[_KC])) / STEPS_PER_CONTACT

    def rk4_native(self, times: np.ndarray, *, z0: np.ndarray, step: float,
                   progress: bool = False) -> np.ndarray:
        """Fixed-step RK4 in numba from ``z0``; the states at ``times``, shape (T, n_states).

        Each sample interval is cut into equal steps no longer than ``step`` nor than
        :attr:`max_step` (impacts resolved); a torque schedule is sampled at ``times`` and
        interpolated linearly in between.

        Raises
        ------
        SimulationError
            On a wrong ``z0`` or ``step``, or if the state becomes non-finite.
        """
        times, z0 = self._run_arguments(times, z0, step)
        self._ensure_settled()
        self._prepare_schedule(times)
        out = np.empty((times.size, z0.size))
        out[0] = z0
        chunk = max(1, int(np.ceil(0.1 / max(float(np.mean(np.diff(times))), 1e-12))))
        span = float(times[-1] - times[0])
        with tqdm(total=span, disable=not progress, delay=2.0, mininterval=1.0,
                  desc="multibody/rk4", unit="s sim") as bar:
            for a in range(0, times.size - 1, chunk):
                b = min(a + chunk, times.size - 1)
                if not self._run(times[a:b + 1], out[a], min(float(step), self.max_step),
                                 out[a:b + 1], self._par):
                    raise SimulationError("multibody rk4: the solution blew up (non-finite "
                                          "state); try a smaller step")
                bar.update(float(times[b] - times[a]))
        return out

    # ------------------------------------------------------------------ outputs
    def links(self, states: np.ndarray) -> tuple[np.ndarray, ...]:
        """Link centres, rotations and their rates ``x, y, theta, vx, vy, omega``, each
        shape (T, N)."""
        nl = self.n_links
        s = np.atleast_2d(states)
        return tuple(s[:, q * nl:(q + 1) * nl] for q in range(6))

    def bearing_tension(self, states: np.ndarray) -> np.ndarray:
        """Tension of every bearing ``i`` (link ``i`` to link ``i + 1``), N, shape (T, N)."""
        self._ensure_settled()
        s = np.atleast_2d(states)
        return np.stack([_bearing_tensions(np.ascontiguousarray(r), self._par, self.n_links)
                         for r in s])

    def link_tension(self, states: np.ndarray) -> np.ndarray:
        """Tension of every link ``i``: the mean of its two bearings, N, shape (T, N)."""
        tb = self.bearing_tension(states)
        return (tb + np.roll(tb, 1, 1)) / 2

    def pitch_points(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pitch point ``i`` (the back of link ``i``: the inner end of the vertical link at
        bearing ``i - 1``), m, ``x, y`` each shape (T, N)."""
        x, y, th, _, _, _ = self.links(states)
        odd = np.arange(self.n_links) % 2 == 1
        h = self.pitch / 2
        # vertical link i: its back end; horizontal link i: the front end of link i - 1
        xb = np.where(odd, x - h * np.cos(th), np.roll(x + h * np.cos(th), 1, 1))
        yb = np.where(odd, y - h * np.sin(th), np.roll(y + h * np.sin(th), 1, 1))
        return xb, yb

    def link_position(self, states: np.ndarray) -> np.ndarray:
        """Distance along the loop (m, from the head's departure point) of every link's
        centre, shape (T, N)."""
        x, y = self.links(states)[:2]
        return _loop_coordinate(x, y, self.length, self.radius, np.pi * self.radius)[0]

    def outputs(self, times: np.ndarray, states: np.ndarray) -> PlantOutputs:
        """Bearing tension interpolated along the loop at the model's contact points,
        tangential link speed at its element positions (sprocket elements: ``R omega``),
        sprocket speeds and drive torques."""
        loop = 2 * self.length + 2 * np.pi * self.radius
        x, y, _, vx, vy, _ = self.links(states)
        tb = self.bearing_tension(states)
        xb, yb = self.pitch_points(states)
        wrap = np.pi * self.radius
        s_b = _loop_coordinate(np.roll(xb, -1, 1), np.roll(yb, -1, 1), self.length,
                               self.radius, wrap)[0]
        s_c, tx, ty = _loop_coordinate(x, y, self.length, self.radius, wrap)
        tension, vel = on_contact_points(self.model, loop, s_b, tb, s_c, vx * tx + vy * ty)
        nl = self.n_links
        omega = np.atleast_2d(states)[:, 6 * nl + 2:6 * nl + 4]
        vel[:, self.model.sprocket_rows()] = omega * self.radius
        return PlantOutputs(tension=tension, velocity=vel, speed=omega,
                            torque=self.drive_torque(times, states))

    def drive_torque(self, times: np.ndarray, states: np.ndarray) -> np.ndarray:
        """Drive torques per strand (N m, shape (T, 2)); for prescribed-speed drives the
        servo's reaction."""
        nl = self.n_links
        s = np.atleast_2d(states)
        omega = s[:, 6 * nl + 2:6 * nl + 4]
        if self.drives.mode != "speed":
            return self.drives.torque(times, omega)
        par = self._par
        return servo_torque(self.model.drive, times, s[:, 6 * nl:6 * nl + 2], omega,
                            s[:, 6 * nl + 4 + _NENERGY:6 * nl + 6 + _NENERGY],
                            np.array([par[_KPH], par[_KPT]]), np.array([par[_KDH], par[_KDT]]))

    def extra_outputs(self, times: np.ndarray, states: np.ndarray) -> dict:
        """The chain path (pitch points) and the sprocket contact force on every link, for
        the result file: ``joint_x``, ``joint_y`` (m), ``contact_force_x``,
        ``contact_force_y`` (N), each shape (T, N)."""
        self._ensure_settled()
        xb, yb = self.pitch_points(states)
        f = np.stack([_contact_forces(np.ascontiguousarray(z), self._par, self.n_links)
                      for z in np.atleast_2d(states)])
        return {"joint_x": (xb, "m"), "joint_y": (yb, "m"),
                "contact_force_x": (f[:, :, 0], "N"), "contact_force_y": (f[:, :, 1], "N")}

    def energy(self, states: np.ndarray) -> dict[str, np.ndarray]:
        """Energy terms along a run, J, each shape (T,): ``kinetic`` (links with their coal,
        rotation included, and sprockets), ``elastic`` (bearings), and the integrals
        ``drive``, ``link_damping``, ``trough``, ``sprocket`` (work absorbed by the wheel
        contacts), ``gravity`` and ``coal``. Balance: ``drive + gravity + coal =
        d(kinetic + elastic) + link_damping + trough + sprocket``."""
        self._ensure_settled()
        nl = self.n_links
        par = self._par
        s = np.atleast_2d(states)
        x, y, th, vx, vy, om = self.links(s)
        w = np.clip((x - par[_XA]) / par[_RAMPW], 0, 1) * np.clip(
            (par[_XB] - x) / par[_RAMPW], 0, 1)
        w = np.where((x > par[_XA]) & (x < par[_XB]), w, 0.0)
        cval = np.interp(x, self._cx, self._cm)
        horiz = np.arange(nl) % 2 == 0
        m = self.link_dry_mass + np.where((y > 0) & horiz, w * cval, 0.0)
        ws = s[:, 6 * nl + 2:6 * nl + 4]
        kin = 0.5 * np.sum(m * (vx**2 + vy**2) + self.link_inertia * om**2, 1) + 0.5 * (
            par[_JH] * ws[:, 0] ** 2 + par[_JT] * ws[:, 1] ** 2)
        el = np.empty(len(s))
        for r, z in enumerate(s):
            e = self._bearing_stretch(z)
            el[r] = 0.5 * par[_K] * np.sum(e**2)
        acc = s[:, 6 * nl + 4:6 * nl + 4 + _NENERGY]
        return {"kinetic": kin, "elastic": el, "drive": acc[:, 0] + acc[:, 1],
                "link_damping": acc[:, 2], "trough": acc[:, 3], "sprocket": acc[:, 4],
                "gravity": acc[:, 5], "coal": acc[:, 6]}

    def _bearing_stretch(self, z: np.ndarray) -> np.ndarray:
        """Elastic stretch ``max(l - l0, 0)`` of every hooked bearing (m), shape (N,)."""
        nl, par = self.n_links, self._par
        x, y, th = z[:nl], z[nl:2 * nl], z[2 * nl:3 * nl]
        c, s = np.cos(th), np.sin(th)
        even = np.arange(nl) % 2 == 0
        ai = np.where(even, par[_AH], par[_AV])
        aj = -np.roll(np.where(even, par[_AH], par[_AV]), -1)
        cj, sj = np.roll(c, -1), np.roll(s, -1)
        gx = np.roll(x, -1) + aj * cj - x - ai * c
        gy = np.roll(y, -1) + aj * sj - y - ai * s
        evx, evy = np.where(even, cj, c), np.where(even, sj, s)
        hooked = gx * evx + gy * evy > 0
        return np.where(hooked, np.maximum(np.hypot(gx, gy) - par[_L0], 0.0), 0.0)

    def loop_snapshot(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """The chain at one instant, for :func:`chaintension.plot.plot_loop`: ``x``, ``y``
        pitch points (m, shape (N,)), ``tension`` of link ``i`` (pitch point ``i`` to
        ``i + 1``; N), ``contact_force`` of the sprockets on each link (N, shape (N, 2)) and
        ``sprockets`` (centres, angles, polygon radius, pockets)."""
        state = np.asarray(state, dtype=float)
        if state.shape != (self.n_states,):
            raise SimulationError(f"state has shape {state.shape}, expected ({self.n_states},)")
        xb, yb = self.pitch_points(state)
        nl = self.n_links
        return {"x": xb[0], "y": yb[0], "tension": self.link_tension(state)[0],
                "contact_force": _contact_forces(state, self._par, nl),
                "sprockets": {"centre": np.array([[0.0, 0.0], [self.length, 0.0]]),
                              "angle": state[6 * nl:6 * nl + 2].copy(),
                              "radius": float(self.polygon_radius),
                              "pockets": int(self.pockets)}}
