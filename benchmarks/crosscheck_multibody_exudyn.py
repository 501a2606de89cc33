"""Cross-check of the rigid-link ``multibody`` plant against Exudyn on the same model.

One chaintension configuration (``crosscheck_exudyn.case_config``: ``paper`` with ``Ns``
links a strand, ``z`` pockets, no coal, head speed-prescribed, tail free) builds both
models, and both start from the multibody plant's settled state (link poses, sprocket
angles, bearing rest length).

The Exudyn model (``exudyn>=1.13``, the ``crosscheck`` extra):

- a link is a planar rigid body (``NodeRigidBody2D``, ``ObjectRigidBody2D``) of the
  plant's mass and rotary inertia, gravity a force at its centre;
- a bearing is an ``ObjectConnectorSpringDamper`` of stiffness ``k``, damping ``c`` and
  rest length ``l0`` between the horizontal link's end wire centre and the vertical link's
  end arc centre, made tension-only as in the kernel (``max(k (l - l0) + c l', 0)``) by an
  Exudyn *symbolic* ``springForceUserFunction`` (evaluated in C++; ``--bilateral``: the
  plain two-way spring);
- each end wire of a horizontal link is a circle of radius ``d / 2`` in
  ``ObjectContactCurveCircles`` with each sprocket's pocket profile (:func:`profile`:
  floors one segment each, the flank arcs in chords of about ``LS``; one contact object
  per wire, sprocket and group, stiffness ``k_c / l_seg``; checked segment by segment
  against the kernel's surfaces, :func:`_check_profile`);
- the decks are the kernel's own law, one ``CartesianSpringDamper`` per end wire with a
  symbolic user function (:func:`_deck_law`);
- the sprockets and the head's speed servo as in ``crosscheck_exudyn.py``.

The profile, its check, the deck law and the flank probe are in
``multibody_exudyn_contact.py``.

What made the two codes part (``--frozen``: the same states given to both, each link's
force and moment from both right-hand sides; ``--probe-contact``: Exudyn's contact on one
circle), all in Exudyn 1.13.6's ``ObjectContactCurveCircles`` or in how it was fed, none
in the kernel:

1. it sums ``l_seg k pen`` over every segment a circle overlaps: a circle over the joint
   of two collinear segments gets 1.82x the force (so straight pieces are one segment),
   and with one stiffness per object segments of 0.69-1.33 times the median length had
   that much more or less stiffness (now one object per group of equal segments);
2. chords of 6 mm on the flank arcs (radius 76 mm) lie 59 um inside the arc, three to six
   times the contact's penetration (10-20 um);
3. its relative velocity on a *rotating* curve is wrong: a circle carried round with the
   curve (no slip) gets the full friction force, a circle at rest beside the turning curve
   a quarter of it; the circle's own spin is ignored. So every wrapped link felt friction
   and contact damping it should not (moments of about 1,200 N m on each wrapped link
   at a frozen state, +176 % head torque): the cross-check runs with no chain-sprocket
   friction and no wheel contact damping in both codes (``--sprocket-friction``,
   ``--contact-damping`` put them back);
4. a deck's end is a segment end point, which pushed a wire sideways (43-232 kN on a wire
   8 mm below the deck where the polygon's vertices dip under the head), while the
   kernel's deck is a half plane with a ramp: now the kernel's law itself;
5. Exudyn's two-way bearings pushed where the kernel's go slack (lowest bearing tension 0);
6. the profile's flank arcs went from the floor into the wheel body: Exudyn's wheels had
   no flanks.

Left (printed by ``--frozen``): the deck friction acts at the wire's centre in Exudyn
(its moment ``F_f d / 2``, 30-340 N m on a link, is missing) and, during engagement, the
flanks: the sum over the chords a wire overlaps is 1.3-3.5x the kernel's ``k_c pen`` at
1 mm chords, and no chord length gives ``k_c pen`` (the sum grows with the overlap).

Run::

    python benchmarks/crosscheck_multibody_exudyn.py --probe-contact
    python benchmarks/crosscheck_multibody_exudyn.py --cases 19:7 19:9 33:7 --duration 1 \
        --window 0.6 1 --frozen 0 0.25 0.5 0.75 1 --figure crosscheck_multibody_exudyn.png
    python benchmarks/crosscheck_multibody_exudyn.py --cases 19:7 --duration 0.6 \
        --window 0.3 0.6 --ramp 0.3 --convergence convergence.png
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from crosscheck_exudyn import case_config, reference  # noqa: E402
from multibody_exudyn_contact import (  # noqa: E402
    LS,
    _check_profile,
    _deck_law,
    flank_ratio,
    profile,
)
from multibody_vs_prototype import ROWS, figures, fmt  # noqa: E402

from chaintension import build_model  # noqa: E402
from chaintension.simulation.integrate import integrate  # noqa: E402
from chaintension.simulation.plants import _multibody_kernel as kern  # noqa: E402
from chaintension.simulation.plants import make_plant  # noqa: E402


def matched_plant(cfg, sprocket_friction: float = 0.0, contact_damping: float = 0.0):
    """The multibody plant, settled, with the linear contact damping of Exudyn's law
    (``contact_damping`` of critical for one link mass) and the chain-sprocket friction
    coefficient ``sprocket_friction`` (both 0 by default: Exudyn 1.13.6 gets the velocity
    of a rotating curve wrong, see the module docstring)."""
    plant = make_plant("multibody", build_model(cfg))
    par = plant._par
    z0 = plant.initial_state()
    par[kern._MUS] = sprocket_friction
    par[kern._HC] = 0.0
    par[kern._CC] = 2 * contact_damping * np.sqrt(par[kern._KC] * plant.link_dry_mass.min())
    return plant, z0


def build_exudyn(plant, z0: np.ndarray, *, ls: float = LS, tension_only: bool = True):
    """The multibody plant's loop as an Exudyn system, its reference configuration ``z0``.

    ``tension_only``: the bearings' force ``max(k (l - l0) + c l', 0)`` by a symbolic
    (compiled, C++-side) ``springForceUserFunction`` (chaintension's law); otherwise
    Exudyn's bilateral spring-damper. Returns ``(SC, mbs, info)``, ``info`` holding the
    ODE2 indices of the links (``ix``) and sprockets (``sx``), the contact and bearing
    object lists, the setup time and the profile's segment count and spread.
    """
    import exudyn as exu
    from exudyn import itemInterface as ii
    from exudyn.utilities import CreateSymbolicUserFunction

    par = plant._par
    nl = plant.n_links
    dm = plant.model.drive
    g = par[kern._G]
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    t_build = time.perf_counter()
    ground = mbs.AddObject(ii.ObjectGround())
    m_ground = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=ground))
    n_gc = mbs.AddNode(ii.NodePointGround())
    m_gc = mbs.AddMarker(ii.MarkerNodeCoordinate(nodeNumber=n_gc, coordinate=0))
    centres = [(0.0, 0.0), (plant.length, 0.0)]
    spr_nodes, spr_markers = [], []
    for q, jq in enumerate((par[kern._JH], par[kern._JT])):
        nd = mbs.AddNode(ii.NodeRigidBody2D(
            referenceCoordinates=[centres[q][0], centres[q][1], float(z0[6 * nl + q])]))
        body = mbs.AddObject(ii.ObjectRigidBody2D(nodeNumber=nd, mass=1.0, inertia=float(jq)))
        mk = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=body))
        gq = mbs.AddObject(ii.ObjectGround(referencePosition=[centres[q][0], centres[q][1], 0]))
        mbs.AddObject(ii.RevoluteJoint2D(markerNumbers=[
            mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=gq)), mk]))
        spr_nodes.append(nd)
        spr_markers.append(mk)
    kp, kd = par[kern._KPH], par[kern._KDH]

    def servo(mbs_, t, item, u, v, stiffness, damping, offset):
        ang, w = reference(t, dm.speed, dm.ramp_time)
        return float(kp * (u - ang) + kd * (v - w))

    mbs.AddObject(ii.CoordinateSpringDamper(markerNumbers=[m_gc, mbs.AddMarker(
        ii.MarkerNodeCoordinate(nodeNumber=spr_nodes[0], coordinate=2))],
        springForceUserFunction=servo))
    bodies, nodes = [], []
    for i in range(nl):
        nd = mbs.AddNode(ii.NodeRigidBody2D(referenceCoordinates=[
            float(z0[i]), float(z0[nl + i]), float(z0[2 * nl + i])]))
        body = mbs.AddObject(ii.ObjectRigidBody2D(nodeNumber=nd,
                                                  mass=float(plant.link_dry_mass[i]),
                                                  inertia=float(plant.link_inertia[i])))
        mbs.AddLoad(ii.Force(markerNumber=mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=body)),
                             loadVector=[0.0, -float(plant.link_dry_mass[i]) * g, 0.0]))
        bodies.append(body)
        nodes.append(nd)
    ah, av = par[kern._AH], par[kern._AV]
    bearings = []
    for i in range(nl):
        j = (i + 1) % nl
        ai, aj = (ah, -av) if i % 2 == 0 else (av, -ah)
        mi = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=bodies[i], localPosition=[ai, 0, 0]))
        mj = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=bodies[j], localPosition=[aj, 0, 0]))
        bearings.append(mbs.AddObject(ii.ObjectConnectorSpringDamper(
            markerNumbers=[mi, mj], referenceLength=float(par[kern._L0]),
            stiffness=float(par[kern._K]), damping=float(par[kern._C]))))
    symbolic = None
    if tension_only:
        esym = exu.symbolic

        def tension(mbs_, t, item, u, v, k, d, f0):
            return esym.max(k * u + d * v, 0.0)

        # kept alive with the system: the items hold a reference to the compiled function
        symbolic = CreateSymbolicUserFunction(mbs, tension, "springForceUserFunction",
                                              bearings[0])
        for b in bearings:
            mbs.SetObjectParameter(b, "springForceUserFunction", symbolic)
    groups = profile(plant, ls)
    _check_profile(plant, groups)
    containers = [(exu.MatrixContainer(seg), len(seg), lseg) for _, seg, lseg in groups]
    rc = float(par[kern._RE])
    deck_law = _deck_law(par)
    wheel_contacts, deck_contacts = [], []
    for i in range(0, nl, 2):
        for side in (-1.0, 1.0):
            mw = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=bodies[i],
                                                  localPosition=[side * ah, 0, 0]))
            for q in range(2):
                for mc, nseg, lseg in containers:
                    nd = mbs.AddNode(ii.NodeGenericData(initialCoordinates=[-1, 0, 0] * nseg,
                                                        numberOfDataCoordinates=3 * nseg))
                    wheel_contacts.append(mbs.AddObject(ii.ObjectContactCurveCircles(
                        markerNumbers=[spr_markers[q], mw], nodeNumber=nd, circlesRadii=[rc],
                        segmentsData=mc, contactStiffness=float(par[kern._KC] / lseg),
                        contactDamping=float(par[kern._CC] / lseg),
                        dynamicFriction=float(par[kern._MUS]),
                        frictionProportionalZone=float(par[kern._VES]),
                        visualization=ii.VObjectContactCurveCircles(show=False))))
            deck_contacts.append(mbs.AddObject(ii.CartesianSpringDamper(
                markerNumbers=[m_ground, mw], springForceUserFunction=deck_law)))
    deck_symbolic = CreateSymbolicUserFunction(mbs, deck_law, "springForceUserFunction",
                                               deck_contacts[0])
    for o in deck_contacts:
        mbs.SetObjectParameter(o, "springForceUserFunction", deck_symbolic)
    mbs.Assemble()
    info = {"ix": np.array([mbs.GetNodeODE2Index(n) for n in nodes]),
            "sx": [mbs.GetNodeODE2Index(n) for n in spr_nodes], "bearings": bearings,
            "wheel_contacts": wheel_contacts, "deck_contacts": deck_contacts,
            "symbolic": (symbolic, deck_symbolic), "setup_s": time.perf_counter() - t_build,
            "segments": sum(len(g[1]) for g in groups),
            "segment_length": {g[0]: g[2] for g in groups}}
    return SC, mbs, info


def to_exudyn(info: dict, z: np.ndarray, z0: np.ndarray, nl: int, size: int):
    """A plant state ``z`` as Exudyn's ODE2 coordinates and velocities (displacements from
    the reference configuration ``z0``)."""
    q, v = np.zeros(size), np.zeros(size)
    ix, sx = info["ix"], info["sx"]
    for c in range(3):
        q[ix + c] = z[c * nl:(c + 1) * nl] - z0[c * nl:(c + 1) * nl]
        v[ix + c] = z[(3 + c) * nl:(4 + c) * nl]
    for k in range(2):
        q[sx[k] + 2] = z[6 * nl + k] - z0[6 * nl + k]
        v[sx[k] + 2] = z[6 * nl + 2 + k]
    return q, v


def exudyn_settings(step: float, end: float, spectral_radius: float = 0.9):
    import exudyn as exu

    s = exu.SimulationSettings()
    ti = s.timeIntegration
    ti.endTime = float(end)
    ti.numberOfSteps = max(1, int(round(end / step)))
    ti.generalizedAlpha.spectralRadius = spectral_radius
    ti.newton.useModifiedNewton = True
    ti.verboseMode = 0
    s.linearSolver.solverType = exu.LinearSolverType.EigenSparse
    s.solution.file.write = False
    s.show.computationTime = False
    s.show.statistics = False
    return s


def run_exudyn(plant, z0: np.ndarray, times: np.ndarray, *, step: float = 1e-4,
               ls: float = LS, tension_only: bool = True,
               spectral_radius: float = 0.9) -> dict:
    """The same rigid-link loop in Exudyn from ``z0``; the states in the plant's layout."""
    import exudyn as exu

    nl = plant.n_links
    SC, mbs, info = build_exudyn(plant, z0, ls=ls, tension_only=tension_only)
    rows = []
    nxt = [0]

    def pre_step(mbs_, t):
        if nxt[0] < times.size and t - step >= times[nxt[0]] - step / 2:
            rows.append((np.asarray(mbs_.systemData.GetODE2Coordinates()).copy(),
                         np.asarray(mbs_.systemData.GetODE2Coordinates_t()).copy()))
            nxt[0] += 1
        return True

    mbs.SetPreStepUserFunction(pre_step)
    s = exudyn_settings(step, float(times[-1]) + step / 2, spectral_radius)
    t1, c1 = time.perf_counter(), time.process_time()
    mbs.SolveDynamic(s, solverType=exu.DynamicSolverType.GeneralizedAlpha)
    run_s, run_cpu_s = time.perf_counter() - t1, time.process_time() - c1
    if len(rows) < times.size:
        rows.append((np.asarray(mbs.systemData.GetODE2Coordinates()).copy(),
                     np.asarray(mbs.systemData.GetODE2Coordinates_t()).copy()))
    q = np.array([r[0] for r in rows])[:times.size]
    v = np.array([r[1] for r in rows])[:times.size]
    ix, sx = info["ix"], info["sx"]
    states = np.tile(z0, (times.size, 1))
    for c in range(3):
        states[:, c * nl:(c + 1) * nl] += q[:, ix + c]
        states[:, (3 + c) * nl:(4 + c) * nl] = v[:, ix + c]
    for k in range(2):
        states[:, 6 * nl + k] = z0[6 * nl + k] + q[:, sx[k] + 2]
        states[:, 6 * nl + 2 + k] = v[:, sx[k] + 2]
    return {"plant": plant, "states": states, "setup_s": info["setup_s"], "run_s": run_s,
            "run_cpu_s": run_cpu_s, "segments": info["segments"]}


