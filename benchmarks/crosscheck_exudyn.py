"""Cross-check of the ``prototype`` plant against Exudyn (an established multibody code).

One chaintension configuration builds both models: the ``paper`` preset with the loop size,
pocket count and coal load of each case, the head speed-prescribed (``drive.mode =
"speed"``, head driven, tail free). Both start from the prototype's settled state at rest
(joint positions, sprocket angles, link rest length: the take-up that gives the
pretension) and run the same start-up ramp.

The Exudyn model (``exudyn>=1.13``, the ``crosscheck`` extra), item by item:

- a joint (pitch point) is a planar rigid body (``NodeRigidBody2D``) of the prototype's
  joint mass, its rotation held by a ``CoordinateConstraint`` (a point mass, as in the
  prototype; a free roller would roll on the pockets and take no friction);
- a link is an ``ObjectConnectorSpringDamper`` between two joints of stiffness
  ``k = EA / p``, damping ``c = beta k`` and the prototype's rest length (bilateral:
  Exudyn's spring has no tension-only law without a Python user function; the links stay
  in tension throughout these runs, checked and printed);
- a sprocket is a planar rigid body of inertia ``J / strands`` on a ``RevoluteJoint2D``; the
  head is held on the ramped reference angle by the prototype's PD servo (a
  ``CoordinateSpringDamper`` with a user function: ``kp (phi_ref - phi) + kd (w_ref - w)``),
  the tail turns freely;
- the pocket profile is the prototype's (floor chord, flank arcs about the neighbouring
  seats, tooth tips), offset by the contact circle's radius ``RC`` and cut into segments
  of nearly equal length ``LS`` for ``ObjectContactCurveCircles``, **one contact object per
  joint and sprocket** (a segment holds one circle at a time, and one object per joint
  keeps the Jacobian sparse);
- the decks are two ground segments with the same object, one per joint, for circles of
  radius ``RD`` (larger than ``RC``: see there);
- gravity is a constant force on each joint.

Exudyn's contact law (measured: ``--calibrate``, :func:`calibrate`): the normal force on a
segment is ``l_seg (k' pen + d' pen')`` with ``l_seg`` the segment's whole length, i.e.
``k'`` and ``d'`` are per unit length, and it acts where the circle's centre projects onto
the segment (over the common vertex of two segments both act: twice the force). The
contact is two-sided: a circle whose centre is within its radius of a segment is pushed
away from it on either side, so each curve must lie on the solid side of the circles.
So ``k' = k_c / LS`` and ``d' = c_c / LS`` reproduce the prototype's ``k_c``, ``c_c`` to the
spread of the segment lengths (printed). Friction (``dynamicFriction``) is Coulomb,
regularised linearly up to ``frictionProportionalZone`` (the prototype: ``tanh``).

Not matched (said in the output): the coal's inertia. The prototype's coal field adds
inertia, weight and friction to a joint on the carrying deck; an Exudyn body's mass is
fixed, so the coal cases add the coal's weight and trough friction as forces updated once
per step (``PreStepUserFunction``) and leave its inertia out. The ``coal = 0`` cases are
the matched ones.

Run::

    pip install -e ".[crosscheck]"
    python benchmarks/crosscheck_exudyn.py                     # the table, 4 cases, ~10 min
    python benchmarks/crosscheck_exudyn.py --cases 19:7 --duration 3 --figure fig.png
    python benchmarks/crosscheck_exudyn.py --speed-links 1000  # wall time per simulated s
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from chaintension import build_model, load_preset
from chaintension.simulation.integrate import integrate, rk4_stable_step
from chaintension.simulation.plants import _prototype_kernel as kern
from chaintension.simulation.plants import make_plant

#: Radius of the contact circles on the sprockets (m) and the target segment length of the
#: pocket profiles (m).
RC = 0.005
LS = 0.006
#: Radius of the contact circles on the decks (m): larger than the depth to which the
#: polygon pulls a joint below the deck level near a sprocket (``R_j - r_f``, 8.5 mm on
#: ``paper``), since Exudyn's contact is two-sided (a circle's centre that crosses the
#: segment is pushed away on the far side).
RD = 0.02


# ---------------------------------------------------------------------------- configuration
def case_config(links_per_strand: int, pockets: int, *, coal: float | None = None,
                ramp: float = 1.0):
    """The ``paper`` preset with ``Ns`` links a strand, ``z`` pockets on both sprockets, the
    head speed-prescribed and the tail free; ``coal`` in kg/m (None: the preset's)."""
    cfg = load_preset("paper")
    p = cfg.chain.pitch
    sh = dataclasses.replace(cfg.sprocket_head, pockets=pockets)
    st = dataclasses.replace(cfg.sprocket_tail, pockets=pockets)
    load = cfg.load if coal is None else dataclasses.replace(cfg.load, coal_per_metre=coal,
                                                             profile=())
    return cfg.replace(
        conveyor=dataclasses.replace(cfg.conveyor, centre_distance=links_per_strand * p),
        sprocket_head=sh, sprocket_tail=st, load=load,
        drive=dataclasses.replace(cfg.drive, mode="speed", head=True, tail=False,
                                  ramp_time=ramp))


def reference(t: np.ndarray | float, speed: float, ramp: float):
    """The servo's reference angle (from its value at t = 0) and speed: the ramp."""
    t = np.asarray(t, dtype=float)
    if ramp <= 0:
        return speed * t, np.full_like(t, speed)
    ang = np.where(t < ramp, t * t / (2 * ramp), t - ramp / 2)
    return speed * ang, speed * np.clip(t / ramp, 0.0, 1.0)


# ---------------------------------------------------------------------------- chaintension
def run_chaintension(cfg, times: np.ndarray, *, step: float | None = None,
                     sprocket_friction: float | None = None) -> dict:
    """The prototype on ``times``; joint paths (T, N), sprocket angles and speeds (T, 2),
    drive torque (T, 2) and the timings (settling with compilation, run).
    ``sprocket_friction`` replaces the chain-sprocket friction coefficient (both codes read
    it from the plant), for the convergence study."""
    model = build_model(cfg)
    t0 = time.perf_counter()
    plant = make_plant("prototype", model)
    z0 = plant.initial_state()
    if sprocket_friction is not None:  # after the settling, which stays as configured
        plant._par[kern._MUS] = sprocket_friction
    t1, c1 = time.perf_counter(), time.process_time()
    states = integrate(plant, times, solver="rk4", z0=z0, step=step)
    t2, c2 = time.perf_counter(), time.process_time()
    nj = plant.n_joints
    x, y, vx, vy = plant.joints(states)
    return {"x": x, "y": y, "vx": vx, "vy": vy,
            "phi": states[:, 4 * nj:4 * nj + 2], "omega": states[:, 4 * nj + 2:4 * nj + 4],
            "torque": plant.drive_torque(times, states), "setup_s": t1 - t0,
            "run_s": t2 - t1, "run_cpu_s": c2 - c1, "plant": plant, "z0": z0,
            "step": step if step is not None else 0.8 * rk4_stable_step(plant)}


# ---------------------------------------------------------------------------- the profile
def pocket_profile(plant, rc: float = RC, ls: float = LS) -> tuple[np.ndarray, np.ndarray]:
    """The prototype's pocket profile for circles of radius ``rc`` (the joint-centre profile
    moved ``rc`` into the wheel), one revolution, in the sprocket's body frame (pocket 0 on
    the body's x axis).

    Returns
    -------
    segments : ndarray, shape (S, 4), m
        ``[x0, y0, x1, y1]`` per segment, the free side on the right going from 0 to 1.
    lengths : ndarray, shape (S,), m
    """
    par = plant._par
    rf, rtip, z = par[kern._RF] - rc, par[kern._RTIP] - rc, int(par[kern._Z])
    cfx, cfy, rho = par[kern._CFX], par[kern._CFY], par[kern._RHO] - rc
    u1 = cfx - np.sqrt(rho**2 - (rf - cfy) ** 2)      # floor meets flank
    u2 = cfx - np.sqrt(rho**2 - (rtip - cfy) ** 2)    # flank meets tip
    u3 = rtip * np.tan(np.pi / z)                     # tip meets the next pocket's tip
    a1, a2 = np.arctan2(rf - cfy, u1 - cfx), np.arctan2(rtip - cfy, u2 - cfx)

    def pieces(n_of):
        n = max(1, int(round(n_of / ls)))
        return np.linspace(0.0, 1.0, n + 1)

    # the + half of a pocket, from its axis to the tooth's middle, in (ut, un)
    s = pieces(u1)
    floor = np.stack([u1 * s, np.full_like(s, rf)], 1)
    s = pieces(rho * abs(a2 - a1))[1:]
    ang = a1 + (a2 - a1) * s
    arc = np.stack([cfx + rho * np.cos(ang), cfy + rho * np.sin(ang)], 1)
    s = pieces(u3 - u2)[1:]
    tip = np.stack([u2 + (u3 - u2) * s, np.full_like(s, rtip)], 1)
    half = np.concatenate([floor, arc, tip])
    one = np.concatenate([(half[::-1] * [-1, 1])[:-1], half])  # -u3 .. u3, ut increasing
    pts = []
    for j in range(z):
        al = 2 * np.pi * j / z
        ca, sa = np.cos(al), np.sin(al)
        # (ut, un) -> body frame: un along (ca, sa), ut along (-sa, ca)
        pts.append(np.stack([one[:, 1] * ca - one[:, 0] * sa,
                             one[:, 1] * sa + one[:, 0] * ca], 1)[:-1])
    pts = np.concatenate(pts)
    seg = np.concatenate([pts, np.roll(pts, -1, 0)], 1)
    # going with increasing ut (counter-clockwise), the free side (outward) is on the right?
    # the right of direction d is (d_y, -d_x): for d = +ut that is -un (inward), so reverse.
    seg = seg[:, [2, 3, 0, 1]][::-1]
    lengths = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
    keep = lengths > 1e-9
    return np.ascontiguousarray(seg[keep]), lengths[keep]


# ---------------------------------------------------------------------------- Exudyn
def run_exudyn(cfg, ct: dict, times: np.ndarray, *, step: float = 1e-4,
               spectral_radius: float = 0.9, contact_scale: float = 1.0,
               ls: float = LS) -> dict:
    """The same loop in Exudyn, from the prototype's settled state ``ct["z0"]``; outputs as
    :func:`run_chaintension`. ``contact_scale`` multiplies the sprocket contact stiffness
    (for the convergence study)."""
    import exudyn as exu
    from exudyn import itemInterface as ii

    plant = ct["plant"]
    par = plant._par
    nj = plant.n_joints
    z0 = ct["z0"]
    dm = plant.model.drive
    m = plant.joint_dry_mass
    k, c, l0 = par[kern._K], par[kern._C], par[kern._L0]
    g = par[kern._G]
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    t_build = time.perf_counter()
    ground = mbs.AddObject(ii.ObjectGround())
    m_ground = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=ground))
    n_gc = mbs.AddNode(ii.NodePointGround())
    m_gc = mbs.AddMarker(ii.MarkerNodeCoordinate(nodeNumber=n_gc, coordinate=0))
    # sprockets
    centres = [(0.0, 0.0), (plant.length, 0.0)]
    inertia = [par[kern._JH], par[kern._JT]]
    spr_nodes, spr_markers = [], []
    for q in range(2):
        nd = mbs.AddNode(ii.NodeRigidBody2D(
            referenceCoordinates=[centres[q][0], centres[q][1], float(z0[4 * nj + q])]))
        body = mbs.AddObject(ii.ObjectRigidBody2D(nodeNumber=nd, mass=1.0,
                                                  inertia=float(inertia[q])))
        mk = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=body))
        gq = mbs.AddObject(ii.ObjectGround(referencePosition=[centres[q][0], centres[q][1], 0]))
        mgq = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=gq))
        mbs.AddObject(ii.RevoluteJoint2D(markerNumbers=[mgq, mk]))
        spr_nodes.append(nd)
        spr_markers.append(mk)
    kp, kd = par[kern._KPH], par[kern._KDH]

    def servo(mbs_, t, item, u, v, stiffness, damping, offset):
        ang, w = reference(t, dm.speed, dm.ramp_time)
        return float(kp * (u - ang) + kd * (v - w))  # spring force = -torque on the head

    m_head_rot = mbs.AddMarker(ii.MarkerNodeCoordinate(nodeNumber=spr_nodes[0], coordinate=2))
    mbs.AddObject(ii.CoordinateSpringDamper(markerNumbers=[m_gc, m_head_rot],
                                            springForceUserFunction=servo))
    # joints
    joint_nodes, joint_markers = [], []
    for i in range(nj):
        nd = mbs.AddNode(ii.NodeRigidBody2D(referenceCoordinates=[float(z0[i]),
                                                                  float(z0[nj + i]), 0.0]))
        body = mbs.AddObject(ii.ObjectRigidBody2D(nodeNumber=nd, mass=float(m[i]),
                                                  inertia=float(m[i] * RC**2 / 2)))
        mk = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=body))
        mrot = mbs.AddMarker(ii.MarkerNodeCoordinate(nodeNumber=nd, coordinate=2))
        mbs.AddObject(ii.CoordinateConstraint(markerNumbers=[m_gc, mrot]))
        mbs.AddLoad(ii.Force(markerNumber=mk, loadVector=[0.0, -float(m[i]) * g, 0.0]))
        joint_nodes.append(nd)
        joint_markers.append(mk)
    for i in range(nj):
        j = (i + 1) % nj
        mbs.AddObject(ii.ObjectConnectorSpringDamper(
            markerNumbers=[joint_markers[i], joint_markers[j]], referenceLength=float(l0),
            stiffness=float(k), damping=float(c)))
    # sprocket contact: one object per joint and sprocket
    seg, lens = pocket_profile(plant, RC, ls)
    l_ref = float(np.median(lens))
    kc = par[kern._KC] * contact_scale / l_ref
    cc = par[kern._CC] * np.sqrt(contact_scale) / l_ref
    seg_mc = exu.MatrixContainer(seg)
    for q in range(2):
        for i in range(nj):
            nd = mbs.AddNode(ii.NodeGenericData(initialCoordinates=[-1, 0, 0] * len(seg),
                                                numberOfDataCoordinates=3 * len(seg)))
            mbs.AddObject(ii.ObjectContactCurveCircles(
                markerNumbers=[spr_markers[q], joint_markers[i]], nodeNumber=nd,
                circlesRadii=[RC], segmentsData=seg_mc, contactStiffness=float(kc),
                contactDamping=float(cc), dynamicFriction=float(par[kern._MUS]),
                frictionProportionalZone=float(par[kern._VES]),
                visualization=ii.VObjectContactCurveCircles(show=False)))
    # decks: both carry the chain from below at y = +-r_f (joint centres), so the surfaces
    # for circles of radius RD lie RD lower; between the ramps' midpoints (the prototype
    # ramps its support in over a quarter pitch at each end)
    xa, xb = par[kern._XA] + par[kern._RAMPW] / 2, par[kern._XB] - par[kern._RAMPW] / 2
    yu, yl = par[kern._YU] - RD, par[kern._YL] - RD
    deck = np.array([[xb, yu, xa, yu], [xa, yl, xb, yl]])
    l_deck = xb - xa
    kt, ctd = par[kern._KT] / l_deck, par[kern._CT] / l_deck
    deck_mc = exu.MatrixContainer(deck)
    for i in range(nj):
        nd = mbs.AddNode(ii.NodeGenericData(initialCoordinates=[-1, 0, 0] * 2,
                                            numberOfDataCoordinates=6))
        mbs.AddObject(ii.ObjectContactCurveCircles(
            markerNumbers=[m_ground, joint_markers[i]], nodeNumber=nd, circlesRadii=[RD],
            segmentsData=deck_mc, contactStiffness=float(kt), contactDamping=float(ctd),
            dynamicFriction=float(plant.model.config.friction.chain_trough),
            frictionProportionalZone=float(par[kern._VE]),
            visualization=ii.VObjectContactCurveCircles(show=False)))
    # coal: weight and trough friction on the carrying deck, once per step (no inertia)
    coal_loads = []
    cx, cm = plant._cx, plant._cm
    mu_coal = par[kern._MUCOAL]
    if np.any(cm > 0):
        for i in range(nj):
            coal_loads.append(mbs.AddLoad(ii.Force(markerNumber=joint_markers[i],
                                                   loadVector=[0.0, 0.0, 0.0])))
    # sampling: record the ODE2 coordinates and velocities at the sample times
    rows = []
    next_sample = [0]
    ix = np.zeros(nj, dtype=int)  # ODE2 indices of the joints' x (set after Assemble)

    def pre_step(mbs_, t):
        # called before the step that ends at t, with the state at t - step
        if next_sample[0] < times.size and t - step >= times[next_sample[0]] - step / 2:
            q = np.asarray(mbs_.systemData.GetODE2Coordinates())
            v = np.asarray(mbs_.systemData.GetODE2Coordinates_t())
            rows.append((t, q.copy(), v.copy()))
            next_sample[0] += 1
        if coal_loads:
            q = np.asarray(mbs_.systemData.GetODE2Coordinates())
            v = np.asarray(mbs_.systemData.GetODE2Coordinates_t())
            x = z0[:nj] + q[ix]
            y = z0[nj:2 * nj] + q[ix + 1]
            w = np.clip((x - par[kern._XA]) / par[kern._RAMPW], 0, 1) * np.clip(
                (par[kern._XB] - x) / par[kern._RAMPW], 0, 1)
            mc = np.where((y > 0) & (np.abs(y - par[kern._YU]) < par[kern._BAND]),
                          w * np.interp(x, cx, cm), 0.0)
            # the deck friction of the dry chain is Exudyn's; the coal adds mu_coal m_c g
            fx = -mu_coal * mc * g * np.tanh(v[ix] / par[kern._VE])
            for i, ld in enumerate(coal_loads):
                mbs_.SetLoadParameter(ld, "loadVector", [float(fx[i]), float(-mc[i] * g), 0.0])
        return True

    mbs.SetPreStepUserFunction(pre_step)
    mbs.Assemble()
    ix[:] = [mbs.GetNodeODE2Index(n) for n in joint_nodes]
    spr_idx = [mbs.GetNodeODE2Index(n) for n in spr_nodes]
    build_s = time.perf_counter() - t_build
    s = exu.SimulationSettings()
    ti = s.timeIntegration
    ti.endTime = float(times[-1]) + step / 2
    ti.numberOfSteps = int(round(ti.endTime / step))
    ti.generalizedAlpha.spectralRadius = spectral_radius
    ti.newton.useModifiedNewton = True
    ti.verboseMode = 0
    s.linearSolverType = exu.LinearSolverType.EigenSparse
    s.solutionSettings.writeSolutionToFile = False
    s.displayComputationTime = False
    s.displayStatistics = False
    t1, c1 = time.perf_counter(), time.process_time()
    mbs.SolveDynamic(s, solverType=exu.DynamicSolverType.GeneralizedAlpha)
    run_s, run_cpu_s = time.perf_counter() - t1, time.process_time() - c1
    # the last sample (the pre-step hook does not see the end time)
    if len(rows) < times.size:
        rows.append((float(times[-1]), np.asarray(mbs.systemData.GetODE2Coordinates()).copy(),
                     np.asarray(mbs.systemData.GetODE2Coordinates_t()).copy()))
    q = np.array([r[1] for r in rows])[:times.size]
    v = np.array([r[2] for r in rows])[:times.size]
    x = z0[:nj] + q[:, ix]
    y = z0[nj:2 * nj] + q[:, ix + 1]
    phi = np.stack([z0[4 * nj] + q[:, spr_idx[0] + 2], z0[4 * nj + 1] + q[:, spr_idx[1] + 2]], 1)
    omega = np.stack([v[:, spr_idx[0] + 2], v[:, spr_idx[1] + 2]], 1)
    ang, w = reference(times, dm.speed, dm.ramp_time)
    torque = np.zeros((times.size, 2))
    torque[:, 0] = kp * (z0[4 * nj] + ang - phi[:, 0]) + kd * (w - omega[:, 0])
    return {"x": x, "y": y, "vx": v[:, ix], "vy": v[:, ix + 1], "phi": phi, "omega": omega,
            "torque": torque, "setup_s": build_s, "run_s": run_s, "run_cpu_s": run_cpu_s,
            "segments": len(seg),
            "segment_spread": float(np.max(np.abs(lens / l_ref - 1)))}


