"""Numba kernels of the rigid-link plant (:mod:`chaintension.simulation.plants.multibody`).

The right-hand side of the planar chain of rigid links and its fixed-step RK4 loop,
compiled with numba: a Python loop over links and steps would be thousands of times
slower, and no maintained library integrates a penalty-contact chain drive of thousands of
rigid bodies at this cost (Exudyn, the cross-check, takes about 60 times longer on the same
loop). The parameter vector layout is shared with the plant; the model is described there.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._prototype_kernel import _ramp, _table

#: Chain-sprocket friction coefficient and its regularisation speed (m/s).
SPROCKET_FRICTION = 0.1
SPROCKET_SLIP_SPEED = 0.1
#: Flank clearance of a seated horizontal link's end wire, in wire diameters; tooth tip
#: above the link centre-line, in wire diameters (the prototype's values).
FLANK_CLEARANCE = 0.1
TOOTH_TIP = 1.0
#: Inner width of a link, in wire diameters (an assumed value typical of round-link mining
#: chain; it sets the bearing's free play ``(b - d) / 2`` and the links' rotary inertia).
INNER_WIDTH = 1.15
#: Meshing impact: coefficient of restitution ``e`` at the normal impact speed ``v_ref``
#: (m/s) of the Hunt-Crossley contact ``F = k_c pen (1 + alpha pen')`` (assumed steel on
#: steel with coal fines, not measured; ``alpha`` from ``multibody.hunt_crossley_alpha``).
RESTITUTION = 0.6
RESTITUTION_SPEED = 0.3
#: Deck bounce frequency per link mass (rad/s) and its damping ratio.
DECK_FREQUENCY = 2000.0
DECK_DAMPING = 0.5
#: Prescribed-speed drives: bandwidth (rad/s) and damping ratio of the PD servo that
#: enforces the sprocket angle; its torque is the constraint's reaction.
SPEED_SERVO_BANDWIDTH = 200.0
SPEED_SERVO_DAMPING = 0.7

# parameter vector layout
(_K, _C, _L0, _G, _KC, _CC, _HC, _MUS, _VES, _KT, _CT, _VE, _RF, _RTIP, _A, _Z, _XT, _JH,
 _JT, _XA, _XB, _RAMPW, _YU, _YL, _BAND, _DMODE, _SPEED, _RAMPT, _GH, _GT, _TSH, _TST, _TAH,
 _TAT, _MUC, _MUCOAL, _ALPHA, _LOCK, _RSEARCH, _DRH, _DRT, _CFX, _CFY, _RHO, _KPH, _KPT,
 _KDH, _KDT, _AH, _AV, _RE, _MV) = range(52)
_NPAR = 52
#: State offsets after the ``6 N`` link coordinates: sprocket angles and speeds, the seven
#: energy integrals, and the speed servo's reference angles at ``t = 0``.
_NSPROCKET, _NENERGY, _NANCHOR = 4, 7, 2


@njit(cache=True)
def _bearing(i, z, par, n, cs, sn):
    """Bearing ``i`` between link ``i`` and link ``i + 1``: the end wire of the horizontal
    link in the end arc of the vertical one, a tension-only Kelvin-Voigt rod between the
    wire's centre and the arc's centre.

    Returns ``(T, ux, uy, rix, riy, rjx, rjy, ld, e, hooked)``: tension (N), unit vector
    from link ``i``'s point to link ``i + 1``'s, the two points relative to their link
    centres (m), rate of stretch (m/s), stretch (m) and whether the wire is in the arc.
    ``cs``, ``sn``: cosine and sine of every link's rotation.
    """
    j = i + 1 if i + 1 < n else 0
    n3, n4, n5 = 3 * n, 4 * n, 5 * n
    ci, si, cj, sj = cs[i], sn[i], cs[j], sn[j]
    if i % 2 == 0:  # link i horizontal, i + 1 vertical
        ai, aj = par[_AH], -par[_AV]
        evx, evy = cj, sj
    else:
        ai, aj = par[_AV], -par[_AH]
        evx, evy = ci, si
    rix, riy = ai * ci, ai * si
    rjx, rjy = aj * cj, aj * sj
    gx = z[j] + rjx - z[i] - rix
    gy = z[n + j] + rjy - z[n + i] - riy
    ln = math.sqrt(gx * gx + gy * gy)
    if ln < 1e-12:
        return 0.0, 1.0, 0.0, rix, riy, rjx, rjy, 0.0, 0.0, False
    ux, uy = gx / ln, gy / ln
    wi, wj = z[n5 + i], z[n5 + j]
    vix, viy = z[n3 + i] - wi * riy, z[n4 + i] + wi * rix
    vjx, vjy = z[n3 + j] - wj * rjy, z[n4 + j] + wj * rjx
    ld = (vjx - vix) * ux + (vjy - viy) * uy
    e = ln - par[_L0]
    hooked = gx * evx + gy * evy > 0.0
    tn = par[_K] * e + par[_C] * ld if hooked else 0.0
    if tn < 0.0:
        tn = 0.0
    return tn, ux, uy, rix, riy, rjx, rjy, ld, e, hooked


@njit(cache=True)
def _surface(pen, nx, ny, qx, qy, vqx, vqy, wl, om, par):
    """Normal and friction force of one wheel surface on a wire circle (centre ``q``
    relative to the wheel centre, velocity ``vq``, link spin ``wl``) whose centre is
    ``pen`` inside the surface offset by the circle radius along the outward normal ``n``.

    Hunt-Crossley normal force ``k_c pen (1 + alpha pen') + c_c pen'`` (never pulling),
    regularised Coulomb friction at the contact point ``q - r n``. Returns ``(Fx, Fy,
    moment about q, torque on the wheel, power absorbed by the contact)``.
    """
    re = par[_RE]
    px, py = qx - re * nx, qy - re * ny
    vx = vqx + wl * re * ny + om * py
    vy = vqy - wl * re * nx - om * px
    pdot = -(vx * nx + vy * ny)
    fn = par[_KC] * pen * (1.0 + par[_HC] * pdot) + par[_CC] * pdot
    if fn <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    tx, ty = -ny, nx
    fric = -par[_MUS] * fn * math.tanh((vx * tx + vy * ty) / par[_VES])
    fx = fn * nx + fric * tx
    fy = fn * ny + fric * ty
    return fx, fy, -re * fric, -(px * fy - py * fx), -(fx * vx + fy * vy)


@njit(cache=True)
def _pocket(qx, qy, vqx, vqy, wl, phi, om, par):
    """Contact of one sprocket with the end wire (a circle of radius ``d / 2``) of a
    horizontal link: pocket floor, tooth flank or tooth tip of the nearest pocket, the
    surfaces offset by the wire radius (``q`` relative to the wheel centre).

    Returns ``(Fx, Fy, moment about q, torque on the sprocket, power absorbed)``.
    """
    z = par[_Z]
    rf, rtip, a = par[_RF], par[_RTIP], par[_A]
    dth = 2.0 * math.pi / z
    theta = math.atan2(qy, qx)
    j = math.floor((theta - phi) / dth + 0.5)
    al = phi + j * dth
    ca, sa = math.cos(al), math.sin(al)
    un = qx * ca + qy * sa
    if un >= rtip:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    ut = -qx * sa + qy * ca
    fx = fy = mq = tq = pw = 0.0
    pen = rf - un
    if pen > 0.0:  # pocket floor (the wheel body is solid below it)
        a1, a2, a3, a4, a5 = _surface(pen, ca, sa, qx, qy, vqx, vqy, wl, om, par)
        fx += a1
        fy += a2
        mq += a3
        tq += a4
        pw += a5
    # flanks: arcs about the neighbouring pockets' nearest pitch points
    sg = 1.0 if ut > 0.0 else -1.0
    qt = ut - sg * par[_CFX]
    qn = un - par[_CFY]
    dq = math.sqrt(qt * qt + qn * qn)
    pen_f = par[_RHO] - dq
    if pen_f > 0.0 and abs(ut) > 0.5 * a:
        pen_t = rtip - un
        if pen_f < pen_t:
            et, en = qt / dq, qn / dq
            nx, ny = en * ca - et * sa, en * sa + et * ca
            a1, a2, a3, a4, a5 = _surface(pen_f, nx, ny, qx, qy, vqx, vqy, wl, om, par)
        elif pen <= 0.0:  # tooth tip
            a1, a2, a3, a4, a5 = _surface(pen_t, ca, sa, qx, qy, vqx, vqy, wl, om, par)
        else:
            a1 = a2 = a3 = a4 = a5 = 0.0
        fx += a1
        fy += a2
        mq += a3
        tq += a4
        pw += a5
    return fx, fy, mq, tq, pw


@njit(cache=True)
def _wheels(qx, qy, vqx, vqy, wl, ph, pt, wh, wt, par):
    """Contact of the head or tail sprocket (whichever is within reach) with a wire circle
    at ``q`` (absolute). Returns ``(Fx, Fy, moment about q, head torque, tail torque,
    power absorbed)``."""
    rs2 = par[_RSEARCH] * par[_RSEARCH]
    xt = par[_XT]
    if qx * qx + qy * qy < rs2:
        fx, fy, mq, tq, pw = _pocket(qx, qy, vqx, vqy, wl, ph, wh, par)
        return fx, fy, mq, tq, 0.0, pw
    if (qx - xt) * (qx - xt) + qy * qy < rs2:
        fx, fy, mq, tq, pw = _pocket(qx - xt, qy, vqx, vqy, wl, pt, wt, par)
        return fx, fy, mq, 0.0, tq, pw
    return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0


@njit(cache=True)
def _drive_torques(t, z, par, n6):
    """Drive torques ``(head, tail)`` per strand, N m (droop, torque or prescribed speed;
    the torque schedule is handled by the caller)."""
    ph, pt, wh, wt = z[n6], z[n6 + 1], z[n6 + 2], z[n6 + 3]
    mode = par[_DMODE]
    if mode == 0.0:
        rt = par[_RAMPT]
        frac = 1.0 if rt <= 0.0 else min(max(t / rt, 0.0), 1.0)
        return (par[_GH] * (frac * par[_SPEED] * par[_DRH] - wh),
                par[_GT] * (frac * par[_SPEED] * par[_DRT] - wt))
    if mode == 1.0:
        ramping = t < par[_RAMPT]
        return (par[_TSH] + (par[_TAH] if ramping else 0.0),
                par[_TST] + (par[_TAT] if ramping else 0.0))
    # prescribed speed: a stiff PD servo on the ramped reference angle phi_ref0 + angle(t),
    # phi_ref0 a constant state (so that a run cut into blocks follows one reference)
    rt = par[_RAMPT]
    if rt <= 0.0:
        frac, ang = 1.0, t
    elif t < rt:
        frac, ang = t / rt, t * t / (2.0 * rt)
    else:
        frac, ang = 1.0, t - rt / 2.0
    wref, aref = frac * par[_SPEED], ang * par[_SPEED]
    na = n6 + _NSPROCKET + _NENERGY
    return (par[_DRH] * (par[_KPH] * (z[na] + aref - ph) + par[_KDH] * (wref - wh)),
            par[_DRT] * (par[_KPT] * (z[na + 1] + aref - pt) + par[_KDT] * (wref - wt)))


@njit(cache=True)
def _trig(z, n):
    """Cosine and sine of every link's rotation, each shape (n,)."""
    cs = np.empty(n)
    sn = np.empty(n)
    for i in range(n):
        cs[i] = math.cos(z[2 * n + i])
        sn[i] = math.sin(z[2 * n + i])
    return cs, sn


@njit(cache=True)
def _rhs(t, z, dz, par, mdry, inertia, cx, cm, st, sm):
    """Right-hand side ``dz = f(t, z)`` of the rigid-link chain (layout in the plant)."""
    n = mdry.shape[0]
    cs, sn = _trig(z, n)
    n2, n3, n4, n5, n6 = 2 * n, 3 * n, 4 * n, 5 * n, 6 * n
    k, g = par[_K], par[_G]
    kt, ct, ve = par[_KT], par[_CT], par[_VE]
    xa, xb, rw = par[_XA], par[_XB], par[_RAMPW]
    yu, yl, band = par[_YU], par[_YL], par[_BAND]
    muc, mucoal, mv = par[_MUC], par[_MUCOAL], par[_MV]
    ah, re = par[_AH], par[_RE]
    locked = par[_LOCK] > 0.5
    alpha = par[_ALPHA]
    ph, pt, wh, wt = z[n6], z[n6 + 1], z[n6 + 2], z[n6 + 3]
    for i in range(n):
        dz[i] = z[n3 + i]
        dz[n + i] = z[n4 + i]
        dz[n2 + i] = z[n5 + i]
        dz[n3 + i] = 0.0  # force x, force y, moment accumulators
        dz[n4 + i] = 0.0
        dz[n5 + i] = 0.0
    d_link = 0.0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        tn, ux, uy, rix, riy, rjx, rjy, ld, e, hooked = _bearing(i, z, par, n, cs, sn)
        fx, fy = tn * ux, tn * uy
        dz[n3 + i] += fx
        dz[n4 + i] += fy
        dz[n5 + i] += rix * fy - riy * fx
        dz[n3 + j] -= fx
        dz[n4 + j] -= fy
        dz[n5 + j] -= rjx * fy - rjy * fx
        d_link += tn * ld - (k * e * ld if (e > 0.0 and hooked) else 0.0)
    m_h = m_t = w_tr = w_sp = w_g = s_coal = 0.0
    for i in range(n):
        x, y = z[i], z[n + i]
        vx, vy, wl = z[n3 + i], z[n4 + i], z[n5 + i]
        md = mdry[i]
        mc = 0.0
        fx = dz[n3 + i]
        fy = dz[n4 + i]
        mz = dz[n5 + i]
        if i % 2 == 0:  # horizontal link: coal, deck and sprocket contact at its end wires
            w, wd = _ramp(x, xa, xb, rw)
            if y > 0.0 and w > 0.0:
                cv, cslope = _table(x, cx, cm)
                mc = w * cv
                s_coal += 0.5 * (wd * cv + w * cslope) * vx * (vx * vx + vy * vy)
            mu = (muc * (md + mv) + mucoal * mc) / (md + mv + mc)
            for side in (-1.0, 1.0):
                rx, ry = side * ah * cs[i], side * ah * sn[i]
                qx, qy = x + rx, y + ry
                vqx, vqy = vx - wl * ry, vy + wl * rx
                wq, _ = _ramp(qx, xa, xb, rw)
                if wq > 0.0:
                    pen = (yu if qy > 0.0 else yl) - qy
                    if pen > 0.0 and pen < band:
                        fn = wq * (kt * pen - ct * vqy)
                        if fn > 0.0:
                            vpx = vqx + wl * re  # the contact point, re below q
                            ff = -mu * fn * math.tanh(vpx / ve)
                            fx += ff
                            fy += fn
                            mz += rx * fn - (ry - re) * ff
                            w_tr -= fn * vqy + ff * vpx
                cfx, cfy, mq, tqh, tqt, pw = _wheels(qx, qy, vqx, vqy, wl, ph, pt, wh, wt,
                                                     par)
                fx += cfx
                fy += cfy
                mz += rx * cfy - ry * cfx + mq
                m_h += tqh
                m_t += tqt
                w_sp += pw
        m = md + mc
        fy -= m * g
        w_g -= m * g * vy
        if locked:
            fx -= alpha * m * vx
            fy -= alpha * m * vy
            mz -= alpha * inertia[i] * wl
        dz[n3 + i] = fx / m
        dz[n4 + i] = fy / m
        dz[n5 + i] = mz / inertia[i]
    for q in range(_NSPROCKET + _NENERGY + _NANCHOR):
        dz[n6 + q] = 0.0  # the reference angles (the last two) stay constant
    dz[n6] = wh
    dz[n6 + 1] = wt
    if locked:  # settling: sprockets free but damped, no drive
        dz[n6 + 2] = m_h / par[_JH] - alpha * wh
        dz[n6 + 3] = m_t / par[_JT] - alpha * wt
    else:
        if par[_DMODE] == 2.0:
            md_h = _table(t, st, sm[:, 0])[0]
            md_t = _table(t, st, sm[:, 1])[0]
        else:
            md_h, md_t = _drive_torques(t, z, par, n6)
        dz[n6 + 2] = (md_h + m_h) / par[_JH]
        dz[n6 + 3] = (md_t + m_t) / par[_JT]
        dz[n6 + 4] = md_h * wh
        dz[n6 + 5] = md_t * wt
    dz[n6 + 6] = d_link
    dz[n6 + 7] = w_tr
    dz[n6 + 8] = w_sp
    dz[n6 + 9] = w_g
    dz[n6 + 10] = s_coal


@njit(cache=True)
def _rk4_run(times, z0, h_max, out, par, mdry, inertia, cx, cm, st, sm):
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
            _rhs(t, z, k1, par, mdry, inertia, cx, cm, st, sm)
            for q in range(nz):
                tmp[q] = z[q] + 0.5 * h * k1[q]
            _rhs(t + 0.5 * h, tmp, k2, par, mdry, inertia, cx, cm, st, sm)
            for q in range(nz):
                tmp[q] = z[q] + 0.5 * h * k2[q]
            _rhs(t + 0.5 * h, tmp, k3, par, mdry, inertia, cx, cm, st, sm)
            for q in range(nz):
                tmp[q] = z[q] + h * k3[q]
            _rhs(t + h, tmp, k4, par, mdry, inertia, cx, cm, st, sm)
            for q in range(nz):
                z[q] += h / 6.0 * (k1[q] + 2.0 * k2[q] + 2.0 * k3[q] + k4[q])
        out[s + 1, :] = z
        if not np.all(np.isfinite(z)):
            return False
    return True


@njit(cache=True)
def _bearing_tensions(z, par, n):
    """Tension of every bearing ``i`` (link ``i`` to ``i + 1``), N, shape (n,)."""
    out = np.empty(n)
    cs, sn = _trig(z, n)
    for i in range(n):
        out[i] = _bearing(i, z, par, n, cs, sn)[0]
    return out


@njit(cache=True)
def _contact_forces(z, par, n):
    """Sprocket contact force on every link (sum over its two end wires), shape (n, 2), N;
    zero on the vertical links (same law as ``_rhs``)."""
    n2, n3, n4, n5, n6 = 2 * n, 3 * n, 4 * n, 5 * n, 6 * n
    ph, pt, wh, wt = z[n6], z[n6 + 1], z[n6 + 2], z[n6 + 3]
    ah = par[_AH]
    out = np.zeros((n, 2))
    for i in range(0, n, 2):
        c, s = math.cos(z[n2 + i]), math.sin(z[n2 + i])
        wl = z[n5 + i]
        for side in (-1.0, 1.0):
            rx, ry = side * ah * c, side * ah * s
            f = _wheels(z[i] + rx, z[n + i] + ry, z[n3 + i] - wl * ry, z[n4 + i] + wl * rx,
                        wl, ph, pt, wh, wt, par)
            out[i, 0] += f[0]
            out[i, 1] += f[1]
    return out