def frozen_state(plant, z0: np.ndarray, states: np.ndarray, times: np.ndarray,
                 at: list[float], *, ls: float = LS) -> list[dict]:
    """The same states given to both codes: each link's force and moment (gravity,
    bearings, wheel and deck contact) from chaintension's right-hand side and from
    Exudyn's ODE2 right-hand side at that state, and the bearing tensions of both.

    Returns one row per time in ``at``: the largest differences (N, N m) and the largest
    force on a link (for scale)."""
    import exudyn as exu

    nl = plant.n_links
    SC, mbs, info = build_exudyn(plant, z0, ls=ls)
    size = mbs.systemData.ODE2Size()
    solver = exu.MainSolverImplicitSecondOrder()
    s = exudyn_settings(1e-4, 1.0)
    solver.InitializeSolver(mbs, s)
    m, inertia = plant.link_dry_mass, plant.link_inertia
    ix = info["ix"]
    rows = []
    for t in at:
        k = int(np.argmin(np.abs(times - t)))
        z = states[k]
        q, v = to_exudyn(info, z, z0, nl, size)
        mbs.systemData.SetODE2Coordinates(q, configuration=exu.ConfigurationType.Current)
        mbs.systemData.SetODE2Coordinates_t(v, configuration=exu.ConfigurationType.Current)
        mbs.systemData.SetTime(float(times[k]))
        for _ in range(2):  # the contacts' active sets from this state
            solver.PostNewton(mbs, s)
        solver.ComputeODE2RHS(mbs)
        r = np.asarray(solver.GetSystemResidual())[:size]
        fe = np.stack([r[ix], r[ix + 1], r[ix + 2]], 1)
        dz = plant.rhs(float(times[k]), z)
        fc = np.stack([dz[3 * nl:4 * nl] * m, dz[4 * nl:5 * nl] * m,
                       dz[5 * nl:6 * nl] * inertia], 1)
        te = np.array([np.linalg.norm(mbs.GetObjectOutput(b, exu.OutputVariableType.Force))
                       for b in info["bearings"]])
        tc = plant.bearing_tension(z)[0]
        d = np.abs(fe - fc)
        rows.append({"t": float(times[k]), "bearing": float(np.max(np.abs(te - tc))),
                     "force": float(np.max(np.hypot(d[:, 0], d[:, 1]))),
                     "moment": float(np.max(d[:, 2])),
                     "link": int(np.argmax(np.hypot(d[:, 0], d[:, 1]))),
                     "scale": float(np.max(np.hypot(fc[:, 0], fc[:, 1])))})
    return rows