# ---------------------------------------------------------------------------- figures of merit
def link_tension(r: dict, k: float, c: float, l0: float) -> np.ndarray:
    """Tension of every link (T, N), N: the prototype's law, the same for both codes."""
    x, y, vx, vy = r["x"], r["y"], r["vx"], r["vy"]
    dx, dy = np.roll(x, -1, 1) - x, np.roll(y, -1, 1) - y
    ln = np.hypot(dx, dy)
    ld = ((np.roll(vx, -1, 1) - vx) * dx + (np.roll(vy, -1, 1) - vy) * dy) / ln
    return k * (ln - l0) + c * ld


def strand_tension(r: dict, tension: np.ndarray, x_at: float, upper: bool) -> np.ndarray:
    """Tension (T,) of the link whose midpoint is nearest ``x_at`` on a strand."""
    xm = (r["x"] + np.roll(r["x"], -1, 1)) / 2
    ym = (r["y"] + np.roll(r["y"], -1, 1)) / 2
    d = np.abs(xm - x_at) + np.where((ym > 0) == upper, 0.0, 1e9)
    return tension[np.arange(tension.shape[0]), np.argmin(d, 1)]


def amplitude(sig: np.ndarray, dt: float, f: float) -> float:
    """Amplitude of ``sig`` at frequency ``f`` (Hz): a Hann-windowed DFT, read at ``f``."""
    s = sig - sig.mean()
    win = np.hanning(s.size)
    t = np.arange(s.size) * dt
    return float(2 * abs(np.sum(s * win * np.exp(-2j * np.pi * f * t))) / win.sum())


