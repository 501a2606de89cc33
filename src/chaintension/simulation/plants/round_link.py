"""The rigid round link of the ``multibody`` plant: its rotary inertia, the span it takes
seated on a wheel, the links laid on the ideal path round the wheels, and the
Hunt-Crossley contact law's damping for a restitution (pure functions of the link's and
the wheel's dimensions; MODEL.md section 7.4)."""

from __future__ import annotations

import numpy as np

from ...errors import SimulationError

__all__ = ["hunt_crossley_alpha", "ideal_path_state", "restitution", "round_link_inertia",
           "seat_angles"]


def restitution(alpha_v: float) -> float:
    """Coefficient of restitution of a normal impact on the linear Hunt-Crossley contact
    ``F = k pen (1 + alpha pen')`` at impact speed ``v``, as a function of ``alpha v``
    (dimensionless; mass and stiffness drop out): the rebound speed of
    ``x'' = -x (1 + alpha_v x')``, ``x(0) = 0``, ``x'(0) = 1``, at separation, the force
    never pulling. About ``1 - 2 alpha v / 3`` for ``alpha v << 1``."""
    from scipy.integrate import solve_ivp

    def f(_, y):
        return [y[1], -y[0] * max(1.0 + alpha_v * y[1], 0.0)]

    def out(_, y):
        return y[0]

    out.terminal, out.direction = True, -1
    sol = solve_ivp(f, (0.0, 20.0), [0.0, 1.0], events=out, rtol=1e-10, atol=1e-12,
                    first_step=1e-6)
    if not sol.t_events[0].size:
        raise SimulationError(f"alpha v = {float(alpha_v)}: the contact does not separate")
    return float(-sol.y_events[0][0][1])


def hunt_crossley_alpha(e: float, speed: float) -> float:
    """The Hunt-Crossley damping factor ``alpha`` (s/m) that gives restitution ``e`` at the
    impact speed ``speed`` (m/s): :func:`restitution` inverted by bisection."""
    from scipy.optimize import brentq

    if not (0.0 < e < 1.0 and speed > 0):
        raise SimulationError(f"restitution {float(e)} at {float(speed)} m/s: expected "
                              f"0 < e < 1 and a speed > 0")
    return float(brentq(lambda a: restitution(a) - e, 0.0, 20.0, xtol=1e-10)) / speed


def round_link_inertia(mass: float, pitch: float, wire: float, inner_width: float, *,
                       in_plane: bool) -> float:
    """Rotary inertia (kg m^2) of a round link about the drive-plane normal through its
    centre: its mass spread evenly along the wire's centre-line, a stadium of straight
    legs ``pitch - inner_width`` and end arcs of radius ``(inner_width + wire) / 2``.

    ``in_plane``: the link lies in the drive plane (vertical link; polar moment), or
    across it (horizontal link; only the spread along the link counts).
    """
    s = pitch - inner_width
    r = (inner_width + wire) / 2
    length = 2 * s + 2 * np.pi * r
    lam = mass / length
    along = lam * (2 * s**3 / 12 + 2 * r * (np.pi * s**2 / 4 + 2 * s * r + np.pi * r**2 / 2))
    across = lam * (2 * s * r**2 + np.pi * r**3)
    return float(along + across if in_plane else along)


def seat_angles(pitch: float, wire: float, pockets: int) -> tuple[float, float]:
    """Half the angular spans ``(psi, chi)`` (rad) of a seated horizontal and of a vertical
    link round a wheel of ``pockets`` pockets: the end wires (centres ``p + d`` apart along
    a horizontal link, ``p - d`` across a vertical one) on one circle, ``psi + chi = pi /
    z``. The pocket floor is the horizontal link's chord; the wheel is made for the chain."""
    ratio = (pitch - wire) / (pitch + wire)
    target = np.pi / pockets
    lo, hi = 0.0, target
    for _ in range(80):  # bisection: psi + asin(ratio sin psi) increases with psi
        mid = (lo + hi) / 2
        if mid + np.arcsin(ratio * np.sin(mid)) < target:
            lo = mid
        else:
            hi = mid
    psi = (lo + hi) / 2
    return float(psi), float(target - psi)