def contact_probe(k: float = 1e9, pen: float = 1e-5, r: float = 0.024, big: float = 0.3,
                  mu: float = 0.1, v_reg: float = 0.1) -> list[tuple[str, float, float]]:
    """Exudyn's ``ObjectContactCurveCircles`` on one circle pressed ``pen`` into a flat
    curve at ``y = big`` on a body turning about the origin: the force on the circle
    (tangential, normal), against what a penalty contact with regularised Coulomb friction
    gives (``k pen``; ``-mu k pen sat(v_slip / v_reg)``, ``v_slip`` the contact point's
    slip). Returns ``(case, Exudyn's ratio to k pen (tangential), (normal))`` rows and the
    expected ratios in the case name."""
    import exudyn as exu
    from exudyn import itemInterface as ii

    def one(omega_curve, v_circle, omega_circle, segs):
        SC = exu.SystemContainer()
        mbs = SC.AddSystem()
        nd = mbs.AddNode(ii.NodeRigidBody2D(referenceCoordinates=[0, 0, 0],
                                            initialVelocities=[0, 0, omega_curve]))
        m0 = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=mbs.AddObject(
            ii.ObjectRigidBody2D(nodeNumber=nd, mass=1, inertia=1))))
        nc = mbs.AddNode(ii.NodeRigidBody2D(referenceCoordinates=[0, big + r - pen, 0],
                                            initialVelocities=[v_circle, 0, omega_circle]))
        m1 = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=mbs.AddObject(
            ii.ObjectRigidBody2D(nodeNumber=nc, mass=1, inertia=1))))
        seg = np.array(segs, float)
        lseg = float(np.hypot(seg[0, 2] - seg[0, 0], seg[0, 3] - seg[0, 1]))
        dn = mbs.AddNode(ii.NodeGenericData(initialCoordinates=[-1, 0, 0] * len(seg),
                                            numberOfDataCoordinates=3 * len(seg)))
        mbs.AddObject(ii.ObjectContactCurveCircles(
            markerNumbers=[m0, m1], nodeNumber=dn, circlesRadii=[r],
            segmentsData=exu.MatrixContainer(seg), contactStiffness=k / lseg,
            dynamicFriction=mu, frictionProportionalZone=v_reg,
            visualization=ii.VObjectContactCurveCircles(show=False)))
        mbs.Assemble()
        s = exudyn_settings(1e-4, 1.0)
        sol = exu.MainSolverImplicitSecondOrder()
        sol.InitializeSolver(mbs, s)
        for _ in range(2):
            sol.PostNewton(mbs, s)
        sol.ComputeODE2RHS(mbs)
        f = np.asarray(sol.GetSystemResidual())[3:5] / (k * pen)
        return float(f[0]), float(f[1])

    flat = [[0.05, big, -0.05, big]]
    w, rr = 1.0, big + r
    return [("one segment, at rest (expected 0, 1)", *one(0, 0, 0, flat)),
            ("two collinear segments, joint 0.3 mm off (expected 0, 1)",
             *one(0, 0, 0, [[0.05, big, 3e-4, big], [3e-4, big, -0.05, big]])),
            ("circle carried round with the turning curve, no slip (expected 0, 1)",
             *one(w, -w * rr, w, flat)),
            (f"circle at rest, curve turning, slip {w * rr:.2f} m/s (expected "
             f"{-mu * np.sign(w):.2f}, 1)", *one(w, 0, 0, flat)),
            (f"circle spinning, contact point slip {5 * r:.2f} m/s (expected "
             f"{-mu * min(5 * r / v_reg, 1):.2f}, 1)", *one(0, 0, 5.0, flat))]


