"""The virtual-prototype plant (MODEL.md §7.3): protocol, steady running against the closed
form, polygonal action, numerical honesty (step halving, energy balance), tension-only law,
netCDF/CLI round trip and the loop figure. Short runs; the long ones are in
``benchmarks/validate_prototype.py``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from chaintension import SimulationError, build_model, load_preset
from chaintension.simulation.plants import PLANTS, make_plant
from chaintension.simulation.run import read_result, simulate

DURATION = 1.5
WINDOW = (0.8, 1.5)


def _cfg(*, pretension: float | None = None):
    cfg = load_preset("paper")
    cv = cfg.conveyor if pretension is None else dataclasses.replace(cfg.conveyor,
                                                                     pretension=pretension)
    return cfg.replace(conveyor=cv, drive=dataclasses.replace(cfg.drive, ramp_time=0.3))


@pytest.fixture(scope="module")
def run():
    model = build_model(_cfg())
    res = simulate(model, duration=DURATION, plant="prototype")
    w = (res.time >= WINDOW[0]) & (res.time <= WINDOW[1])
    return model, res, w


def test_registered_and_protocol():
    model = build_model(_cfg())
    plant = make_plant("prototype", model)
    assert "prototype" in PLANTS
    cfg = model.config
    n_joints = 2 * cfg.links_per_strand + 2 * cfg.sprocket_head.pockets
    assert plant.n_joints == n_joints
    z0 = plant.initial_state()
    assert z0.shape == (plant.n_states,)
    assert plant.linear_form() is None
    # settled at rest with the take-up set to the pretension
    t = plant.link_tension(z0)
    assert abs(t.mean() - cfg.conveyor.pretension) < 5e-3 * cfg.conveyor.pretension
    assert np.all(t > 0)
    dz = plant.rhs(0.0, z0)
    assert np.all(np.isfinite(dz))
    assert np.max(np.abs(dz[2 * n_joints:4 * n_joints])) < 50.0  # near equilibrium (m/s^2)
    # the step bound includes the contact stiffness: below the bare chain's
    lam = plant.spectrum_bound()
    k = cfg.chain.axial_stiffness / cfg.chain.pitch
    assert np.max(np.abs(lam)) >= np.sqrt(4 * k / plant.joint_dry_mass.min())
    with pytest.raises(SimulationError, match="bdf/radau not supported for the prototype"):
        plant.jacobian(0.0, z0)  # raised on access


@pytest.mark.parametrize("solver", ["bdf", "exact"])
def test_other_solvers_refused(solver):
    with pytest.raises(SimulationError, match="prototype|linear plant"):
        simulate(build_model(_cfg()), duration=0.01, plant="prototype", solver=solver)


def test_bad_inputs_refused():
    model = build_model(_cfg())
    plant = make_plant("prototype", model)
    with pytest.raises(SimulationError, match="z0 has shape"):
        plant.rk4_native(np.array([0.0, 1e-3]), z0=np.zeros(3), step=1e-5)
    with pytest.raises(SimulationError, match="needs the full model"):
        make_plant("prototype", model.lumped(4))
    with pytest.raises(SimulationError, match="state has shape"):
        plant.loop_snapshot(np.zeros(5))


def test_steady_torque_is_resistance_times_radius(run):
    model, res, w = run
    ss = model.steady_state()
    tq = res.outputs.torque[w].mean(0)
    total = float(model.table.resistance.sum()) * model.table.head_radius
    assert tq.sum() == pytest.approx(total, rel=0.05)
    np.testing.assert_allclose(tq, ss.torque, rtol=0.05)
    np.testing.assert_allclose(res.outputs.speed[w].mean(0), ss.sprocket_speed, rtol=0.01)


def test_steady_tension_profile_matches_closed_form(run):
    model, res, w = run
    ss = model.steady_state().tension
    mean = res.outputs.tension[w].mean(0)
    shape = (mean - mean.mean()) - (ss - ss.mean())
    # the profile's slopes and drops at the sprockets: RMS error < 10 % of its span
    assert np.sqrt(np.mean(shape**2)) < 0.1 * np.ptp(ss)
    # slope along each strand (linear fit) within 10 %
    ns = model.config.links_per_strand
    for sl in (slice(2, ns - 2), slice(ns + 4, 2 * ns - 2)):
        x = model.table.contact_position[sl]
        got, want = np.polyfit(x, mean[sl], 1)[0], np.polyfit(x, ss[sl], 1)[0]
        assert got == pytest.approx(want, rel=0.1)
    # the mean running tension is above the rest pretension by the polygonal wraps'
    # extra path, but by less than 25 %
    assert model.table.pretension <= mean.mean() < 1.25 * model.table.pretension


def _peak(sig, dt):
    s = (sig - sig.mean()) * np.hanning(sig.size)
    f = np.fft.rfftfreq(sig.size, dt)
    a = np.abs(np.fft.rfft(s))
    sel = f > 1.0
    return f[sel], a[sel]


def test_polygonal_action_frequencies_and_ripple(run):
    model, res, w = run
    o = res.outputs
    z = model.config.sprocket_head.pockets
    om = float(o.speed[w].mean())
    f_pocket, f_joint = z * om / (2 * np.pi), z * om / np.pi
    dt = float(res.time[1] - res.time[0])
    df = 1.0 / (w.sum() * dt)
    for sig, targets in ((o.torque[w, 0], (f_pocket, f_joint)),
                         (o.tension[w, 36], (f_pocket, f_joint)),
                         (o.speed[w, 0], (f_pocket, f_joint))):
        f, a = _peak(sig, dt)
        top = f[np.argmax(a[f < 20.0])]
        assert min(abs(top - t) for t in targets) <= 1.5 * df
    # sprocket speed ripple of the size of the chordal action 1/cos(pi/2z) - 1
    v = o.speed[w, 0]
    chordal = 1 / np.cos(np.pi / (2 * z)) - 1
    assert 0.3 * chordal < np.ptp(v) / v.mean() < 2.0 * chordal


def test_energy_balance(run):
    model, res, _ = run
    plant = make_plant("prototype", model)
    e = plant.energy(res.states)
    i0, i1 = np.searchsorted(res.time, WINDOW)
    d = {k: v[i1] - v[i0] for k, v in e.items()}
    rhs = (d["kinetic"] + d["elastic"] + d["link_damping"] + d["trough"] + d["sprocket"]
           - d["gravity"] - d["coal"])
    assert d["drive"] > 0
    assert rhs == pytest.approx(d["drive"], rel=0.02)
    # nearly all of it is trough friction at steady speed
    assert d["trough"] == pytest.approx(d["drive"], rel=0.1)


def test_step_halving():
    model = build_model(_cfg())
    h = 0.8 * make_plant("prototype", model).stable_step()
    out = []
    for step in (h, h / 2):
        r = simulate(model, duration=1.0, plant="prototype", step=step, sample_rate=500)
        w = r.time >= 0.6
        out.append((r.outputs.torque[w].sum(1).mean(), np.sqrt(np.mean(r.outputs.tension[w] ** 2))))
    assert out[1][0] == pytest.approx(out[0][0], rel=0.02)
    assert out[1][1] == pytest.approx(out[0][1], rel=0.02)


def test_low_pretension_slack_where_the_lumped_model_has_its_minimum():
    model = build_model(_cfg(pretension=3.0e3))
    ss = model.steady_state()
    res = simulate(model, duration=1.2, plant="prototype", sample_rate=500)
    w = res.time >= 0.7
    t = res.outputs.tension[w]
    assert np.all(t >= 0)
    slack = np.flatnonzero((t <= 1.0).mean(0) > 0)
    assert slack.size > 0
    k = int(ss.tension.argmin())  # contact Ns + 1: tail out onto the carrying strand
    assert abs(int(t.mean(0).argmin()) - k) <= 4
    assert np.all(np.abs(slack - k) <= 20)


def test_torque_schedule_drives():
    model = build_model(_cfg())
    ss = model.steady_state()
    res = simulate(model, duration=0.2, plant="prototype", sample_rate=500,
                   torque=lambda t: np.array([1.0, 1.0]) * (3.0 * ss.torque[0]))
    assert np.all(res.outputs.speed[-1] > 0.05)  # accelerating forward
    np.testing.assert_allclose(res.outputs.torque[-1], 3.0 * ss.torque)


def test_cli_simulate_writes_standard_layout(tmp_path):
    from chaintension.cli import main

    out = tmp_path / "run.nc"
    rc = main(["simulate", "--preset", "paper", "--plant", "prototype", "--duration", "0.05",
               "--out", str(out), "--quiet"])
    assert rc == 0
    ds = read_result(out)
    n = build_model(load_preset("paper")).n
    assert ds["tension"].dims == ("time", "contact_point")
    assert ds["tension"].shape == (51, n)
    assert ds["velocity"].dims == ("time", "element")
    assert ds["speed"].dims == ds["torque"].dims == ("time", "drive")
    assert ds.attrs["plant"] == "prototype"
    assert np.all(np.isfinite(ds["tension"].values))
    fig = tmp_path / "loop.png"
    assert main(["plot", str(out), "--out", str(fig), "--loop-at", "0.05"]) == 0
    assert fig.stat().st_size > 0
    assert main(["plot", str(out), "--out", str(fig), "--loop-at", "9"]) == 2


def test_plot_loop(run, tmp_path):
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    from chaintension.errors import DataError
    from chaintension.plot import plot_loop

    model, res, _ = run
    plant = make_plant("prototype", model)
    snap = plant.loop_snapshot(res.states[-1])
    assert snap["x"].shape == snap["tension"].shape == (plant.n_joints,)
    ax = plot_loop(snap)
    assert len(ax.collections) >= 1
    ax = plot_loop(res.to_xarray(), time=1.0)
    assert "t = 1.000 s" in ax.get_title()
    with pytest.raises(DataError, match="outside the result"):
        plot_loop(res.to_xarray(), time=99.0)
    with pytest.raises(DataError, match="expected a result dataset"):
        plot_loop({"x": [0.0]})


def test_prescribed_speed_drive_reads_the_torque_from_the_constraint():
    import dataclasses

    import numpy as np
    import pytest

    from chaintension import build_model, load_preset
    from chaintension.errors import ConfigError, SimulationError
    from chaintension.simulation.run import simulate

    cfg = load_preset("paper")
    cfg = cfg.replace(drive=dataclasses.replace(cfg.drive, mode="speed"))
    model = build_model(cfg)
    res = simulate(model, duration=2.5, plant="prototype", solver="rk4", sample_rate=500)
    w = res.time >= 1.5
    np.testing.assert_allclose(res.outputs.speed[w].mean(axis=0), cfg.drive.speed, rtol=5e-3)
    total = res.outputs.torque[w].mean(axis=0).sum()
    expected = model.table.resistance.sum() * model.table.head_radius
    assert total == pytest.approx(expected, rel=0.05)
    # the result file carries the chain path and the sprocket contact forces
    ds = res.to_xarray()
    fx, fy = ds["contact_force_x"].values, ds["contact_force_y"].values
    assert fx.shape == ds["joint_x"].shape == (res.time.size, 158)
    touching = (np.hypot(fx, fy) > 0).mean(axis=1)
    assert 0 < touching[-1] < 0.2  # only the joints on the two sprockets
    with pytest.raises(SimulationError, match="'prototype' and 'multibody' plants only"):
        simulate(model, duration=0.01, plant="lumped")
    with pytest.raises(ConfigError, match="drive.mode = 'bogus'"):
        cfg.replace(drive=dataclasses.replace(cfg.drive, mode="bogus"))
