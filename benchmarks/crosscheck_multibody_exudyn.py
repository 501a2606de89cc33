"""Cross-check of the rigid-link ``multibody`` plant against Exudyn on the same model.

One chaintension configuration (``crosscheck_exudyn.case_config``: ``paper`` with ``Ns``
links a strand, ``z`` pockets, no coal, head speed-prescribed, tail free) builds both
models, and both start from the multibody plant's settled state (link poses, sprocket
angles, bearing rest length). The contact law is matched: chaintension's Hunt-Crossley
factor is set to 0 and both codes use the linear damping Exudyn's contact has,
``c_c = 2 * 0.2 * sqrt(k_c m_link)`` (0.2 of critical for one link mass).

The Exudyn model (``exudyn>=1.13``, the ``crosscheck`` extra):

- a link is a planar rigid body (``NodeRigidBody2D``, ``ObjectRigidBody2D``) of the
  plant's mass and rotary inertia, gravity a force at its centre;
- a bearing is an ``ObjectConnectorSpringDamper`` of stiffness ``k``, damping ``c`` and
  rest length ``l0`` between the horizontal link's end wire centre and the vertical link's
  end arc centre (markers on the two bodies at the plant's arms; bilateral: the run checks
  that no bearing goes slack);
- each end wire of a horizontal link is a circle of radius ``d / 2`` (a marker on its link)
  in ``ObjectContactCurveCircles`` with each sprocket's pocket profile (the plant's floor,
  flank arcs and tips, cut into segments of about ``LS``), one contact object per wire and
  sprocket, stiffness and damping per unit segment length (``k_c / l_seg``), Coulomb
  friction 0.1 regularised linearly up to 0.1 m/s (chaintension: ``tanh``); the decks are
  ground segments under the same wires;
- the sprockets and the head's speed servo as in ``crosscheck_exudyn.py``.

Run::

    python benchmarks/crosscheck_multibody_exudyn.py --cases 19:7 --duration 2 --window 1 2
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
from multibody_vs_prototype import ROWS, figures, fmt  # noqa: E402

from chaintension import build_model  # noqa: E402
from chaintension.simulation.integrate import integrate  # noqa: E402
from chaintension.simulation.plants import _multibody_kernel as kern  # noqa: E402
from chaintension.simulation.plants import make_plant  # noqa: E402

LS = 0.006
CONTACT_DAMPING = 0.2


def matched_plant(cfg):
    """The multibody plant, settled, with the linear contact damping of Exudyn's law."""
    plant = make_plant("multibody", build_model(cfg))
    z0 = plant.initial_state()
    par = plant._par
    par[kern._HC] = 0.0
    par[kern._CC] = 2 * CONTACT_DAMPING * np.sqrt(par[kern._KC] * plant.link_dry_mass.min())
    return plant, z0


def profile(plant, ls: float = LS) -> tuple[np.ndarray, np.ndarray]:
    """The plant's pocket profile (the wheel's surface: the wire centres' surfaces moved
    ``d / 2`` in), one revolution in the sprocket's body frame, segments ``[x0, y0, x1,
    y1]`` with the free side on the right, and their lengths."""
    par = plant._par
    rc = par[kern._RE]
    rf, rtip, z = par[kern._RF] - rc, par[kern._RTIP] - rc, int(par[kern._Z])
    cfx, cfy, rho = par[kern._CFX], par[kern._CFY], par[kern._RHO] - rc
    u1 = cfx - np.sqrt(rho**2 - (rf - cfy) ** 2)
    a1 = np.arctan2(rf - cfy, u1 - cfx)
    tz = np.tan(np.pi / z)

    def pieces(length):
        return np.linspace(0.0, 1.0, max(1, int(round(length / ls))) + 1)

    # the flank arc from the floor up to the tip line or to the tooth's middle line
    # (ut = un tan(pi / z)), whichever comes first: where the arcs of both sides meet below
    # the tip line the tooth is pointed, as in the kernel
    def stop(a):
        ut, un = cfx + rho * np.cos(a), cfy + rho * np.sin(a)
        return un >= rtip or ut >= un * tz

    lo, hi = a1, a1 + np.pi / 2
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if stop(mid) else (mid, hi)
    a2 = lo
    u2, n2 = cfx + rho * np.cos(a2), cfy + rho * np.sin(a2)
    s = pieces(u1)
    floor = np.stack([u1 * s, np.full_like(s, rf)], 1)
    s = pieces(rho * abs(a2 - a1))[1:]
    ang = a1 + (a2 - a1) * s
    arc = np.stack([cfx + rho * np.cos(ang), cfy + rho * np.sin(ang)], 1)
    u3 = rtip * tz
    if n2 >= rtip - 1e-12 and u2 < u3:
        s = pieces(u3 - u2)[1:]
        tip = np.stack([u2 + (u3 - u2) * s, np.full_like(s, rtip)], 1)
    else:
        tip = np.zeros((0, 2))
    half = np.concatenate([floor, arc, tip])
    one = np.concatenate([(half[::-1] * [-1, 1])[:-1], half])
    pts = []
    for j in range(z):
        al = 2 * np.pi * j / z
        ca, sa = np.cos(al), np.sin(al)
        pts.append(np.stack([one[:, 1] * ca - one[:, 0] * sa,
                             one[:, 1] * sa + one[:, 0] * ca], 1)[:-1])
    pts = np.concatenate(pts)
    seg = np.concatenate([pts, np.roll(pts, -1, 0)], 1)[:, [2, 3, 0, 1]][::-1]
    lengths = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
    keep = lengths > 1e-9
    return np.ascontiguousarray(seg[keep]), lengths[keep]