def plot(path: Path, times: np.ndarray, res: dict, label: str) -> None:
    """Tension at the tight side, slack side and tail entry against time, both codes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    names = {"tight": "tight side into the head", "slack": "slack side out of the head",
             "tail": "tail entry (return strand)"}
    for ax, key in zip(axes, names):
        for code, style in (("chaintension", "-"), ("exudyn", "--")):
            ax.plot(times, res[code]["series"][key] / 1e3, style, lw=0.8, label=code)
        ax.set_ylabel(f"{names[key]}\n(kN)", fontsize=8)
    axes[0].legend(loc="upper right")
    axes[0].set_title(label, fontsize=8)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def convergence(case: str, args, times: np.ndarray, path: Path | None) -> None:
    """Each code's figures against its own numerics on one case: chaintension's RK4 step
    halved; Exudyn's step halved, its flank chords halved, its generalized-alpha without
    numerical damping (spectral radius 1). Prints each variant's change from its code's
    baseline and draws them (``path``)."""
    ns, z = (int(v) for v in case.split(":"))
    cfg = case_config(ns, z, coal=0.0, ramp=args.ramp)
    plant, z0 = matched_plant(cfg, args.sprocket_friction, args.contact_damping)

    def ct(step=None):
        st = integrate(plant, times, solver="rk4", z0=z0, step=step)
        return figures({"plant": plant, "states": st}, times, args.window)

    def ex(**kw):
        opts = {"step": args.exudyn_step, "ls": args.segment, "tension_only": True,
                "spectral_radius": 0.9} | kw
        return figures(run_exudyn(plant, z0, times, **opts), times, args.window)

    base_ct, base_ex = ct(), ex()
    variants = [("chaintension, RK4 step / 2", ct(plant.max_step / 2), base_ct),
                ("Exudyn, step / 2", ex(step=args.exudyn_step / 2), base_ex),
                ("Exudyn, flank chords / 2", ex(ls=args.segment / 2), base_ex),
                ("Exudyn, spectral radius 1", ex(spectral_radius=1.0), base_ex)]
    keys = [(row, key) for row, key, _ in ROWS]
    print(f"\nConvergence, {2 * ns + 2 * z} links, {z} pockets (change from the code's "
          f"own baseline, %); baseline Exudyn / chaintension - 1 in the last column\n")
    print("| quantity | " + " | ".join(v[0] for v in variants) + " | Exudyn vs chaintension |")
    print("|---|" + "---|" * (len(variants) + 1))
    table = np.zeros((len(keys), len(variants)))
    for r, (row, key) in enumerate(keys):
        for c, (_, fig, base) in enumerate(variants):
            table[r, c] = (fig[key] / base[key] - 1) * 100 if abs(base[key]) > 1e-12 else 0
        gap = (base_ex[key] / base_ct[key] - 1) * 100 if abs(base_ct[key]) > 1e-12 else 0
        print(f"| {row} | " + " | ".join(f"{v:+.1f}" for v in table[r]) + f" | {gap:+.1f} |")
    if path is None:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 5))
    y = np.arange(len(keys))
    hgt = 0.8 / (len(variants) + 1)
    for c, (name, _, _) in enumerate(variants):
        ax.barh(y + c * hgt, table[:, c], hgt, label=name)
    gap = [(base_ex[k] / base_ct[k] - 1) * 100 if abs(base_ct[k]) > 1e-12 else 0
           for _, k in keys]
    ax.barh(y + len(variants) * hgt, gap, hgt, color="k", label="Exudyn vs chaintension")
    ax.set_yticks(y + 0.4, [row for row, _ in keys], fontsize=7)
    ax.axvline(0, color="k", lw=0.5)
    ax.set_xlabel("change (%)")
    ax.legend(fontsize=7)
    ax.set_title(f"{2 * ns + 2 * z} links, {z} pockets: each code against its own numerics",
                 fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", nargs="+", default=["19:7", "19:9"])
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--window", type=float, nargs=2, default=(0.6, 1.0))
    ap.add_argument("--ramp", type=float, default=0.5)
    ap.add_argument("--exudyn-step", type=float, default=1e-4)
    ap.add_argument("--segment", type=float, default=LS)
    ap.add_argument("--sprocket-friction", type=float, default=0.0)
    ap.add_argument("--contact-damping", type=float, default=0.0,
                    help="wheel contact damping, fraction of critical for one link mass")
    ap.add_argument("--bilateral", action="store_true",
                    help="Exudyn's bearings two-way springs (default: tension-only)")
    ap.add_argument("--frozen", type=float, nargs="*", default=None,
                    help="also compare both codes' forces at chaintension's states at "
                         "these times (s)")
    ap.add_argument("--figure", type=Path, default=None,
                    help="tension against time, both codes, first case (PNG)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--convergence", type=Path, nargs="?", const=Path("-"), default=None,
                    help="only the convergence study on the first case (figure: PNG path)")
    ap.add_argument("--probe-contact", action="store_true",
                    help="only Exudyn's curve-circle contact on one circle (the pitfalls)")
    args = ap.parse_args(argv)
    if args.probe_contact:
        print("| case | Exudyn tangential / (k pen) | Exudyn normal / (k pen) |")
        print("|---|---|---|")
        for name, ft, fn in contact_probe():
            print(f"| {name} | {ft:+.3f} | {fn:.3f} |")
        ns, z = (int(v) for v in args.cases[0].split(":"))
        plant, _ = matched_plant(case_config(ns, z, coal=0.0, ramp=args.ramp))
        print(f"\nThe flank in Exudyn ({z} pockets): force over every overlapped chord / the "
              f"kernel's k_c pen, min / mean / max along the arc\n")
        pens = (5e-6, 2e-5, 1e-4)
        print("| chord (mm) | " + " | ".join(f"pen {p * 1e6:.0f} um" for p in pens) + " |")
        print("|---|" + "---|" * len(pens))
        for ls in (0.0005, 0.001, 0.002, 0.004):
            cells = ["{:.2f} / {:.2f} / {:.2f}".format(*flank_ratio(plant, ls, p)) for p in pens]
            print(f"| {ls * 1e3:g} | " + " | ".join(cells) + " |")
        return 0
    times = np.round(np.arange(0.0, args.duration + 5e-4, 1e-3), 12)
    if args.convergence is not None:
        convergence(args.cases[0], args, times,
                    None if str(args.convergence) == "-" else args.convergence)
        return 0
    results = {}
    for case in args.cases:
        ns, z = (int(v) for v in case.split(":"))
        cfg = case_config(ns, z, coal=0.0, ramp=args.ramp)
        t0 = time.perf_counter()
        plant, z0 = matched_plant(cfg, args.sprocket_friction, args.contact_damping)
        setup = time.perf_counter() - t0
        t1, c1 = time.perf_counter(), time.process_time()
        states = integrate(plant, times, solver="rk4", z0=z0)
        a_run = {"plant": plant, "states": states, "setup_s": setup,
                 "run_s": time.perf_counter() - t1, "run_cpu_s": time.process_time() - c1}
        print(f"\n### {2 * ns + 2 * z} links (Ns = {ns}), {z} pockets, no coal; wheel "
              f"friction {args.sprocket_friction:g}, contact damping "
              f"{args.contact_damping:g} of critical; bearings in Exudyn "
              f"{'bilateral' if args.bilateral else 'tension-only (symbolic user function)'}")
        if args.frozen is not None:
            rows = frozen_state(plant, z0, states, times, args.frozen or [0.0], ls=args.segment)
            print("\nFrozen states (chaintension's), Exudyn's forces minus chaintension's:\n")
            print("| t (s) | bearing tension, max diff (N) | link force, max diff (N) | "
                  "link moment, max diff (N m) | at link | largest link force (N) |")
            print("|---|---|---|---|---|---|")
            for r in rows:
                print(f"| {r['t']:.3f} | {r['bearing']:.3g} | {r['force']:.3g} | "
                      f"{r['moment']:.3g} | {r['link']} | {r['scale']:.3g} |")
        b_run = run_exudyn(plant, z0, times, step=args.exudyn_step, ls=args.segment,
                           tension_only=not args.bilateral)
        a, b = figures(a_run, times, args.window), figures(b_run, times, args.window)
        slack = float(np.min(plant.bearing_tension(b_run["states"][::10])))
        print(f"\nwindow {args.window[0]:g}-{args.window[1]:g} s; Exudyn h = "
              f"{args.exudyn_step:g} s, {b_run['segments']} segments a sprocket; Exudyn's "
              f"lowest bearing tension {slack / 1e3:.1f} kN\n")
        print("| quantity | chaintension multibody | Exudyn | Exudyn / chaintension - 1 |")
        print("|---|---|---|---|")
        for row, key, spec in ROWS:
            va, vb = a[key], b[key]
            rel = f"{(vb / va - 1) * 100:+.0f} %" if abs(va) > 1e-12 else "n/a"
            print(f"| {row} | {fmt(va, spec)} | {fmt(vb, spec)} | {rel} |")
        d = args.duration
        print(f"| CPU s per simulated s | {a_run['run_cpu_s'] / d:.2f} | "
              f"{b_run['run_cpu_s'] / d:.2f} | x{b_run['run_cpu_s'] / a_run['run_cpu_s']:.0f} |")
        print(f"| start-up s | {a_run['setup_s']:.1f} | {b_run['setup_s']:.1f} | |")
        sys.stdout.flush()
        if args.figure and not results:
            plot(args.figure, times, {"chaintension": a, "exudyn": b},
                 f"{2 * ns + 2 * z} links, {z} pockets, head at {cfg.drive.speed:g} rad/s, "
                 f"tail free: chaintension multibody against Exudyn "
                 f"(crosscheck_multibody_exudyn.py)")
        results[case] = {"chaintension": {k: v for k, v in a.items() if k != "series"},
                         "exudyn": {k: v for k, v in b.items() if k != "series"},
                         "links": 2 * ns + 2 * z, "pockets": z,
                         "cpu_s_per_s": [a_run["run_cpu_s"] / d, b_run["run_cpu_s"] / d]}
    if len(results) > 1:
        print("\nAll cases:\n")
        print("| quantity | " + " | ".join(
            f"{r['links']} links, z = {r['pockets']}: chaintension | Exudyn | diff"
            for r in results.values()) + " |")
        print("|---" * (1 + 3 * len(results)) + "|")
        for row, key, spec in ROWS:
            cells = []
            for r in results.values():
                va, vb = r["chaintension"][key], r["exudyn"][key]
                rel = f"{(vb / va - 1) * 100:+.0f} %" if abs(va) > 1e-12 else "n/a"
                cells += [fmt(va, spec), fmt(vb, spec), rel]
            print(f"| {row} | " + " | ".join(cells) + " |")
        print("| CPU s per simulated s | " + " | ".join(
            f"{r['cpu_s_per_s'][0]:.2f} | {r['cpu_s_per_s'][1]:.1f} | "
            f"x{r['cpu_s_per_s'][1] / r['cpu_s_per_s'][0]:.0f}" for r in results.values())
            + " |")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
