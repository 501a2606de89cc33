"""The pieces of ``crosscheck_multibody_exudyn.py``'s Exudyn model that stand in for the
multibody kernel's contact laws, and their checks against the kernel: the pocket profile
for Exudyn's ``ObjectContactCurveCircles`` (:func:`profile`, checked segment by segment by
:func:`_check_profile`), what Exudyn's chord sum makes of the kernel's flank
(:func:`flank_ratio`) and the kernel's deck law as an Exudyn symbolic user function
(:func:`_deck_law`). Geometry needs no Exudyn; :func:`_deck_law` imports it.
"""

from __future__ import annotations

import numpy as np

from chaintension.simulation.plants import _multibody_kernel as kern

#: Chord length of the flank arcs in Exudyn's profile (m).
LS = 0.001


def profile(plant, ls: float = LS) -> list[tuple[str, np.ndarray, float]]:
    """The plant's pocket profile (the wheel's surface: the wire centres' surfaces moved
    ``d / 2`` in), one revolution in the sprocket's body frame, as groups of segments
    ``[x0, y0, x1, y1]`` (free side on the right), each group's segments of one length.

    Exudyn's ``ObjectContactCurveCircles`` (1.13.6) sums the force ``l_seg k pen`` over
    every segment a circle overlaps (measured: a circle over the joint of two collinear
    segments gets 1.8x the force of one segment): so the straight pieces (pocket floor,
    tooth tip) are one segment each, only the flank arcs are cut (into equal chords of
    about ``ls``), and each group goes to its own contact object with stiffness ``k_c /
    l_seg``, so that every segment has the kernel's stiffness ``k_c``.

    Returns ``[(name, segments (S, 4) m, segment length m), ...]``.
    """
    par = plant._par
    rc = par[kern._RE]
    rf, rtip, z = par[kern._RF] - rc, par[kern._RTIP] - rc, int(par[kern._Z])
    cfx, cfy, rho = par[kern._CFX], par[kern._CFY], par[kern._RHO] - rc
    u1 = cfx - np.sqrt(rho**2 - (rf - cfy) ** 2)
    a1 = np.arctan2(rf - cfy, u1 - cfx)
    tz = np.tan(np.pi / z)

    # the flank arc from the floor up to the tip line or to the tooth's middle line
    # (ut = un tan(pi / z)), whichever comes first: where the arcs of both sides meet below
    # the tip line the tooth is pointed, as in the kernel
    def stop(a):
        ut, un = cfx + rho * np.cos(a), cfy + rho * np.sin(a)
        return un >= rtip or ut >= un * tz

    # from the floor's end the flank climbs: n grows as the angle about cf falls (the floor
    # meets the arc left of its centre)
    lo, hi = 0.0, np.pi / 2
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if stop(a1 - mid) else (mid, hi)
    a2 = a1 - lo
    u2, n2 = cfx + rho * np.cos(a2), cfy + rho * np.sin(a2)
    u3 = rtip * tz
    s = np.linspace(0.0, 1.0, max(1, int(round(rho * abs(a2 - a1) / ls))) + 1)
    ang = a1 + (a2 - a1) * s
    arc = np.stack([cfx + rho * np.cos(ang), cfy + rho * np.sin(ang)], 1)  # floor -> tip
    # one pocket in its frame (tangential u, normal n): pieces going towards +u, the free
    # side (away from the wheel) then on the right
    pieces = {"floor": [np.array([[-u1, rf], [u1, rf]])],
              "flank": [arc, (arc * [-1, 1])[::-1]]}
    if n2 >= rtip - 1e-12 and u2 < u3:
        pieces["tip"] = [np.array([[u2, rtip], [u3, rtip]]),
                         np.array([[-u3, rtip], [-u2, rtip]])]

    def segments(poly):
        return np.concatenate([poly[:-1], poly[1:]], 1)

    groups = []
    for name, polys in pieces.items():
        one = np.concatenate([segments(pl) for pl in polys])
        rows = []
        for j in range(z):
            al = 2 * np.pi * j / z
            ca, sa = np.cos(al), np.sin(al)
            for e in (0, 2):  # (u, n) -> body frame: n along the pocket's axis at al
                u, n = one[:, e], one[:, e + 1]
                rows.append(np.stack([n * ca - u * sa, n * sa + u * ca], 1))
            rows[-2] = np.concatenate([rows[-2], rows[-1]], 1)
            rows.pop()
        seg = np.concatenate(rows)
        lengths = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
        keep = lengths > 1e-9
        groups.append((name, np.ascontiguousarray(seg[keep]), float(np.mean(lengths[keep]))))
    return groups


