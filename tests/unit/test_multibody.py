"""The rigid-link plant (MODEL.md §7.4): geometry and inertia against closed forms, the
contact law on frozen states, the Hunt-Crossley restitution, the step bound against the
Jacobian's eigenvalues, steady running against the closed form and its own energy
balance, polygonal action, step halving and the error paths. Short runs; block-wise ==
in-memory is in ``test_stream.py``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from chaintension import SimulationError, build_model, load_preset
from chaintension.simulation.plants import PLANTS, make_plant
from chaintension.simulation.plants import _multibody_kernel as kern
from chaintension.simulation.plants._loop import on_path, settle_take_up
from chaintension.simulation.plants.multibody import (
    SETTLE_STEP,
    hunt_crossley_alpha,
    restitution,
    round_link_inertia,
    seat_angles,
)
from chaintension.simulation.run import read_result, simulate
from chaintension.simulation.stability import rk4_stability_radius

DURATION = 1.5
WINDOW = (0.8, 1.5)


def _cfg(**drive):
    cfg = load_preset("paper")
    return cfg.replace(drive=dataclasses.replace(cfg.drive, ramp_time=0.3, **drive))


@pytest.fixture(scope="module")
def run():
    model = build_model(_cfg())
    res = simulate(model, duration=DURATION, plant="multibody")
    w = (res.time >= WINDOW[0]) & (res.time <= WINDOW[1])
    return model, res, w


def test_round_link_inertia_against_sampled_centre_line():
    m, p, d, b = 7.3, 0.152, 0.048, 0.055
    s, r = p - b, (b + d) / 2
    # points evenly spaced along the stadium centre-line
    n = 200_000
    u = (np.arange(n) + 0.5) / n * (2 * s + 2 * np.pi * r)
    pts = np.empty((n, 2))
    leg = u < s
    pts[leg] = np.stack([u[leg] - s / 2, np.full(leg.sum(), r)], 1)
    arc = (u >= s) & (u < s + np.pi * r)
    a = (u[arc] - s) / r - np.pi / 2
    pts[arc] = np.stack([-(s / 2 + r * np.cos(a)), -r * np.sin(a)], 1)
    leg2 = (u >= s + np.pi * r) & (u < 2 * s + np.pi * r)
    pts[leg2] = np.stack([s / 2 - (u[leg2] - s - np.pi * r), np.full(leg2.sum(), -r)], 1)
    arc2 = u >= 2 * s + np.pi * r
    a = (u[arc2] - 2 * s - np.pi * r) / r - np.pi / 2
    pts[arc2] = np.stack([s / 2 + r * np.cos(a), r * np.sin(a)], 1)
    along = m * np.mean(pts[:, 0] ** 2)
    polar = m * np.mean(np.sum(pts**2, 1))
    assert round_link_inertia(m, p, d, b, in_plane=False) == pytest.approx(along, rel=1e-4)
    assert round_link_inertia(m, p, d, b, in_plane=True) == pytest.approx(polar, rel=1e-4)


@pytest.mark.parametrize("pockets", [5, 7, 8, 11])
def test_seat_angles_put_the_end_wires_on_one_circle(pockets):
    p, d = 0.152, 0.048
    psi, chi = seat_angles(p, d, pockets)
    assert psi + chi == pytest.approx(np.pi / pockets, abs=1e-12)
    radius = (p + d) / 2 / np.sin(psi)
    assert 2 * radius * np.sin(chi) == pytest.approx(p - d, rel=1e-12)


def test_registered_ideal_state_and_settling():
    model = build_model(_cfg())
    plant = make_plant("multibody", model)
    assert "multibody" in PLANTS
    cfg = model.config
    n = 2 * cfg.links_per_strand + 2 * cfg.sprocket_head.pockets
    assert plant.n_links == n and plant.n_states == 6 * n + 13
    # the ideal path: the wraps' bearings at their rest length (the pretension), each
    # strand stretched uniformly to fit, no contact force
    z = plant._ideal_state()
    t_ideal = kern._bearing_tensions(z, plant._par, n)  # before the take-up is set
    ns, zp = cfg.links_per_strand, cfg.sprocket_head.pockets
    np.testing.assert_allclose(t_ideal[ns:ns + zp - 1], cfg.conveyor.pretension, rtol=1e-6)
    for strand in (t_ideal[1:ns - 3], t_ideal[ns + zp + 1:2 * ns + zp - 3]):
        assert np.ptp(strand) < 1e-6 * cfg.conveyor.pretension
        assert abs(strand.mean() / cfg.conveyor.pretension - 1) < 0.25
    assert np.abs(kern._contact_forces(z, plant._par, n)).max() < 1.0
    z0 = plant.initial_state()
    t = plant.bearing_tension(z0)[0]
    assert abs(t.mean() - cfg.conveyor.pretension) < 5e-3 * cfg.conveyor.pretension
    assert np.all(t > 0)
    dz = plant.rhs(0.0, z0)
    assert np.all(np.isfinite(dz))
    assert np.max(np.abs(dz[3 * n:5 * n])) < 50.0  # near equilibrium (m/s^2)
    with pytest.raises(SimulationError, match="bdf/radau not supported for the multibody"):
        plant.jacobian(0.0, z0)


def test_a_settling_that_leaves_the_path_is_retried_at_a_smaller_step():
    """The paper conveyor at 75 kN pretension: the settling at 0.8 x the stable step
    blew up while staying finite (link centres 1e5 m away, then every bearing slack: a
    run of zero tension everywhere). It now halves the step until the chain stays on
    its path and settles at the pretension; at 50 kN the first step holds and nothing
    changes."""
    cfg = _cfg()
    cfg = cfg.replace(conveyor=dataclasses.replace(cfg.conveyor, pretension=75e3))
    plant = make_plant("multibody", build_model(cfg))
    n = plant.n_links
    par = plant._par.copy()
    par[kern._LOCK] = 1.0
    par[kern._MUS] = par[kern._MUC] = par[kern._MUCOAL] = 0.0
    out = np.empty((2, plant.n_states))
    z = plant._ideal_state()
    plant._run(np.array([0.0, 0.06]), z, SETTLE_STEP * plant.stable_step(), out, par)
    box, reach = plant._path_box(), plant._reach
    assert not on_path(out[-1], n, box, reach)  # what the first step does at this pretension
    assert on_path(z, n, box, reach)
    t = plant.bearing_tension(plant.initial_state())[0]
    assert abs(t.mean() - 75e3) < 5e-3 * 75e3 and np.all(t > 0)
    assert t.size == n


def test_take_up_refuses_a_settling_that_lost_the_tension():
    """The take-up's secant iteration ends with a check: a settling whose mean tension is
    not the target raises instead of handing a slack chain to the run."""
    par = np.array([1.0])

    def settle(z, _duration):
        return z

    with pytest.raises(SimulationError, match="did not reach the pretension: mean static "
                                              "tension 0 N after settling, target 5e"):
        settle_take_up(np.zeros(3), par, rest_index=0, stiffness=1e6, target=5e4,
                       settle=settle, mean_tension=lambda z: 0.0)
    # a linear chain from 3e4 N: the secant reaches the target
    par[0] = 1.02
    z = settle_take_up(np.zeros(3), par, rest_index=0, stiffness=1e6, target=5e4,
                       settle=settle, mean_tension=lambda z: 1e6 * (1.05 - par[0]))
    assert abs(1e6 * (1.05 - par[0]) - 5e4) < 1e-4 * 5e4 and z.shape == (3,)


def _small(**drive):
    cfg = _cfg(**drive)
    return build_model(cfg.replace(conveyor=dataclasses.replace(cfg.conveyor,
                                                                centre_distance=20 * 0.152)))


def test_step_bound_covers_the_jacobian_at_rest():
    model = _small()
    plant = make_plant("multibody", model)
    z = plant.initial_state()
    f0 = plant.rhs(0.0, z)
    jac = np.empty((z.size, z.size))
    for q in range(z.size):
        h = 1e-7 * max(1.0, abs(z[q]))
        zz = z.copy()
        zz[q] += h
        jac[:, q] = (plant.rhs(0.0, zz) - f0) / h
    lam = np.linalg.eigvals(jac)
    lam = lam[np.abs(lam) > 1e-6]
    true_step = float(np.min(rk4_stability_radius(np.angle(lam)) / np.abs(lam)))
    assert plant.stable_step() <= true_step
    assert plant.stable_step() > 0.5 * true_step  # not needlessly small


def test_contact_law_on_frozen_states():
    """A horizontal link's end wire on the pocket floor: Hunt-Crossley normal force, friction
    at the contact point, the torque on the wheel its moment."""
    plant = make_plant("multibody", build_model(_cfg()))
    par = plant._par
    kc, hc = par[kern._KC], par[kern._HC]
    rf = par[kern._RF]
    pen, vn = 2e-5, -0.1  # centre 20 um into the floor line, approaching at 0.1 m/s
    # pocket 0 on the +x axis, wheel at rest, wire below the floor line on the axis
    q = (rf - pen, 0.0)
    fx, fy, mq, tq, pw = kern._pocket(q[0], q[1], vn, 0.0, 0.0, 0.0, 0.0, par)
    assert fx == pytest.approx(kc * pen * (1 + hc * (-vn)), rel=1e-9)
    assert fy == pytest.approx(0.0, abs=1e-9) and mq == pytest.approx(0.0, abs=1e-9)
    # sliding tangentially at 1 m/s: friction mu tanh(v / v_s) against the slip, at the
    # contact point r_e outside the centre (a moment about the centre), torque on the wheel
    fx, fy, mq, tq, pw = kern._pocket(q[0], q[1], 0.0, 1.0, 0.0, 0.0, 0.0, par)
    fn = kc * pen
    fric = -par[kern._MUS] * fn * np.tanh(1.0 / par[kern._VES])
    assert (fx, fy) == pytest.approx((fn, fric), rel=1e-9)
    assert mq == pytest.approx(-par[kern._RE] * fric, rel=1e-9)
    px = q[0] - par[kern._RE]
    assert tq == pytest.approx(-(px * fy), rel=1e-9)
    assert pw == pytest.approx(-fric * 1.0, rel=1e-9)  # the friction's work absorbed
    # receding faster than 1 / alpha: no pull
    assert kern._pocket(q[0], q[1], 1.0 / hc + 0.5, 0.0, 0.0, 0.0, 0.0, par)[0] == 0.0
    # the tooth tip above the pocket: no contact beyond the tip line
    assert kern._pocket(par[kern._RTIP] + 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, par)[0] == 0.0


def test_hunt_crossley_restitution_is_the_documented_one():
    """A wire of one link mass dropped on the floor rebounds with the restitution of the
    law's dimensionless equation (two methods: the kernel stepped here, ``solve_ivp``
    there); at the reference speed that is the configured ``e``; about ``1 - 2 alpha v / 3``
    for slow impacts."""
    plant = make_plant("multibody", build_model(_cfg()))
    par = plant._par
    m = float(plant.link_dry_mass.min())
    rf, alpha = par[kern._RF], par[kern._HC]
    for v0 in (0.02, kern.RESTITUTION_SPEED, 1.0):
        x, v = rf + 1e-6, -v0  # radial position of the centre, radial speed
        h = 1e-7
        while True:
            f = kern._pocket(x, 0.0, v, 0.0, 0.0, 0.0, 0.0, par)[0]
            v += h * f / m
            x += h * v
            if x > rf and v > 0:
                break
        assert v / v0 == pytest.approx(restitution(alpha * v0), abs=3e-3)
    assert restitution(alpha * kern.RESTITUTION_SPEED) == pytest.approx(kern.RESTITUTION,
                                                                       abs=1e-9)
    assert restitution(1e-3) == pytest.approx(1 - 2e-3 / 3, abs=1e-6)
    with pytest.raises(SimulationError, match="expected 0 < e < 1"):
        hunt_crossley_alpha(1.2, 0.3)


def test_bad_inputs_refused():
    model = build_model(_cfg())
    plant = make_plant("multibody", model)
    with pytest.raises(SimulationError, match="z0 has shape"):
        plant.rk4_native(np.array([0.0, 1e-3]), z0=np.zeros(3), step=1e-5)
    with pytest.raises(SimulationError, match="needs the full model"):
        make_plant("multibody", model.lumped(4))
    with pytest.raises(SimulationError, match="state has shape"):
        plant.loop_snapshot(np.zeros(5))
    cfg = model.config
    odd = cfg.replace(sprocket_tail=dataclasses.replace(cfg.sprocket_tail, pockets=8))
    with pytest.raises(SimulationError, match="equal pockets"):
        make_plant("multibody", build_model(odd))


def test_steady_running_against_the_closed_form(run):
    """Speeds at the drives' sync speed; the trough friction is MODEL.md's W v to 15 % (it
    is 13.6 % above on ``paper``: the polygon's dip at the wheels presses the strands' ends
    onto the decks); the torque is above the resistance times the radius by the trough's
    excess and the wheel contacts' losses."""
    model, res, w = run
    ss = model.steady_state()
    o = res.outputs
    np.testing.assert_allclose(o.speed[w].mean(0), ss.sprocket_speed, rtol=0.03)
    plant = make_plant("multibody", model)
    i0, i1 = np.searchsorted(res.time, WINDOW)
    e = plant.energy(res.states[[i0, i1]])
    d = {k: v[1] - v[0] for k, v in e.items()}
    span = res.time[i1] - res.time[i0]
    speed = float(o.speed[w].mean()) * model.table.head_radius
    w_closed = float(model.table.resistance.sum()) * speed * span
    assert d["trough"] == pytest.approx(w_closed, rel=0.15)
    total = float(model.table.resistance.sum()) * model.table.head_radius
    tq = o.torque[w].mean(0).sum()
    assert total < tq < 1.3 * total
    assert 0 < d["sprocket"] < 0.1 * d["drive"]  # impact damping and friction at the wheels
    assert d["drive"] == pytest.approx(d["trough"] + d["sprocket"], rel=0.02)


