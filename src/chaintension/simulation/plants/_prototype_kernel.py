"""Numba kernels of the virtual-prototype plant (:mod:`chaintension.simulation.plants.prototype`).

The right-hand side of the planar multibody chain and its fixed-step RK4 loop, compiled
with numba because a Python loop over joints and steps would be thousands of times slower
(no maintained library integrates penalty-contact chain drives at this size; see the plant
module for the model). The parameter vector layout is shared with the plant.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Chain-sprocket friction coefficient and its regularisation speed (m/s).
SPROCKET_FRICTION = 0.1
SPROCKET_SLIP_SPEED = 0.1
#: Flank clearance (the arc radius is ``p - 2 FLANK_CLEARANCE d``), in wire diameters;
#: tooth tip above the joint centre-line, in wire diameters.
FLANK_CLEARANCE = 0.05
TOOTH_TIP = 1.0
#: Deck bounce frequency per link mass (rad/s) and its damping ratio.
DECK_FREQUENCY = 2000.0
DECK_DAMPING = 0.5
#: Damping ratio of the sprocket contact for one link mass.
CONTACT_DAMPING = 0.2
#: Prescribed-speed drives: bandwidth (rad/s) and damping ratio of the PD servo that
#: enforces the sprocket angle; its torque is the constraint's reaction.
SPEED_SERVO_BANDWIDTH = 200.0
SPEED_SERVO_DAMPING = 0.7

# parameter vector layout
(_K, _C, _L0, _G, _KC, _CC, _MUS, _VES, _KT, _CT, _VE, _RF, _RTIP, _A, _Z, _XT, _JH, _JT,
 _XA, _XB, _RAMPW, _YU, _YL, _BAND, _DMODE, _SPEED, _RAMPT, _GH, _GT, _TSH, _TST, _TAH,
 _TAT, _MUC, _MUCOAL, _ALPHA, _LOCK, _RSEARCH, _DRH, _DRT, _CFX, _CFY, _RHO,
 _KPH, _KPT, _KDH, _KDT, _BRK, _JX0, _JX1, _JSIDE, _JF) = range(52)
_NPAR = 52
# _BRK: the broken link (-1: none); _JX0.._JF: a stretch of deck (x from _JX0 to _JX1 on
# the carrying deck, _JSIDE = 1, or the return deck, -1) whose friction is _JF times
# (a jam or a heap: scenario events, prototype.py)
#: State offsets after the ``4 N`` joint coordinates: sprocket angles and speeds, the seven
#: energy integrals, and the speed servo's reference angles at ``t = 0`` (constant states,
#: so that the reference travels with the state through a run cut into blocks).
_NSPROCKET, _NENERGY, _NANCHOR = 4, 7, 2


@njit(cache=True)
def _ramp(x, xa, xb, width):
    """Support weight of the decks at ``x`` and its slope: 0 outside, ramps over width."""
    if x <= xa or x >= xb:
        return 0.0, 0.0
    w1 = (x - xa) / width
    w2 = (xb - x) / width
    d1 = 1.0 / width
    d2 = -1.0 / width
    if w1 >= 1.0:
        w1, d1 = 1.0, 0.0
    if w2 >= 1.0:
        w2, d2 = 1.0, 0.0
    return w1 * w2, d1 * w2 + w1 * d2


@njit(cache=True)
def _table(x, xs, ys):
    """Piecewise-linear table value and slope, held constant beyond the ends."""
    n = xs.shape[0]
    if n == 1 or x <= xs[0]:
        return ys[0], 0.0
    if x >= xs[n - 1]:
        return ys[n - 1], 0.0
    j = np.searchsorted(xs, x) - 1
    s = (ys[j + 1] - ys[j]) / (xs[j + 1] - xs[j])
    return ys[j] + s * (x - xs[j]), s


@njit(cache=True)
def _pocket(rx, ry, vx, vy, phi, om, par):
    """Contact force of one sprocket on one joint.

    Returns ``(Fx, Fy, torque on the sprocket, power absorbed by the contact)``.
    """
    z = par[_Z]
    rf, rtip, a = par[_RF], par[_RTIP], par[_A]
    kc, cc, mus, ves = par[_KC], par[_CC], par[_MUS], par[_VES]
    dth = 2.0 * math.pi / z
    theta = math.atan2(ry, rx)
    j = math.floor((theta - phi) / dth + 0.5)
    al = phi + j * dth
    ca, sa = math.cos(al), math.sin(al)
    un = rx * ca + ry * sa
    if un >= rtip:
        return 0.0, 0.0, 0.0, 0.0
    ut = -rx * sa + ry * ca
    vrx = vx + om * ry
    vry = vy - om * rx
    vn = vrx * ca + vry * sa
    vt = -vrx * sa + vry * ca
    aut = abs(ut)
    fr = 0.0
    ft = 0.0
    pen = rf - un
    if pen > 0.0:  # pocket floor (the wheel body is solid below the floor line)
        fn = kc * pen - cc * vn
        if fn > 0.0:
            fr = fn
            ft = -mus * fn * math.tanh(vt / ves)
    # flanks: arcs of radius rho about the neighbouring pockets' nearest seats
    sg = 1.0 if ut > 0.0 else -1.0
    qt = ut - sg * par[_CFX]
    qn = un - par[_CFY]
    dq = math.sqrt(qt * qt + qn * qn)
    pen_f = par[_RHO] - dq
    if pen_f > 0.0 and aut > 0.5 * a:
        pen_t = rtip - un
        if pen_f < pen_t:  # flank: push away from the arc centre
            et, en = qt / dq, qn / dq
            vpen = -(vt * et + vn * en)
            fn = kc * pen_f + cc * vpen
            if fn > 0.0:
                fric = -mus * fn * math.tanh((-vt * en + vn * et) / ves)
                ft += fn * et - fric * en
                fr += fn * en + fric * et
        elif pen <= 0.0:  # tooth tip
            fn = kc * pen_t - cc * vn
            if fn > 0.0:
                fr += fn
                ft -= mus * fn * math.tanh(vt / ves)
    if fr == 0.0 and ft == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    fx = fr * ca - ft * sa
    fy = fr * sa + ft * ca
    return fx, fy, -(rx * fy - ry * fx), -(fx * vrx + fy * vry)


@njit(cache=True)
def _rhs(t, z, dz, par, mdry, cx, cm, st, sm):
    """Right-hand side ``dz = f(t, z)`` of the prototype (layout in the module docstring)."""
    n = mdry.shape[0]
    n2, n3, n4 = 2 * n, 3 * n, 4 * n
    k, c, l0, g = par[_K], par[_C], par[_L0], par[_G]
    kt, ct, ve = par[_KT], par[_CT], par[_VE]
    xa, xb, rw = par[_XA], par[_XB], par[_RAMPW]
    yu, yl, band = par[_YU], par[_YL], par[_BAND]
    muc, mucoal = par[_MUC], par[_MUCOAL]
    xt, rs2 = par[_XT], par[_RSEARCH] ** 2
    locked = par[_LOCK] > 0.5
    alpha = par[_ALPHA]
    ph, pt, wh, wt = z[n4], z[n4 + 1], z[n4 + 2], z[n4 + 3]
    for i in range(n):
        dz[i] = z[n2 + i]
        dz[n + i] = z[n3 + i]
        dz[n2 + i] = 0.0
        dz[n3 + i] = 0.0
    d_link = 0.0
    brk = int(par[_BRK])
    jx0, jx1, jside, jf = par[_JX0], par[_JX1], par[_JSIDE], par[_JF]
    for i in range(n):
        if i == brk:  # a broken link carries nothing
            continue
        j = i + 1 if i + 1 < n else 0
        dx = z[j] - z[i]
        dy = z[n + j] - z[n + i]
        ln = math.sqrt(dx * dx + dy * dy)
        ux, uy = dx / ln, dy / ln
        ld = (z[n2 + j] - z[n2 + i]) * ux + (z[n3 + j] - z[n3 + i]) * uy
        e = ln - l0
        tn = k * e + c * ld
        if tn < 0.0:
            tn = 0.0
        dz[n2 + i] += tn * ux
        dz[n3 + i] += tn * uy
        dz[n2 + j] -= tn * ux
        dz[n3 + j] -= tn * uy
        d_link += tn * ld - (k * e * ld if e > 0.0 else 0.0)
    m_h = 0.0
    m_t = 0.0
    w_tr = 0.0
    w_sp = 0.0
    w_g = 0.0
    s_coal = 0.0
    for i in range(n):
        x, y, vx, vy = z[i], z[n + i], z[n2 + i], z[n3 + i]
        md = mdry[i]
        mc = 0.0
        w, wd = _ramp(x, xa, xb, rw)
        if y > 0.0 and w > 0.0:
            cv, cs = _table(x, cx, cm)
            mc = w * cv
            s_coal += 0.5 * (wd * cv + w * cs) * vx * (vx * vx + vy * vy)
        m = md + mc
        fx = dz[n2 + i]
        fy = dz[n3 + i] - m * g
        w_g -= m * g * vy
        if w > 0.0:
            pen = (yu if y > 0.0 else yl) - y
            if pen > 0.0 and pen < band:
                fn = w * (kt * pen - ct * vy)
                if fn > 0.0:
                    ff = -(muc * md + mucoal * mc) / m * fn * math.tanh(vx / ve)
                    if jf != 1.0 and jside * y > 0.0 and jx0 <= x < jx1:
                        ff *= jf
                    fy += fn
                    fx += ff
                    w_tr -= fn * vy + ff * vx
        if x * x + y * y < rs2:
            cfx, cfy, tq, pw = _pocket(x, y, vx, vy, ph, wh, par)
            fx += cfx
            fy += cfy
            m_h += tq
            w_sp += pw
        elif (x - xt) * (x - xt) + y * y < rs2:
            cfx, cfy, tq, pw = _pocket(x - xt, y, vx, vy, pt, wt, par)
            fx += cfx
            fy += cfy
            m_t += tq
            w_sp += pw
        if locked:
            fx -= alpha * m * vx
            fy -= alpha * m * vy
        dz[n2 + i] = fx / m
        dz[n3 + i] = fy / m
    for q in range(_NSPROCKET + _NENERGY + _NANCHOR):
        dz[n4 + q] = 0.0  # the reference angles (the last two) stay constant
    if locked:  # settling: sprockets free but damped, no drive
        dz[n4] = wh
        dz[n4 + 1] = wt
        dz[n4 + 2] = m_h / par[_JH] - alpha * wh
        dz[n4 + 3] = m_t / par[_JT] - alpha * wt
    else:
        mode = par[_DMODE]
        if mode == 0.0:
            rt = par[_RAMPT]
            frac = 1.0 if rt <= 0.0 else min(max(t / rt, 0.0), 1.0)
            md_h = par[_GH] * (frac * par[_SPEED] * par[_DRH] - wh)
            md_t = par[_GT] * (frac * par[_SPEED] * par[_DRT] - wt)
        elif mode == 1.0:
            ramping = t < par[_RAMPT]
            md_h = par[_TSH] + (par[_TAH] if ramping else 0.0)
            md_t = par[_TST] + (par[_TAT] if ramping else 0.0)
        elif mode == 3.0:
            # prescribed speed: a stiff PD servo on the ramped reference angle; its torque
            # is the constraint's reaction (penalty form of the speed constraint). The
            # reference is phi_ref0 + angle(t) on absolute time, phi_ref0 a constant state.
            rt = par[_RAMPT]
            if rt <= 0.0:
                frac, ang = 1.0, t
            elif t < rt:
                frac, ang = t / rt, t * t / (2.0 * rt)
            else:
                frac, ang = 1.0, t - rt / 2.0
            wref, aref = frac * par[_SPEED], ang * par[_SPEED]
            na = n4 + _NSPROCKET + _NENERGY
            md_h = par[_DRH] * (par[_KPH] * (z[na] + aref - ph) + par[_KDH] * (wref - wh))
            md_t = par[_DRT] * (par[_KPT] * (z[na + 1] + aref - pt) + par[_KDT] * (wref - wt))
        else:
            md_h = _table(t, st, sm[:, 0])[0]
            md_t = _table(t, st, sm[:, 1])[0]
        dz[n4] = wh
        dz[n4 + 1] = wt
        dz[n4 + 2] = (md_h + m_h) / par[_JH]
        dz[n4 + 3] = (md_t + m_t) / par[_JT]
        dz[n4 + 4] = md_h * wh
        dz[n4 + 5] = md_t * wt
    dz[n4 + 6] = d_link
    dz[n4 + 7] = w_tr
    dz[n4 + 8] = w_sp
    dz[n4 + 9] = w_g
    dz[n4 + 10] = s_coal


@njit(cache=True)
def _rk4_run(times, z0, h_max, out, par, mdry, cx, cm, st, sm):
    """Classical RK4 from ``z0`` at ``times[0]``; fills ``out[k]`` with the state at
    ``times[k]``. Each sample interval is cut into equal steps no longer than ``h_max``.
    Returns ``False`` if the state became non-finite."""
    nz = z0.shape[0]
    z = z0.copy()
    k1 = np.empty(nz)
    k2 = np.empty(nz)
    k3 = np.empty(nz)
    k4 = np.empty(nz)
    tmp = np.empty(nz)
    out[0, :] = z
    for s in range(times.shape[0] - 1):
        t0, t1 = times[s], times[s + 1]
        sub = max(1, int(math.ceil((t1 - t0) / h_max - 1e-9)))
        h = (t1 - t0) / sub
        for j in range(sub):
            t = t0 + j * h
            _rhs(t, z, k1, par, mdry, cx, cm, st, sm)
            for q in range(nz):
                tmp[q] = z[q] + 0.5 * h * k1[q]
            _rhs(t + 0.5 * h, tmp, k2, par, mdry, cx, cm, st, sm)
            for q in range(nz):
                tmp[q] = z[q] + 0.5 * h * k2[q]
            _rhs(t + 0.5 * h, tmp, k3, par, mdry, cx, cm, st, sm)
            for q in range(nz):
                tmp[q] = z[q] + h * k3[q]
            _rhs(t + h, tmp, k4, par, mdry, cx, cm, st, sm)
            for q in range(nz):
                z[q] += h / 6.0 * (k1[q] + 2.0 * k2[q] + 2.0 * k3[q] + k4[q])
        out[s + 1, :] = z
        if not np.all(np.isfinite(z)):
            return False
    return True


def _loop_coordinate(x, y, length, radius, wrap):
    """Distance along the ideal loop from the head's departure point (m) of points
    ``(x, y)``, and the unit tangent in the direction of travel there.

    ``length`` is the straight strand (``Ns p``), ``radius`` the effective radius
    ``z p / pi`` (half wrap ``wrap = pi radius``). Arrays broadcast.
    """
    th_h = np.mod(np.arctan2(y, x) - np.pi / 2, 2 * np.pi)  # head: 0 at top, pi at bottom
    th_t = np.arctan2(y, x - length) + np.pi / 2  # tail: 0 at bottom, pi at top
    s = np.where(y < 0, x, length + wrap + (length - x))
    tx = np.where(y < 0, 1.0, -1.0)
    ty = np.zeros_like(s)
    head, tail = x < 0, x > length
    s = np.where(head, 2 * length + wrap + radius * np.clip(th_h, 0, np.pi), s)
    s = np.where(tail, length + radius * np.clip(th_t, 0, np.pi), s)
    ang_h = np.arctan2(y, x)
    ang_t = np.arctan2(y, x - length)
    tx = np.where(head, -np.sin(ang_h), np.where(tail, -np.sin(ang_t), tx))
    ty = np.where(head, np.cos(ang_h), np.where(tail, np.cos(ang_t), ty))
    return np.mod(s, 2 * length + 2 * wrap), tx, ty


@njit(cache=True)
def _contact_forces(z, par, nj):
    """Sprocket contact force on every joint, shape (nj, 2), N (same law as ``_rhs``)."""
    n4 = 4 * nj
    ph, pt, wh, wt = z[n4], z[n4 + 1], z[n4 + 2], z[n4 + 3]
    xt = par[_XT]
    rs2 = par[_RSEARCH] * par[_RSEARCH]
    out = np.zeros((nj, 2))
    for i in range(nj):
        x, y, vx, vy = z[i], z[nj + i], z[2 * nj + i], z[3 * nj + i]
        if x * x + y * y < rs2:
            cfx, cfy, _, _ = _pocket(x, y, vx, vy, ph, wh, par)
            out[i, 0], out[i, 1] = cfx, cfy
        elif (x - xt) * (x - xt) + y * y < rs2:
            cfx, cfy, _, _ = _pocket(x - xt, y, vx, vy, pt, wt, par)
            out[i, 0], out[i, 1] = cfx, cfy
    return out