def _check_profile(plant, groups, tol: float = 5e-6) -> None:
    """Every segment against the kernel's surfaces (the wire centre's surfaces, in the
    nearest pocket's frame ``u, n``): a wire centre ``d / 2 + tol`` to the right of a
    segment's midpoint (Exudyn's exterior side) lies on that segment's kernel surface
    (floor ``n = r_f``; flank ``|q - c_f| = rho`` above the floor and past ``a / 2``),
    within ``tol`` plus the chord's sagitta, and ``d / 2 - tol`` to the right it
    penetrates it (flank chords within ``d / 2`` of the floor's end, where such a wire is
    on the floor, excepted). Raises RuntimeError naming the first segment that fails."""
    par = plant._par
    rc, z, rf = par[kern._RE], par[kern._Z], par[kern._RF]
    cfx, cfy, rho = par[kern._CFX], par[kern._CFY], par[kern._RHO]
    for name, seg, lseg in groups:
        sag = lseg**2 / (8 * (rho - rc)) if name == "flank" else 0.0
        d = seg[:, 2:] - seg[:, :2]
        right = np.stack([d[:, 1], -d[:, 0]], 1) / np.hypot(d[:, 0], d[:, 1])[:, None]
        mid = (seg[:, :2] + seg[:, 2:]) / 2
        for j in range(len(seg)):
            gaps, corner = [], False
            for off in (rc + tol, rc - tol):
                q = mid[j] + off * right[j]
                al = 2 * np.pi / z * np.round(np.arctan2(q[1], q[0]) * z / (2 * np.pi))
                u = -q[0] * np.sin(al) + q[1] * np.cos(al)
                n = q[0] * np.cos(al) + q[1] * np.sin(al)
                if name == "floor":
                    gaps.append(n - rf)
                else:
                    flank_ok = n >= rf - tol and abs(u) > par[kern._A] / 2
                    # within d / 2 of the floor's end a wire on the flank is on the floor
                    corner = corner or (not flank_ok and n > rf - rc)
                    dq = np.hypot(abs(u) - cfx, n - cfy)
                    gaps.append(dq - rho if flank_ok else np.inf)
            ok = corner or ((abs(gaps[0] - tol) <= tol + sag + 1e-9) and gaps[1] < 0)
            if not ok:
                raise RuntimeError(f"profile group {name}, segment {j}: not the kernel's "
                                   f"wheel surface (gaps {gaps[0]:.3g}, {gaps[1]:.3g} m)")


def _deck_law(par: np.ndarray):
    """The kernel's deck law on one end wire as the ``springForceUserFunction`` of an
    Exudyn ``CartesianSpringDamper`` from a ground point at the origin to the wire's
    centre (written with ``exudyn.symbolic`` so that Exudyn compiles it): the decks at
    ``y = y_u`` and ``y = y_l`` between ``x_a`` and ``x_b``, their support ramped in over
    ``w`` at both ends, ``F_n = w (k_t pen - c_t y')`` while ``0 < pen < band`` and
    ``F_n > 0``, friction ``-mu F_n tanh(x' / v_e)``. Exudyn's curve-circle contact was
    not used: its deck end is a segment end point, a corner that pushed wires sideways by
    up to 232 kN where the kernel's half plane has a ramp. Differences left: the friction
    acts at the wire's centre and slips with it (the kernel: at the contact point, ``d /
    2`` below, with the link's spin), so the deck friction's moment ``F_f d / 2`` is not
    in Exudyn's model."""
    import exudyn as exu

    esym = exu.symbolic
    xa, xb, rw = (float(par[i]) for i in (kern._XA, kern._XB, kern._RAMPW))
    yu, yl, band = (float(par[i]) for i in (kern._YU, kern._YL, kern._BAND))
    kt, ct, mu, ve = (float(par[i]) for i in (kern._KT, kern._CT, kern._MUC, kern._VE))

    def deck(mbs, t, item, u, v, k, d, offset):
        x, y = u[0], u[1]
        pen = esym.IfThenElse(y > 0, esym.Real(yu), esym.Real(yl)) - y
        w = (esym.max(esym.min((x - xa) / rw, 1.0), 0.0)
             * esym.max(esym.min((xb - x) / rw, 1.0), 0.0))
        fn = w * (kt * pen - ct * v[1])
        fn = esym.IfThenElse((pen > 0) * (pen < band) * (fn > 0), fn, esym.Real(0.0))
        ff = -mu * fn * esym.tanh(v[0] / ve)
        return [-ff, -fn, 0.0]  # the connector's force acts on the wire with a minus

    return deck


def flank_ratio(plant, ls: float, pen: float) -> tuple[float, float, float]:
    """What Exudyn's curve-circle contact makes of the kernel's flank: wire centres
    ``pen`` inside the kernel's flank arc (pocket 0, along the arc from the floor), the
    kernel's force ``k_c pen`` against Exudyn's ``sum_j l_j (k_c / l_j) pen_j`` over every
    chord of :func:`profile` the wire overlaps (geometry only, no Exudyn needed).
    Returns the ratio's (min, mean, max)."""
    par = plant._par
    rc, kc, z = par[kern._RE], par[kern._KC], par[kern._Z]
    cfx, cfy, rho, rf = par[kern._CFX], par[kern._CFY], par[kern._RHO], par[kern._RF]
    flank = dict((g[0], g[1]) for g in profile(plant, ls))["flank"]
    a, d = flank[:, :2], flank[:, 2:] - flank[:, :2]
    a1 = np.arctan2(rf - cfy, -np.sqrt(rho**2 - (rf - cfy) ** 2))
    out = []
    for da in np.linspace(0.0, 0.5, 41)[1:-1]:
        u = cfx + (rho - pen) * np.cos(a1 - da)
        n = cfy + (rho - pen) * np.sin(a1 - da)
        if u > n * np.tan(np.pi / z):  # past the tooth's middle: the other pocket's
            continue
        f = kern._pocket(n, u, 0.0, 0.0, 0.0, 0.0, 0.0, par)
        if f[0] == 0.0 and f[1] == 0.0:
            continue
        p = np.array([n, u])
        t = np.clip(np.sum((p - a) * d, 1) / np.sum(d * d, 1), 0.0, 1.0)
        dist = np.hypot(*(a + t[:, None] * d - p).T)
        out.append(np.sum(np.clip(rc - dist, 0.0, None)) * kc / np.hypot(f[0], f[1]))
    return float(np.min(out)), float(np.mean(out)), float(np.max(out))