def test_energy_balance(run):
    model, res, _ = run
    plant = make_plant("multibody", model)
    i0, i1 = np.searchsorted(res.time, WINDOW)
    e = plant.energy(res.states[[i0, i1]])
    d = {k: v[1] - v[0] for k, v in e.items()}
    rhs = (d["kinetic"] + d["elastic"] + d["link_damping"] + d["trough"] + d["sprocket"]
           - d["gravity"] - d["coal"])
    assert d["drive"] > 0
    assert rhs == pytest.approx(d["drive"], rel=0.02)


def test_tension_profile_and_polygonal_action(run):
    model, res, w = run
    o = res.outputs
    ss = model.steady_state().tension
    mean = o.tension[w].mean(0)
    ns = model.config.links_per_strand
    for sl in (slice(4, ns - 4), slice(ns + 6, 2 * ns - 4)):  # slopes along the strands
        x = model.table.contact_position[sl]
        got, want = np.polyfit(x, mean[sl], 1)[0], np.polyfit(x, ss[sl], 1)[0]
        assert got == pytest.approx(want, rel=0.15)
    z = model.config.sprocket_head.pockets
    om = float(o.speed[w].mean())
    f_pocket, f_link = z * om / (2 * np.pi), z * om / np.pi
    dt = float(res.time[1] - res.time[0])
    df = 1.0 / (w.sum() * dt)
    sig = o.torque[w, 0] - o.torque[w, 0].mean()
    f = np.fft.rfftfreq(sig.size, dt)
    a = np.abs(np.fft.rfft(sig * np.hanning(sig.size)))
    sel = (f > 1.0) & (f < 20.0)
    top = f[sel][np.argmax(a[sel])]
    assert min(abs(top - t) for t in (f_pocket, f_link)) <= 1.5 * df