def ideal_path_state(links_per_strand: int, pockets: int, length: float,
                     seat: tuple[float, float], polygon_radius: float, deck: float,
                     n_states: int) -> np.ndarray:
    """The multibody plant's state with the links on the ideal path (pure): round each
    wheel the horizontal links seated in the pockets and the vertical ones straight
    between them (the end wires on the circle of radius ``R_q``, ``polygon_radius``), the
    strands' end wires on the decks (``y = -deck, +deck``, m), the links' chords (``p +
    d`` and ``p - d``) scaled by one factor per strand to fit; the sprockets phased so
    that their pockets hold the horizontal links. Link ``Ns - 1`` is centred under the
    tail (at ``x = length``), ``2 Ns + z - 1`` over the head; ``seat`` is
    :func:`seat_angles`' ``(psi, chi)``. Returns ``(n_states,)``: centres, rotations,
    the sprockets' angles, the rest 0.
    """
    ns, zp, L = links_per_strand, pockets, length
    nl = 2 * ns + 2 * zp
    psi, chi = seat
    rq = polygon_radius
    half = np.where(np.arange(nl) % 2 == 0, psi, chi)  # half the span of link i
    chord = np.where(np.arange(nl) % 2 == 0, 2 * rq * np.sin(psi), 2 * rq * np.sin(chi))
    q = np.zeros((nl, 2))  # end wire centre of bearing i (front of link i)
    sprocket_phase = []
    for first, cx0, a0 in ((ns - 1, L, -np.pi / 2), (2 * ns + zp - 1, 0.0, np.pi / 2)):
        ang = a0 - half[first]  # back of the link centred under (over) the wheel
        q[(first - 1) % nl] = cx0 + rq * np.cos(ang), rq * np.sin(ang)
        h = first if first % 2 == 0 else first + 1  # a horizontal link on the wrap
        for i in range(first, first + zp + 1):
            ang += 2 * half[i % nl]
            q[i % nl] = cx0 + rq * np.cos(ang), rq * np.sin(ang)
        sprocket_phase.append(a0 + (h - first) * np.pi / zp)
    # the strands: the end wires on the decks (y = -r_f, +r_f) between the wraps, each
    # link its chord times one factor per strand (the take-up absorbs it)
    for a, b, level in ((nl - 1, ns - 2, -deck),
                        (ns + zp - 1, 2 * ns + zp - 2, deck)):
        idx = np.arange(a + 1, b + 1 + (nl if b < a else 0)) % nl  # links a+1 .. b
        ys = np.concatenate([[q[a, 1]], np.full(idx.size - 1, level), [q[b, 1]]])
        dy = np.diff(ys)
        span = abs(q[b, 0] - q[a, 0])
        c = chord[idx]
        f = 1.0
        for _ in range(50):  # Newton on the common factor f
            dx = np.sqrt((c * f) ** 2 - dy**2)
            f -= (dx.sum() - span) / np.sum(c**2 * f / dx)
        xs = q[a, 0] + np.sign(q[b, 0] - q[a, 0]) * np.cumsum(
            np.sqrt((c * f) ** 2 - dy**2))
        q[idx[:-1], 0], q[idx[:-1], 1] = xs[:-1], ys[1:-1]
    back = np.roll(q, 1, 0)
    centre = (back + q) / 2
    theta = np.unwrap(np.arctan2(q[:, 1] - back[:, 1], q[:, 0] - back[:, 0]))
    z = np.zeros(n_states)
    z[:nl], z[nl:2 * nl], z[2 * nl:3 * nl] = centre[:, 0], centre[:, 1], theta
    z[6 * nl], z[6 * nl + 1] = sprocket_phase[1], sprocket_phase[0]
    return z
