"""The virtual-prototype truth plant (MODEL.md §7.3): a planar multibody chain on toothed
sprockets with penalty contact.

Model (choices)
---------------
- **Chain.** One strand of ``N = 2 Ns + 2 z`` links (``Ns = round(centre_distance / pitch)``
  per straight strand and ``z`` per half wrap, so the loop length is MODEL.md's
  ``2 Ns p + 2 pi R`` with ``R = z p / pi``). Every link joint (pitch point) is a point mass
  in the vertical plane; the links are massless tension-only Kelvin springs of the
  configured ``k = EA / pitch`` and ``c = beta k``:
  ``T = max(k (l - l0) + c l', 0)``. A link's own mass (``pitch * m_chain``) is lumped at
  its leading joint. Why point masses: the rotary inertia of a 0.152 m link about its
  centre (``m p**2 / 12`` ~ 0.014 kg m^2) stores a negligible share of the energy in
  longitudinal motion, and a stiff joint between two bodies per link would raise the
  highest eigenvalue (so the RK4 step cost) without changing the tension.
- **Scrapers.** ``n_s = round(loop / spacing)`` scrapers of ``scraper_mass / strands`` each
  at equally spaced joints (discrete, not smeared as in MODEL.md §3).
- **Coal.** A field on the carrying trough: a joint on the upper trough carries
  ``pitch * coal(x) / strands`` kg (``x`` = distance from the head), ramped in over a
  quarter pitch at each trough end. It adds to the joint's inertia, weight and trough
  friction. The coal rides with the chain (the momentum flux of loading and discharge is
  neglected; its power ``m' |v|**2 / 2`` is booked separately in the energy balance).
- **Sprockets.** Rigid wheels turning about fixed centres, head at ``(0, 0)``, tail at
  ``(Ns p, 0)``; ``J = inertia / strands`` each. Seated joints form a regular ``2z``-gon of
  circumradius ``R_j = p / (2 sin(pi / 2z))``; one revolution passes ``2z`` links, so the
  mean chain speed is ``z p omega / pi = R omega`` (MODEL.md's effective radius). Each of
  the ``z`` pockets seats one horizontal link: a flat floor (the chord of the ``2z``-gon,
  joint centre-line at ``r_f = R_j cos(pi / 2z)``, i.e. physical floor ``d / 2`` lower;
  the wheel body is solid below the floor line), tooth tips ``d`` above the joint
  centre-line (tooth height 1.5 d above the floor) and tooth flanks that are arcs of radius
  ``p - 0.1 d`` about the nearest seat of the neighbouring pocket: the path of a joint
  that swings in (or out) about its already seated neighbour, less a clearance of 0.1 d,
  so that the chain engages and leaves without riding on the teeth (straight flanks
  perpendicular to the floor caught the entering joints on the tips and jammed the loop).
  The vertical links pass over the teeth in the groove and only touch through the joints.
- **Contact.** Joint against floor, flank or tooth tip: penalty law, normal force
  ``max(k_c pen + c_c pen', 0)`` with ``k_c = k`` (so contact compliance stays below the
  0.04 mm elastic stretch of a link at pretension) and ``c_c`` at 0.2 of critical for
  one link mass, regularised Coulomb friction ``mu_s = 0.1`` (steel on steel) with
  ``tanh(v / 0.1 m/s)``. A joint is tested against the nearest pocket (by angle) only,
  and only when within reach of a sprocket: ``O(N)`` per right-hand side.
- **Troughs.** The carrying strand slides on a deck at ``y = r_f`` (the top chord), the
  return strand on a deck at ``y = -r_f``, both from ``x = p / 4`` to ``Ns p - p / 4``
  (full support from ``p / 2``): penalty normal contact (``k_t`` with a 2000 rad/s
  bounce frequency per link mass, half-critical damping) and regularised Coulomb friction
  ``(mu_chain m_dry + mu_coal m_coal) / m * N tanh(v_x / v_eps)``, which at rest on the deck
  is MODEL.md's ``W``. Gravity ``-y``.
- **Travel.** Joints are numbered from the head's bottom departure point along the return
  strand (``+x``), round the tail, back along the carrying strand (``-x``) and round the
  head; both sprockets turn counter-clockwise (``omega > 0`` drives forward).
- **Drives.** Droop ``M = gain (omega_sync(t) - omega)`` per strand with the ramp of
  :class:`~chaintension.model.drives.DriveModel`, or prescribed torque (configured, or a
  ``torque`` schedule, linearly interpolated between the output samples inside the kernel).
- **Initial state.** The chain laid on the ideal path (strands flat, ``2z``-gon wraps) at
  the pretension, then settled with the drives off, extra viscous damping on joints and
  sprockets (the sprockets free to turn, so both strands equalise); the take-up (link
  rest length ``l0``) is set by a secant iteration until the mean link tension at rest is
  the configured pretension (to 0.5 %).
- **Known consequence.** In running the mean link tension is about 10 kN above the rest
  pretension on the ``paper`` preset, independent of speed and of the pretension: driven
  joints ride up the flank arcs and the strand ends follow the polygon, which on average
  lengthens the path by about 1 mm against the flat rest phase (loop stiffness
  ``k / N`` ~ 8 MN/m). The tension profile's shape (slopes, drops at the sprockets)
  follows MODEL.md §6.
- **Scenarios.** ``[[scenario]]`` events (:mod:`chaintension.simulation.plants.events`)
  change the parameters between the RK4 loop's calls, at the first sample at or after
  their time: ``chain_break`` (the link whose midpoint is nearest the contact point's
  position at that moment carries nothing from then on: it moves with the chain),
  ``jam`` and ``coal_heap`` (the deck friction of the joints within the stretch, a fixed
  place on one deck, ``factor`` times; one at a time; the heap's mass is not added, as
  on the lumped plant), ``pretension_loss`` (the link rest length grows so that the
  pretension falls at the rate; steps every 5 ms), ``unequal_speeds`` (the tail droop
  drive's synchronous speed times the factor) and ``load_profile`` (the coal field).
- **Limitations.** Equal pockets on head and tail; no link bending stiffness or
  compression (slack links pass through each other); coal momentum flux neglected.

State ``z = [x (N), y (N), vx (N), vy (N), phi_head, phi_tail, omega_head, omega_tail,
E_drive_head, E_drive_tail, D_link, W_trough, W_sprocket, W_gravity, S_coal,
phi_ref_head, phi_ref_tail]`` (SI); the seven after the sprockets are energy integrals (J)
stepped with the state, for the energy balance (:meth:`PrototypePlant.energy`); the last
two are constant: the prescribed-speed servo's reference angles at ``t = 0`` (rad), set to
the settled sprocket angles by :meth:`PrototypePlant.initial_state`. The reference is
``phi_ref + angle(t)`` on absolute time, so a run cut into blocks (each started from the
last state of the one before) follows the same reference as one run in memory. The
right-hand side and the whole fixed-step RK4 loop run in numba (:meth:`PrototypePlant.rk4_native`).
"""