def test_step_halving():
    model = _small()
    plant = make_plant("multibody", model)
    h = min(0.8 * plant.stable_step(), plant.max_step)  # the step a default run takes
    out = []
    for step in (h, h / 2):
        r = simulate(model, duration=0.6, plant="multibody", step=step, sample_rate=500)
        sel = r.time >= 0.4
        out.append((r.outputs.torque[sel].sum(1).mean(),
                    np.sqrt(np.mean(r.outputs.tension[sel] ** 2))))
    assert out[1][0] == pytest.approx(out[0][0], rel=0.02)
    assert out[1][1] == pytest.approx(out[0][1], rel=0.02)


def test_result_file_and_loop_figure(tmp_path):
    from chaintension.cli import main

    out = tmp_path / "run.nc"
    rc = main(["simulate", "--preset", "paper", "--plant", "multibody", "--duration", "0.05",
               "--out", str(out), "--quiet"])
    assert rc == 0
    ds = read_result(out)
    assert ds.attrs["plant"] == "multibody"
    assert ds["tension"].shape == (51, build_model(load_preset("paper")).n)
    assert np.all(np.isfinite(ds["tension"].values))
    assert ds["joint_x"].shape[1] == 2 * 72 + 14
    pytest.importorskip("matplotlib")
    fig = tmp_path / "loop.png"
    assert main(["plot", str(out), "--out", str(fig), "--loop-at", "0.05"]) == 0
    assert fig.stat().st_size > 0