def figures(r: dict, plant, times: np.ndarray, window: tuple[float, float]) -> dict:
    par = plant._par
    p, L = plant.pitch, plant.length
    ten = link_tension(r, par[kern._K], par[kern._C], par[kern._L0])
    w = (times >= window[0]) & (times <= window[1])
    dt = float(times[1] - times[0])
    tight = strand_tension(r, ten, 1.5 * p, True)     # carrying strand, into the head
    slack = strand_tension(r, ten, 1.5 * p, False)    # return strand, out of the head
    tail = strand_tension(r, ten, L - 1.5 * p, False)  # return strand, into the tail
    z = plant.pockets
    f_pocket = z * plant.model.drive.speed / (2 * np.pi)
    # mean profile along both strands: slopes (N/m) from a fit over the middle 80 %
    xs = np.linspace(0.1 * L, 0.9 * L, 9)
    up = np.array([strand_tension(r, ten, xx, True)[w].mean() for xx in xs])
    lo = np.array([strand_tension(r, ten, xx, False)[w].mean() for xx in xs])
    return {
        "mean_torque": float(r["torque"][w, 0].mean()),
        "tight": float(tight[w].mean()), "slack": float(slack[w].mean()),
        "tail": float(tail[w].mean()), "loop_mean": float(ten[w].mean()),
        "slope_return": float(np.polyfit(xs, lo, 1)[0]),
        "slope_carrying": float(-np.polyfit(xs, up, 1)[0]),
        "amp_pocket": amplitude(tight[w], dt, f_pocket),
        "amp_link": amplitude(tight[w], dt, 2 * f_pocket),
        "peak_tight": float(tight[w].max()),
        "head_ripple": float(np.ptp(r["omega"][w, 0])),
        "tail_speed_mean": float(r["omega"][w, 1].mean()),
        "tail_speed_p2p": float(np.ptp(r["omega"][w, 1])),
        "min_link": float(ten[w].min()),
        "series": {"tight": tight, "slack": slack, "tail": tail},
    }