from __future__ import annotations

import numpy as np
from tqdm.auto import tqdm

from ...errors import SimulationError
from ...model.chain import ChainModel
from ...model.elements import STANDARD_GRAVITY
from . import _prototype_kernel as _kern  # contact and drive constants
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
from ._prototype_events import _ScenarioParameters
from ._prototype_kernel import (  # the parameter layout and the kernels
    _A,
    _ALPHA,
    _BAND,
    _BRK,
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
    _JF,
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
    _NANCHOR,
    _NENERGY,
    _NPAR,
    _RAMPT,
    _RAMPW,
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
    _contact_forces,
    _loop_coordinate,
    _rhs,
    _rk4_run,
)
from .base import PlantOutputs, TorqueSchedule, register_plant
from .events import plant_events

__all__ = ["PrototypePlant", "N_ENERGY"]

#: Number of energy integrals appended to the state.
N_ENERGY = _NENERGY

@register_plant("prototype")
class PrototypePlant(_ScenarioParameters, LoopPlant):
    """Planar multibody chain on toothed sprockets (MODEL.md §7.3); see the module docstring.

    Parameters
    ----------
    model : ChainModel
        Built from a configuration (``model.config`` is needed); unlumped.
    torque : callable, optional
        Prescribed torques per strand ``torque(t) -> (2,)`` N m (overrides the drives).

    Attributes
    ----------
    n_joints : int
        ``N = 2 Ns + 2 z`` joints (= links) of the loop.
    joint_dry_mass : ndarray, shape (N,), kg
        Chain and scraper mass of each joint.
    rest_length : float, m
        Link rest length ``l0`` after the take-up was set.
    polygon_radius : float, m
        Circumradius ``R_j`` of the seated joints' ``2z``-gon.
    """

    name = "prototype"

    def __init__(self, model: ChainModel, *, torque: TorqueSchedule | None = None) -> None:
        cfg = loop_config(model, "prototype")
        self.model = model
        self.drives = DriveForces(model, torque, allow_speed=True)
        self._schedule = torque
        ch, cv, fr = cfg.chain, cfg.conveyor, cfg.friction
        p, d, zp = ch.pitch, ch.wire_diameter, cfg.sprocket_head.pockets
        ns = cfg.links_per_strand
        self.pockets = zp
        self.links_per_strand = ns
        self.n_joints = nj = 2 * ns + 2 * zp
        self.pitch = p
        self.length = ns * p
        self.radius = zp * p / np.pi
        self.polygon_radius = rj = p / (2 * np.sin(np.pi / (2 * zp)))
        rf = rj * np.cos(np.pi / (2 * zp))
        k = ch.axial_stiffness / p
        # masses: link at its leading joint, scrapers at equal spacing
        mdry = np.full(nj, p * ch.mass_per_metre)
        n_scr = max(1, int(round(nj * p / cv.scraper_spacing)))
        if cv.scraper_mass > 0:
            mdry[np.round(np.arange(n_scr) * nj / n_scr).astype(int) % nj] += (
                cv.scraper_mass / ch.strands)
        self.joint_dry_mass = mdry
        m_link = p * ch.mass_per_metre
        kt = m_link * _kern.DECK_FREQUENCY**2
        par = np.zeros(_NPAR)
        par[_K], par[_C] = k, ch.damping_time * k
        par[_L0] = p - cv.pretension / k
        par[_G] = STANDARD_GRAVITY
        par[_KC] = k
        par[_CC] = 2 * _kern.CONTACT_DAMPING * np.sqrt(k * m_link)
        par[_MUS], par[_VES] = _kern.SPROCKET_FRICTION, _kern.SPROCKET_SLIP_SPEED
        par[_KT], par[_CT] = kt, 2 * _kern.DECK_DAMPING * np.sqrt(kt * m_link)
        par[_VE] = fr.regularisation_speed
        par[_RF], par[_RTIP] = rf, rf + _kern.TOOTH_TIP * d
        par[_A] = p / 2 + _kern.FLANK_CLEARANCE * d
        par[_Z] = zp
        dl = np.pi / (2 * zp)
        par[_CFX], par[_CFY] = rj * np.sin(3 * dl), rj * np.cos(3 * dl)
        par[_RHO] = p - 2 * _kern.FLANK_CLEARANCE * d
        par[_XT] = self.length
        par[_JH] = cfg.sprocket_head.inertia / ch.strands
        par[_JT] = cfg.sprocket_tail.inertia / ch.strands
        par[_XA], par[_XB], par[_RAMPW] = p / 2, self.length - p / 2, p / 4
        par[_YU], par[_YL], par[_BAND] = rf, -rf, rf
        par[_MUC], par[_MUCOAL] = fr.chain_trough, fr.coal_trough
        par[_RSEARCH] = par[_RTIP] / np.cos(np.pi / zp)
        dm = model.drive
        par[_DMODE] = {"droop": 0.0, "torque": 1.0 if torque is None else 2.0,
                       "speed": 3.0}[self.drives.mode]
        # prescribed speed: PD servo of bandwidth _kern.SPEED_SERVO_BANDWIDTH on each sprocket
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
        par[_BRK], par[_JF] = -1.0, 1.0
        self._par = par
        self.events = plant_events(model)
        self._break_link: int | None = None
        self._l0_set: float | None = None
        # coal per joint along the face (x = distance from the head)
        if cfg.load.profile:
            xs, kg = (np.array(v, dtype=float) for v in zip(*cfg.load.profile))
        else:
            xs, kg = np.array([0.0]), np.array([cfg.load.coal_per_metre])
        self._cx, self._cm = xs, p * kg / ch.strands
        self._st = np.zeros(2)
        self._sm = np.zeros((2, 2))
        self._z0: np.ndarray | None = None
        self._box: tuple[np.ndarray, np.ndarray] | None = None

    # ------------------------------------------------------------------ protocol
    @property
    def n_states(self) -> int:
        """``4 N + 4`` mechanical states, :data:`N_ENERGY` energy integrals and the two
        servo reference angles."""
        return 4 * self.n_joints + 4 + N_ENERGY + _NANCHOR

    @property
    def rest_length(self) -> float:
        """Link rest length ``l0`` (m) set by the take-up (settles the chain if needed)."""
        self._ensure_settled()
        return float(self._par[_L0])

    def _ideal_state(self) -> np.ndarray:
        """Joints on the ideal path (flat strands, ``2z``-gon wraps); sprockets phased so
        their pockets hold the even-numbered links."""
        ns, zp, p, L = self.links_per_strand, self.pockets, self.pitch, self.length
        rj, rf = self.polygon_radius, self._par[_RF]
        dl = np.pi / (2 * zp)
        k = np.arange(ns)
        j = np.arange(zp)
        ret = np.stack([p / 2 + k * p, np.full(ns, -rf)], 1)
        ang_t = -np.pi / 2 + dl + 2 * dl * j
        tail = np.stack([L + rj * np.cos(ang_t), rj * np.sin(ang_t)], 1)
        car = np.stack([L - p / 2 - k * p, np.full(ns, rf)], 1)
        ang_h = np.pi / 2 + dl + 2 * dl * j
        head = np.stack([rj * np.cos(ang_h), rj * np.sin(ang_h)], 1)
        xy = np.concatenate([ret, tail, car, head])
        nj = self.n_joints
        z = np.zeros(self.n_states)
        z[:nj], z[nj:2 * nj] = xy[:, 0], xy[:, 1]
        # pockets hold the even links: links ns - 1 .. ns + zp - 1 lie on the tail and
        # 2 ns + zp - 1 .. 2 ns + 2 zp - 1 on the head; phase = an even link's mid-angle
        for q, (first, cx0) in enumerate(((2 * ns + zp - 1, 0.0), (ns - 1, L))):
            i = first + (first % 2)  # first even link with both joints on the wrap
            a = xy[i]
            b = xy[(i + 1) % nj]
            z[4 * nj + q] = np.arctan2((a[1] + b[1]) / 2, (a[0] + b[0]) / 2 - cx0)
        return z

    def _settle(self, z: np.ndarray, duration: float) -> np.ndarray:
        par = self._par.copy()
        par[_LOCK] = 1.0
        times = np.array([0.0, duration])
        out = np.empty((2, z.size))
        nj = self.n_joints

        def run(h):
            ok = _rk4_run(times, z, h, out, par, self.joint_dry_mass, self._cx, self._cm,
                          self._st, self._sm)
            return out[-1] if ok else None

        if self._box is None:
            self._box = path_box(self._ideal_state(), nj)
        zs = settle_on_path(run, 0.8 * self.stable_step(), n=nj, box=self._box,
                            reach=SETTLE_REACH_PITCHES * self.pitch, name="prototype").copy()
        zs[2 * nj:4 * nj] = 0.0
        zs[4 * nj + 2:] = 0.0
        zs[4 * nj + 4 + N_ENERGY:] = zs[4 * nj:4 * nj + 2]  # the servo reference at t = 0
        return zs

    def _mean_static_tension(self, z: np.ndarray) -> float:
        nj = self.n_joints
        x, y = z[:nj], z[nj:2 * nj]
        ln = np.hypot(np.roll(x, -1) - x, np.roll(y, -1) - y)
        return float(np.mean(np.maximum(self._par[_K] * (ln - self._par[_L0]), 0.0)))

    def initial_state(self) -> np.ndarray:
        """The chain wrapped on both sprockets at the pretension, settled at rest.

        Settles with the drives off and extra viscous damping (0.06 s per try) and sets the
        take-up (link rest length) by a secant iteration on the mean link tension.
        Cached; the first call also compiles the numba kernels (cached on disk).
        """
        if self._z0 is not None:
            return self._z0.copy()
        z = settle_take_up(self._ideal_state(), self._par, rest_index=_L0,
                           stiffness=self._par[_K], target=self.model.table.pretension,
                           settle=self._settle, mean_tension=self._mean_static_tension)
        self._z0 = z
        self._l0_set = float(self._par[_L0])
        return z.copy()

    def rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        """``dz/dt`` (Python-callable wrapper of the numba kernel)."""
        self._ensure_settled()
        z = np.ascontiguousarray(z, dtype=float)
        dz = np.empty_like(z)
        self._prepare_schedule(np.array([0.0, max(float(t), 1e-9)]))
        _rhs(float(t), z, dz, self._par, self.joint_dry_mass, self._cx, self._cm, self._st,
             self._sm)
        return dz

    @property
    def jacobian(self):
        """Not available: raises :class:`~chaintension.errors.SimulationError` as soon as a
        solver asks for it (a property, so that ``bdf``/``radau`` fail before they start)."""
        raise SimulationError("bdf/radau not supported for the prototype, use rk4")

    def spectrum_bound(self) -> np.ndarray:
        """Eigenvalue estimates bounding the linearised spectrum, 1/s.

        A joint between two links and in contact with a pocket floor and flank (or the
        deck) has ``omega**2 <= (4 k + 2 k_c + k_t) / m_min``, sampled with the largest
        damping time of links and contacts as in
        :func:`chaintension.model.modes.damped_spectrum_bound`; the real extras are the friction
        regularisations' slopes, the deck damping and the droop drives' ``gain / J``.
        """
        par = self._par
        m = float(self.joint_dry_mass.min())
        k, kc, kt = par[_K], par[_KC], par[_KT]
        beta = max(par[_C] / k, par[_CC] / kc)
        wmax = np.sqrt((4 * k + 2 * kc + kt) / m)
        w = np.linspace(0.0, wmax, 200)
        re = -beta * w**2 / 2
        im = w * np.sqrt(np.clip(1 - (beta * w / 2) ** 2, 0.0, None))
        over = beta * w / 2 > 1
        root = np.sqrt(np.clip((beta * w / 2) ** 2 - 1, 0.0, None)) * w
        lam = np.concatenate([re + 1j * im, np.where(over, re - root, re - 1j * im)])
        t_max = 1.25 * max(float(np.max(np.abs(self.model.steady_state().tension))),
                           self.model.table.pretension)
        f_n = t_max * np.sin(np.pi / self.pockets)  # floor reaction of a seated joint
        extra = [2 * max(par[_MUC], par[_MUCOAL]) * par[_G] / par[_VE],
                 par[_MUS] * f_n / (par[_VES] * m), par[_CT] / m,
                 (par[_GH] + 1e-30) / par[_JH], (par[_GT] + 1e-30) / par[_JT]]
        if par[_DMODE] == 3.0:
            extra += [par[_KDH] / par[_JH], par[_KDT] / par[_JT]]
        w_sp = np.sqrt((self.pockets + 1) * kc * self.polygon_radius**2
                       / min(par[_JH], par[_JT]))
        servo = ([1j * np.sqrt(par[_KPH] / par[_JH]), 1j * np.sqrt(par[_KPT] / par[_JT])]
                 if par[_DMODE] == 3.0 else [])
        return np.concatenate([lam, -np.abs(np.array(extra)), [1j * w_sp], servo])

    def rk4_native(self, times: np.ndarray, *, z0: np.ndarray, step: float,
                   progress: bool = False) -> np.ndarray:
        """Fixed-step RK4 in numba from ``z0``; the states at ``times``, shape (T, n_states).

        Each sample interval is cut into equal steps no longer than ``step``. A torque
        schedule is sampled at ``times`` and interpolated linearly in between.

        Raises
        ------
        SimulationError
            If the state becomes non-finite.
        """
        times, z0 = self._run_arguments(times, z0, step)
        self._ensure_settled()
        self._prepare_schedule(times)
        out = np.empty((times.size, z0.size))
        out[0] = z0
        dt = max(float(np.mean(np.diff(times))), 1e-12) if times.size > 1 else 1.0
        chunk = max(1, int(np.ceil((0.005 if self.events.losses else 0.1) / dt)))
        # chunks also end at the events' samples: parameters change between RK4 calls
        cuts = np.searchsorted(times, self.events.times()) if self.events else []
        bounds = np.unique(np.concatenate([np.arange(0, times.size - 1, chunk),
                                           np.asarray(cuts, dtype=int)]))
        bounds = bounds[(bounds >= 0) & (bounds < times.size - 1)]
        span = float(times[-1] - times[0])
        with tqdm(total=span, disable=not progress, delay=2.0, mininterval=1.0,
                  desc="prototype/rk4", unit="s sim") as bar:
            for a, b in zip(bounds, [*bounds[1:], times.size - 1]):
                if self.events:
                    self._apply_events(float(times[a]), out[a])
                ok = _rk4_run(times[a:b + 1], out[a], float(step), out[a:b + 1], self._par,
                              self.joint_dry_mass, self._cx, self._cm, self._st, self._sm)
                if not ok:
                    raise SimulationError("prototype rk4: the solution blew up (non-finite "
                                          "state); try a smaller step")
                bar.update(float(times[b] - times[a]))
        return out

    # ------------------------------------------------------------------ outputs
    def joints(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                   np.ndarray]:
        """Joint positions and velocities ``x, y, vx, vy``, each shape (T, N)."""
        nj = self.n_joints
        s = np.atleast_2d(states)
        return s[:, :nj], s[:, nj:2 * nj], s[:, 2 * nj:3 * nj], s[:, 3 * nj:4 * nj]

    def link_tension(self, states: np.ndarray, times: np.ndarray | None = None) -> np.ndarray:
        """Tension of every link ``i`` (joint ``i`` to ``i + 1``), N, shape (T, N);
        with ``times``, the scenario events' rest length and broken link at each."""
        self._ensure_settled()
        x, y, vx, vy = self.joints(states)
        dx, dy = np.roll(x, -1, 1) - x, np.roll(y, -1, 1) - y
        ln = np.hypot(dx, dy)
        ld = ((np.roll(vx, -1, 1) - vx) * dx + (np.roll(vy, -1, 1) - vy) * dy) / ln
        par = self._par
        if times is None or not self.events:
            return np.maximum(par[_K] * (ln - par[_L0]) + par[_C] * ld, 0.0)
        times = np.asarray(times, dtype=float)
        l0 = np.broadcast_to(np.asarray(self._rest_length(times), dtype=float),
                             times.shape)[:, None]
        out = np.maximum(par[_K] * (ln - l0) + par[_C] * ld, 0.0)
        if self._break_link is not None:
            out[times >= self._break_time, self._break_link] = 0.0
        return out

    def link_position(self, states: np.ndarray) -> np.ndarray:
        """Distance along the loop (m, from the head's departure point) of every link's
        midpoint, shape (T, N)."""
        x, y, _, _ = self.joints(states)
        s, _, _ = _loop_coordinate((x + np.roll(x, -1, 1)) / 2, (y + np.roll(y, -1, 1)) / 2,
                                   self.length, self.radius, np.pi * self.radius)
        return s

    def outputs(self, times: np.ndarray, states: np.ndarray) -> PlantOutputs:
        """Tension at the model's contact points (link tension interpolated along the loop
        by position), tangential joint speed at the model's element positions (sprocket
        elements: ``R omega``), sprocket speeds and drive torques."""
        loop = 2 * self.length + 2 * np.pi * self.radius
        x, y, vx, vy = self.joints(states)
        tension_links = self.link_tension(states, np.asarray(times, dtype=float))
        s_joint, tx, ty = _loop_coordinate(x, y, self.length, self.radius, np.pi * self.radius)
        tension, vel = on_contact_points(self.model, loop, self.link_position(states),
                                         tension_links, s_joint, vx * tx + vy * ty)
        nj = self.n_joints
        omega = states[:, 4 * nj + 2:4 * nj + 4]
        rows = self.model.sprocket_rows()
        vel[:, rows] = omega * self.radius
        return PlantOutputs(tension=tension, velocity=vel, speed=omega,
                            torque=self.drive_torque(times, states))

    def drive_torque(self, times: np.ndarray, states: np.ndarray) -> np.ndarray:
        """Drive torques per strand (N m, shape (T, 2)); for prescribed-speed drives the
        servo's reaction, i.e. the torque the speed constraint needs."""
        nj = self.n_joints
        phi = states[:, 4 * nj:4 * nj + 2]
        omega = states[:, 4 * nj + 2:4 * nj + 4]
        if self.drives.mode == "droop" and self.events.speeds:
            dm = self.model.drive
            return dm.gain * (dm.sync_speed(times) * self._drive_speed_factor(times) - omega)
        if self.drives.mode != "speed":
            return self.drives.torque(times, omega)
        par = self._par
        return servo_torque(self.model.drive, times, phi, omega,
                            states[:, 4 * nj + 4 + N_ENERGY:4 * nj + 6 + N_ENERGY],
                            np.array([par[_KPH], par[_KPT]]), np.array([par[_KDH], par[_KDT]]))

    def extra_outputs(self, times: np.ndarray, states: np.ndarray) -> dict:
        """The chain path and the sprocket contact forces at every sample, for the result
        file: ``joint_x``, ``joint_y`` (m) and ``contact_force_x``, ``contact_force_y`` (N),
        each shape (T, N joints)."""
        self._ensure_settled()
        x, y, _, _ = self.joints(states)
        nj = self.n_joints
        f = np.stack([_contact_forces(np.ascontiguousarray(z), self._par, nj) for z in states])
        return {"joint_x": (x, "m"), "joint_y": (y, "m"),
                "contact_force_x": (f[:, :, 0], "N"), "contact_force_y": (f[:, :, 1], "N")}

    def energy(self, states: np.ndarray) -> dict[str, np.ndarray]:
        """Energy terms along a run, J, each shape (T,).

        ``kinetic`` (joints with their coal, sprockets), ``elastic`` (links), the
        integrals ``drive`` (work of both drives), ``link_damping`` (dissipated in the
        links), ``trough`` and ``sprocket`` (work absorbed by the deck and pocket contacts:
        friction, contact damping and the small stored contact energy), ``gravity`` (work
        of gravity) and ``coal`` (``m' |v|**2 / 2`` of the coal field). Balance:
        ``drive + gravity + coal = d(kinetic + elastic) + link_damping + trough + sprocket``.
        """
        self._ensure_settled()
        nj = self.n_joints
        par = self._par
        x, y, vx, vy = self.joints(states)
        w = np.clip((x - par[_XA]) / par[_RAMPW], 0, 1) * np.clip(
            (par[_XB] - x) / par[_RAMPW], 0, 1)
        cval = np.interp(x, self._cx, self._cm)
        m = self.joint_dry_mass + np.where(y > 0, w * cval, 0.0)
        om = states[:, 4 * nj + 2:4 * nj + 4]
        kin = 0.5 * np.sum(m * (vx**2 + vy**2), 1) + 0.5 * (
            par[_JH] * om[:, 0] ** 2 + par[_JT] * om[:, 1] ** 2)
        dx, dy = np.roll(x, -1, 1) - x, np.roll(y, -1, 1) - y
        e = np.maximum(np.hypot(dx, dy) - par[_L0], 0.0)
        el = 0.5 * par[_K] * np.sum(e**2, 1)
        acc = states[:, 4 * nj + 4:4 * nj + 4 + N_ENERGY]
        return {"kinetic": kin, "elastic": el, "drive": acc[:, 0] + acc[:, 1],
                "link_damping": acc[:, 2], "trough": acc[:, 3], "sprocket": acc[:, 4],
                "gravity": acc[:, 5], "coal": acc[:, 6]}

    def loop_snapshot(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """The chain at one instant, for :func:`chaintension.plot.plot_loop`.

        Parameters
        ----------
        state : ndarray, shape (n_states,)

        Returns
        -------
        dict
            ``x``, ``y`` joint positions (m, shape (N,)), ``tension`` of link ``i`` from
            joint ``i`` to ``i + 1`` (N, shape (N,)), ``contact_force`` of the sprockets on
            each joint (N, shape (N, 2)), and ``sprockets``: centres (m), angles
            (rad), polygon radius (m) and pockets, for drawing the wheels.
        """
        state = np.asarray(state, dtype=float)
        if state.shape != (self.n_states,):
            raise SimulationError(f"state has shape {state.shape}, expected ({self.n_states},)")
        x, y, _, _ = self.joints(state)
        nj = self.n_joints
        return {"x": x[0], "y": y[0], "tension": self.link_tension(state)[0],
                "contact_force": _contact_forces(state, self._par, nj),
                "sprockets": {"centre": np.array([[0.0, 0.0], [self.length, 0.0]]),
                              "angle": state[4 * nj:4 * nj + 2].copy(),
                              "radius": float(self.polygon_radius),
                              "pockets": int(self.pockets)}}