def run_exudyn(plant, z0: np.ndarray, times: np.ndarray, *, step: float = 1e-4,
               ls: float = LS) -> dict:
    """The same rigid-link loop in Exudyn from ``z0``; the states in the plant's layout."""
    import exudyn as exu
    from exudyn import itemInterface as ii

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
    for i in range(nl):
        j = (i + 1) % nl
        ai, aj = (ah, -av) if i % 2 == 0 else (av, -ah)
        mi = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=bodies[i], localPosition=[ai, 0, 0]))
        mj = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=bodies[j], localPosition=[aj, 0, 0]))
        mbs.AddObject(ii.ObjectConnectorSpringDamper(
            markerNumbers=[mi, mj], referenceLength=float(par[kern._L0]),
            stiffness=float(par[kern._K]), damping=float(par[kern._C])))
    seg, lens = profile(plant, ls)
    l_ref = float(np.median(lens))
    seg_mc = exu.MatrixContainer(seg)
    rc = float(par[kern._RE])
    xa, xb = par[kern._XA] + par[kern._RAMPW] / 2, par[kern._XB] - par[kern._RAMPW] / 2
    deck = np.array([[xb, par[kern._YU] - rc, xa, par[kern._YU] - rc],
                     [xa, par[kern._YL] - rc, xb, par[kern._YL] - rc]])
    deck_mc = exu.MatrixContainer(deck)
    kt, ctd = par[kern._KT] / (xb - xa), par[kern._CT] / (xb - xa)
    for i in range(0, nl, 2):
        for side in (-1.0, 1.0):
            mw = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=bodies[i],
                                                  localPosition=[side * ah, 0, 0]))
            for q in range(2):
                nd = mbs.AddNode(ii.NodeGenericData(initialCoordinates=[-1, 0, 0] * len(seg),
                                                    numberOfDataCoordinates=3 * len(seg)))
                mbs.AddObject(ii.ObjectContactCurveCircles(
                    markerNumbers=[spr_markers[q], mw], nodeNumber=nd, circlesRadii=[rc],
                    segmentsData=seg_mc, contactStiffness=float(par[kern._KC] / l_ref),
                    contactDamping=float(par[kern._CC] / l_ref),
                    dynamicFriction=float(par[kern._MUS]),
                    frictionProportionalZone=float(par[kern._VES]),
                    visualization=ii.VObjectContactCurveCircles(show=False)))
            nd = mbs.AddNode(ii.NodeGenericData(initialCoordinates=[-1, 0, 0] * 2,
                                                numberOfDataCoordinates=6))
            mbs.AddObject(ii.ObjectContactCurveCircles(
                markerNumbers=[m_ground, mw], nodeNumber=nd, circlesRadii=[rc],
                segmentsData=deck_mc, contactStiffness=float(kt), contactDamping=float(ctd),
                dynamicFriction=float(par[kern._MUC]),
                frictionProportionalZone=float(par[kern._VE]),
                visualization=ii.VObjectContactCurveCircles(show=False)))
    rows = []
    nxt = [0]

    def pre_step(mbs_, t):
        if nxt[0] < times.size and t - step >= times[nxt[0]] - step / 2:
            rows.append((np.asarray(mbs_.systemData.GetODE2Coordinates()).copy(),
                         np.asarray(mbs_.systemData.GetODE2Coordinates_t()).copy()))
            nxt[0] += 1
        return True

    mbs.SetPreStepUserFunction(pre_step)
    mbs.Assemble()
    ix = np.array([mbs.GetNodeODE2Index(n) for n in nodes])
    sx = [mbs.GetNodeODE2Index(n) for n in spr_nodes]
    build_s = time.perf_counter() - t_build
    s = exu.SimulationSettings()
    ti = s.timeIntegration
    ti.endTime = float(times[-1]) + step / 2
    ti.numberOfSteps = int(round(ti.endTime / step))
    ti.generalizedAlpha.spectralRadius = 0.9
    ti.newton.useModifiedNewton = True
    ti.verboseMode = 0
    s.linearSolverType = exu.LinearSolverType.EigenSparse
    s.solutionSettings.writeSolutionToFile = False
    s.displayComputationTime = False
    s.displayStatistics = False
    t1, c1 = time.perf_counter(), time.process_time()
    mbs.SolveDynamic(s, solverType=exu.DynamicSolverType.GeneralizedAlpha)
    run_s, run_cpu_s = time.perf_counter() - t1, time.process_time() - c1
    if len(rows) < times.size:
        rows.append((np.asarray(mbs.systemData.GetODE2Coordinates()).copy(),
                     np.asarray(mbs.systemData.GetODE2Coordinates_t()).copy()))
    q = np.array([r[0] for r in rows])[:times.size]
    v = np.array([r[1] for r in rows])[:times.size]
    states = np.tile(z0, (times.size, 1))
    for c in range(3):
        states[:, c * nl:(c + 1) * nl] += q[:, ix + c]
        states[:, (3 + c) * nl:(4 + c) * nl] = v[:, ix + c]
    for k in range(2):
        states[:, 6 * nl + k] = z0[6 * nl + k] + q[:, sx[k] + 2]
        states[:, 6 * nl + 2 + k] = v[:, sx[k] + 2]
    return {"plant": plant, "states": states, "setup_s": build_s, "run_s": run_s,
            "run_cpu_s": run_cpu_s, "segments": len(seg),
            "segment_spread": float(np.max(np.abs(lens / l_ref - 1)))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", nargs="+", default=["19:7", "40:9"])
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--window", type=float, nargs=2, default=(1.0, 2.0))
    ap.add_argument("--ramp", type=float, default=0.5)
    ap.add_argument("--exudyn-step", type=float, default=1e-4)
    ap.add_argument("--segment", type=float, default=LS)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    times = np.round(np.arange(0.0, args.duration + 5e-4, 1e-3), 12)
    results = {}
    for case in args.cases:
        ns, z = (int(v) for v in case.split(":"))
        cfg = case_config(ns, z, coal=0.0, ramp=args.ramp)
        t0 = time.perf_counter()
        plant, z0 = matched_plant(cfg)
        setup = time.perf_counter() - t0
        t1, c1 = time.perf_counter(), time.process_time()
        states = integrate(plant, times, solver="rk4", z0=z0)
        a_run = {"plant": plant, "states": states, "setup_s": setup,
                 "run_s": time.perf_counter() - t1, "run_cpu_s": time.process_time() - c1}
        b_run = run_exudyn(plant, z0, times, step=args.exudyn_step, ls=args.segment)
        a, b = figures(a_run, times, args.window), figures(b_run, times, args.window)
        slack = float(np.min(plant.bearing_tension(b_run["states"][::10])))
        print(f"\n### {2 * ns + 2 * z} links (Ns = {ns}), {z} pockets, no coal, linear contact "
              f"damping; window {args.window[0]:g}-{args.window[1]:g} s; Exudyn h = "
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
        results[case] = {"chaintension": {k: v for k, v in a.items() if k != "series"},
                         "exudyn": {k: v for k, v in b.items() if k != "series"}}
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