ROWS = [("mean head torque (N m)", "mean_torque", "{:.0f}"),
        ("tight side into the head, mean (kN)", "tight", "k"),
        ("slack side out of the head, mean (kN)", "slack", "k"),
        ("tail entry (return strand), mean (kN)", "tail", "k"),
        ("loop mean tension (kN)", "loop_mean", "k"),
        ("friction slope, return strand (N/m)", "slope_return", "{:.0f}"),
        ("friction slope, carrying strand (N/m)", "slope_carrying", "{:.0f}"),
        ("tight side amplitude at the pocket frequency (kN)", "amp_pocket", "k"),
        ("tight side amplitude at the link frequency (kN)", "amp_link", "k"),
        ("tight side peak (kN)", "peak_tight", "k"),
        ("head speed ripple, peak to peak (rad/s)", "head_ripple", "{:.4f}"),
        ("free tail speed, mean (rad/s)", "tail_speed_mean", "{:.3f}"),
        ("free tail speed, peak to peak (rad/s)", "tail_speed_p2p", "{:.3f}"),
        ("lowest link tension (kN; < 0: compression)", "min_link", "k")]


def fmt(v: float, spec: str) -> str:
    return f"{v / 1e3:.2f}" if spec == "k" else spec.format(v)


def print_table(label: str, a: dict, b: dict, ta: dict, tb: dict, duration: float,
                out=sys.stdout) -> None:
    print(f"\n### {label}\n", file=out)
    print("| quantity | chaintension | Exudyn | Exudyn / chaintension - 1 |", file=out)
    print("|---|---|---|---|", file=out)
    for name, key, spec in ROWS:
        va, vb = a[key], b[key]
        rel = f"{(vb / va - 1) * 100:+.0f} %" if abs(va) > 1e-12 else "n/a"
        print(f"| {name} | {fmt(va, spec)} | {fmt(vb, spec)} | {rel} |", file=out)
    print(f"| wall s per simulated s (run) | {ta['run_s'] / duration:.2f} | "
          f"{tb['run_s'] / duration:.2f} | x{tb['run_s'] / ta['run_s']:.0f} |", file=out)
    print(f"| CPU s per simulated s (run; the machine's load left out) | "
          f"{ta['run_cpu_s'] / duration:.2f} | {tb['run_cpu_s'] / duration:.2f} | "
          f"x{tb['run_cpu_s'] / ta['run_cpu_s']:.0f} |", file=out)
    print(f"| start-up s (chaintension: settling + compilation; Exudyn: build) | "
          f"{ta['setup_s']:.1f} | {tb['setup_s']:.1f} | |", file=out)


