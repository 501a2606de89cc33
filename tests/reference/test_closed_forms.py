"""The chain model against closed-form references (MODEL.md sections 4 and 6)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from chaintension.config import load_preset
from chaintension.model.chain import ChainModel, build_model
from chaintension.model.drives import DriveModel
from chaintension.model.elements import ElementTable
from chaintension.model.modes import max_angular_frequency, natural_frequencies
from chaintension.simulation.run import simulate


def _ring_model(n: int, m: float, k: float) -> ChainModel:
    table = ElementTable.uniform_ring(n, mass=m, stiffness=k)
    drive = DriveModel(mode="torque", driven=np.array([True, True]), gain=np.zeros(2),
                       speed=1.0, ramp_time=0.0, torque_steady=np.zeros(2),
                       torque_accel=np.zeros(2))
    return ChainModel(table=table, drive=drive)


@pytest.mark.parametrize("n", [12, 146, 1200])  # dense path, and the sparse path (n > 400)
def test_uniform_ring_natural_frequencies(n):
    m, k = 12.3, 1.3e9
    model = _ring_model(n, m, k)
    j = np.arange(1, n)
    exact = np.sort(2 * np.sqrt(k / m) * np.abs(np.sin(np.pi * j / n))) / (2 * np.pi)
    count = min(20, n - 1)
    f = natural_frequencies(model, count)
    np.testing.assert_allclose(f, exact[:count], rtol=1e-8)
    np.testing.assert_allclose(max_angular_frequency(model) / (2 * np.pi), exact[-1], rtol=1e-6)


@pytest.fixture(scope="module")
def paper():
    return build_model(load_preset("paper"))


@pytest.mark.parametrize(("plant", "solver"), [("lumped", "bdf"), ("linear", "exact")])
def test_steady_state_tension_profile(paper, plant, solver):
    """After the start-up the tension settles on the closed form of MODEL.md section 6."""
    res = simulate(paper, duration=4.0, plant=plant, solver=solver, sample_rate=200)
    ss = paper.steady_state()
    tension = res.outputs.tension[-1]
    span = np.ptp(ss.tension)
    assert np.max(np.abs(tension - ss.tension)) < 0.005 * span
    np.testing.assert_allclose(res.outputs.speed[-1], ss.sprocket_speed, rtol=1e-4)
    np.testing.assert_allclose(res.outputs.torque[-1], ss.torque, rtol=1e-3)


def test_steady_state_closed_form_properties(paper):
    """Rises by W along each strand, drops by F across each drive, mean P (equal k)."""
    t = paper.table
    ss = paper.steady_state()
    jump = ss.tension - np.roll(ss.tension, 1)  # T_i - T_{i-1}
    links = (t.kind == "return") | (t.kind == "carrying")
    np.testing.assert_allclose(jump[links], t.resistance[links], rtol=1e-9)
    force = ss.torque / t.radii
    np.testing.assert_allclose(jump[list(paper.sprocket_rows())], -force, rtol=1e-9)
    np.testing.assert_allclose(force.sum(), t.resistance.sum(), rtol=1e-12)
    assert ss.tension.mean() == pytest.approx(t.pretension, rel=1e-12)


def test_mean_tension_equals_pretension_in_linear_plant(paper):
    res = simulate(paper, duration=1.5, plant="linear", solver="rk4", sample_rate=500)
    mean = res.outputs.tension.mean(axis=1)
    np.testing.assert_allclose(mean, paper.table.pretension, rtol=1e-10)


def test_wave_front_arrival_after_torque_step():
    """A torque step at the head launches a front along the return strand at
    ``c = pitch sqrt(k / m)``: the delay between two points matches ``distance / c``."""
    cfg = load_preset("paper")
    cfg = cfg.replace(friction=dataclasses.replace(cfg.friction, chain_trough=0.0,
                                                   coal_trough=0.0))
    model = build_model(cfg)
    t = model.table
    step = 2e4  # N m per strand at the head
    res = simulate(model, duration=0.01, plant="linear", solver="rk4", sample_rate=2e5,
                   torque=lambda _t: np.array([step, 0.0]))
    p1, p2 = 10, 50  # contact points on the return strand (uniform link masses)
    drop = t.pretension - res.outputs.tension  # the head pulls: tension falls on return side
    level = 0.2 * step / t.head_radius

    def arrival(p):
        k = int(np.argmax(drop[:, p] > level))
        assert k > 0, "front never arrived"
        # linear interpolation between the two samples around the crossing
        y0, y1 = drop[k - 1, p], drop[k, p]
        return res.time[k - 1] + (level - y0) / (y1 - y0) * (res.time[k] - res.time[k - 1])

    m_link = t.mass[5]
    c = cfg.chain.pitch * np.sqrt(t.stiffness[5] / m_link)
    expected = (t.contact_position[p2] - t.contact_position[p1]) / c
    assert arrival(p2) - arrival(p1) == pytest.approx(expected, rel=0.05)


def test_take_up_invariant_in_lumped_plant_even_with_slack():
    """The fixed take-up holds the total elongation: sum(s_i / k_i) stays zero."""
    cfg = load_preset("paper")
    cfg = cfg.replace(conveyor=dataclasses.replace(cfg.conveyor, pretension=5e3))
    model = build_model(cfg)
    res = simulate(model, duration=1.2, plant="lumped", solver="bdf", sample_rate=100)
    s = res.states[:, :model.n]
    assert np.min(res.outputs.tension) == 0.0  # slack did appear
    total = (s / model.table.stiffness).sum(axis=1)
    assert np.max(np.abs(total)) < 1e-9 * cfg.chain.pitch * model.n