def plot_case(path: Path, times, a: dict, b: dict, label: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for ax, key, title in zip(axes, ("tight", "slack", "tail"),
                              ("tight side (carrying strand into the head)",
                               "slack side (return strand out of the head)",
                               "tail entry (return strand into the tail)")):
        ax.plot(times, a["series"][key] / 1e3, lw=0.8, label="chaintension prototype")
        ax.plot(times, b["series"][key] / 1e3, lw=0.8, label="Exudyn", alpha=0.8)
        ax.set_ylabel("tension (kN)")
        ax.set_title(title, fontsize=9)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(label, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------------- calibration
def calibrate(out=sys.stdout) -> list[dict]:
    """Exudyn's ``ObjectContactCurveCircles`` law, measured: a 1 kg body (circle of radius
    0.01 m) resting under 10 N on a curve of straight segments with ``contactStiffness``
    ``k' = 1e6``; the static penetration gives the effective stiffness. Cases: one segment
    of 0.5, 1 and 2 m; two 1 m segments with the circle's centre over their common vertex
    and 5 mm beside it."""
    import exudyn as exu
    from exudyn import itemInterface as ii

    def settle(segs, x0):
        SC = exu.SystemContainer()
        mbs = SC.AddSystem()
        g = mbs.AddObject(ii.ObjectGround())
        mg = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=g))
        nd = mbs.AddNode(ii.NodeRigidBody2D(referenceCoordinates=[x0, 0.01, 0.0]))
        b = mbs.AddObject(ii.ObjectRigidBody2D(nodeNumber=nd, mass=1.0, inertia=1e-4))
        mk = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=b))
        mbs.AddLoad(ii.Force(markerNumber=mk, loadVector=[0.0, -10.0, 0.0]))
        ns = len(segs)
        dn = mbs.AddNode(ii.NodeGenericData(initialCoordinates=[-1, 0, 0] * ns,
                                            numberOfDataCoordinates=3 * ns))
        mbs.AddObject(ii.ObjectContactCurveCircles(
            markerNumbers=[mg, mk], nodeNumber=dn, circlesRadii=[0.01],
            segmentsData=exu.MatrixContainer(np.array(segs, dtype=float)),
            contactStiffness=1e6, contactDamping=1e3))
        mbs.Assemble()
        st = exu.SimulationSettings()
        st.timeIntegration.numberOfSteps, st.timeIntegration.endTime = 2000, 1.0
        st.timeIntegration.verboseMode = 0
        st.solutionSettings.writeSolutionToFile = False
        st.displayComputationTime = False
        mbs.SolveDynamic(st)
        pen = 0.01 - mbs.GetNodeOutput(nd, exu.OutputVariableType.Position)[1]
        return 10.0 / pen

    rows = []
    for label, segs, x0 in (("one 0.5 m segment", [[0.25, 0, -0.25, 0]], 0.0),
                            ("one 1 m segment", [[0.5, 0, -0.5, 0]], 0.0),
                            ("one 2 m segment", [[1, 0, -1, 0]], 0.0),
                            ("two 1 m segments, over the vertex", [[1, 0, 0, 0], [0, 0, -1, 0]],
                             0.0),
                            ("two 1 m segments, 5 mm beside it", [[1, 0, 0, 0], [0, 0, -1, 0]],
                             0.005)):
        k_eff = settle(segs, x0)
        rows.append({"case": label, "k_eff": k_eff})
        print(f"{label}: effective stiffness {k_eff:.4g} N/m (k' = 1e6 N/m^2)", file=out)
    return rows


# ---------------------------------------------------------------------------- speed
def speed(n_links: int, pockets: int, *, duration: float, exudyn_duration: float,
          exudyn_step: float, ls: float) -> dict:
    """Wall time per simulated second of both codes on a loop of ``n_links`` links (the
    crosscheck's drive and contacts), start-up stated separately.

    chaintension: ``setup_s`` is the settling with the take-up iteration (and numba's
    compilation where its disk cache is cold, ``compile_s``: the first settling of a
    one-link-per-strand loop, run first); the run is ``duration`` simulated seconds.
    Exudyn: build and ``Assemble`` separately, then ``exudyn_duration`` simulated seconds.
    """
    ns = (n_links - 2 * pockets) // 2
    t0 = time.perf_counter()
    make_plant("prototype", build_model(case_config(8, pockets))).initial_state()
    compile_s = time.perf_counter() - t0
    cfg = case_config(ns, pockets, coal=0.0, ramp=0.5)
    times = np.round(np.arange(0.0, duration + 5e-4, 1e-3), 12)
    a = run_chaintension(cfg, times)
    out = {"n_links": a["plant"].n_joints, "compile_s": compile_s, "setup_s": a["setup_s"],
           "run_s": a["run_s"], "run_cpu_s": a["run_cpu_s"], "duration": duration,
           "step": a["step"], "per_sim_s": a["run_s"] / duration,
           "cpu_per_sim_s": a["run_cpu_s"] / duration}
    print(json.dumps(out), flush=True)
    if exudyn_duration > 0:
        tb = times[times <= exudyn_duration + 1e-9]
        b = run_exudyn(cfg, a, tb, step=exudyn_step, ls=ls)
        out.update({"exudyn_build_s": b["setup_s"], "exudyn_run_s": b["run_s"],
                    "exudyn_run_cpu_s": b["run_cpu_s"], "exudyn_duration": float(tb[-1]),
                    "exudyn_per_sim_s": b["run_s"] / float(tb[-1]),
                    "exudyn_cpu_per_sim_s": b["run_cpu_s"] / float(tb[-1])})
        out["ratio"] = out["exudyn_per_sim_s"] / out["per_sim_s"]
        out["cpu_ratio"] = out["exudyn_cpu_per_sim_s"] / out["cpu_per_sim_s"]
    return out


# ---------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", nargs="+", default=["19:7", "19:9", "40:7", "40:9"],
                    help="Ns:z per case (links a strand : pockets)")
    ap.add_argument("--coal", type=float, default=0.0,
                    help="coal kg/m on the carrying strand (default 0: the matched case)")
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--window", type=float, nargs=2, default=(1.0, 3.0))
    ap.add_argument("--ramp", type=float, default=0.5)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--exudyn-step", type=float, default=1e-4)
    ap.add_argument("--contact-scale", type=float, default=1.0)
    ap.add_argument("--segment", type=float, default=LS)
    ap.add_argument("--ct-step", type=float, default=None, help="chaintension's RK4 step")
    ap.add_argument("--sprocket-friction", type=float, default=None)
    ap.add_argument("--figure", type=Path, default=Path("crosscheck_exudyn.png"))
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--speed-links", type=int, default=0,
                    help="instead of the table: wall time per simulated s at this many links")
    ap.add_argument("--speed-duration", type=float, default=1.0)
    ap.add_argument("--speed-exudyn-duration", type=float, default=0.02)
    ap.add_argument("--calibrate", action="store_true",
                    help="instead of the table: measure Exudyn's contact law")
    args = ap.parse_args(argv)
    if args.calibrate:
        calibrate()
        return 0
    if args.speed_links:
        r = speed(args.speed_links, 7, duration=args.speed_duration,
                  exudyn_duration=args.speed_exudyn_duration, exudyn_step=args.exudyn_step,
                  ls=args.segment)
        print(json.dumps(r, indent=1))
        return 0
    times = np.round(np.arange(0.0, args.duration + 0.5 / args.rate, 1.0 / args.rate), 12)
    results = {}
    for i, case in enumerate(args.cases):
        ns, z = (int(v) for v in case.split(":"))
        cfg = case_config(ns, z, coal=args.coal, ramp=args.ramp)
        a_run = run_chaintension(cfg, times, step=args.ct_step,
                                 sprocket_friction=args.sprocket_friction)
        plant = a_run["plant"]
        b_run = run_exudyn(cfg, a_run, times, step=args.exudyn_step,
                           contact_scale=args.contact_scale, ls=args.segment)
        a, b = figures(a_run, plant, times, args.window), figures(b_run, plant, times,
                                                                  args.window)
        mus = plant._par[kern._MUS]
        label = (f"{plant.n_joints} links (Ns = {ns}), {z} pockets, coal {args.coal:g} kg/m, "
                 f"sprocket friction {mus:g}, "
                 f"head at {cfg.drive.speed} rad/s, tail free; window {args.window[0]:g}-"
                 f"{args.window[1]:g} s; chaintension RK4 h = {a_run['step']:.3g} s, Exudyn "
                 f"generalized-alpha h = {args.exudyn_step:g} s, {b_run['segments']} segments"
                 f" a sprocket (lengths within {100 * b_run['segment_spread']:.0f} %)")
        print_table(label, a, b, a_run, b_run, args.duration)
        sys.stdout.flush()
        if i == 0 and args.figure:
            plot_case(args.figure, times, a, b, label)
            print(f"\nfigure: {args.figure}")
        results[case] = {"chaintension": {k: v for k, v in a.items() if k != "series"},
                         "cpu": {"chaintension_run_s": a_run["run_cpu_s"],
                                 "exudyn_run_s": b_run["run_cpu_s"]},
                         "exudyn": {k: v for k, v in b.items() if k != "series"},
                         "wall": {"chaintension_run_s": a_run["run_s"],
                                  "chaintension_setup_s": a_run["setup_s"],
                                  "exudyn_run_s": b_run["run_s"],
                                  "exudyn_build_s": b_run["setup_s"]}}
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
