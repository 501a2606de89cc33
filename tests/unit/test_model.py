"""Element table, lumping, state space, plants and integrators: invariants and cross-checks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp

from chaintension.config import load_preset
from chaintension.errors import ModelError, SimulationError
from chaintension.model.chain import build_model
from chaintension.model.statespace import state_space
from chaintension.simulation.integrate import (
    INTEGRATORS,
    integrate,
    rk4_stability_radius,
    rk4_stable_step,
)
from chaintension.simulation.plants import PLANTS, make_plant
from chaintension.simulation.run import sample_times, simulate


@pytest.fixture(scope="module")
def paper():
    return build_model(load_preset("paper"))


# ------------------------------------------------------------------ element table
def test_element_table_indexing_and_parameters(paper):
    t = paper.table
    cfg = load_preset("paper")
    ns = cfg.links_per_strand
    assert t.n == 2 * ns + 2 == 146
    assert t.kind[0] == "head" and t.kind[ns + 1] == "tail"
    assert set(t.kind[1:ns + 1]) == {"return"} and set(t.kind[ns + 2:]) == {"carrying"}
    p = cfg.chain.pitch
    link = p * (48.0 + 60.0 / (2 * 0.912))
    np.testing.assert_allclose(t.mass[1:ns + 1], link)
    np.testing.assert_allclose(t.mass[ns + 2:], link + p * 480.0 / 2)
    r = 7 * p / np.pi
    assert t.head_radius == pytest.approx(0.3387, abs=1e-4)
    assert t.mass[0] == pytest.approx(10.0 / r**2 + np.pi * r * 48.0)
    np.testing.assert_allclose(t.stiffness, 1.97e8 / p)
    np.testing.assert_allclose(t.damping, 1.5e-5 * 1.97e8 / p)
    assert t.resistance[0] == t.resistance[ns + 1] == 0
    # positions increase along the loop; contact i lies between element i and i + 1
    assert np.all(np.diff(t.contact_position) > 0)
    assert t.contact_position[ns] == pytest.approx(cfg.conveyor.centre_distance)
    assert set(t.contact_strand[:ns + 1]) == {"return"}


def test_coal_profile_changes_carrying_masses_only():
    cfg = load_preset("paper")
    cfg2 = cfg.replace(load=dataclasses.replace(cfg.load, profile=((0.0, 0.0), (10.944, 960.0))))
    a, b = build_model(cfg).table, build_model(cfg2).table
    ns = cfg.links_per_strand
    np.testing.assert_allclose(a.mass[:ns + 2], b.mass[:ns + 2])
    # carrying elements run tail -> head: the load falls toward the head
    assert np.all(np.diff(b.coal_mass[ns + 2:]) < 0)
    assert b.coal_mass.sum() == pytest.approx(a.coal_mass.sum(), rel=1e-9)


# ------------------------------------------------------------------ lumping
@pytest.mark.parametrize("I0", [2, 3, 4, 5, 6, 7, 8, 9, 10, 71, 72])
def test_lumping_keeps_mass_resistance_and_series_compliance(paper, I0):
    """Any I0 (the last group of a strand takes the remainder of Ns = 72): masses,
    resistances and the loop's series compliance exact; each reduced spring has the
    compliance of the springs between the two centres it joins, ``(a + b) / 2`` springs for
    neighbours of ``a`` and ``b`` links (a sprocket counts as one)."""
    full, red = paper.table, paper.lumped(I0).table
    g = -(-72 // I0)
    assert red.n == 2 + 2 * g
    assert red.mass.sum() == pytest.approx(full.mass.sum(), rel=1e-12)
    assert red.resistance.sum() == pytest.approx(full.resistance.sum(), rel=1e-12)
    assert (1 / red.stiffness).sum() == pytest.approx((1 / full.stiffness).sum(), rel=1e-12)
    k = full.stiffness[0]
    strand = [I0] * (g - 1) + [72 - (g - 1) * I0]
    sizes = np.array([1, *strand, 1, *strand])
    np.testing.assert_allclose(red.stiffness, k / ((sizes + np.roll(sizes, -1)) / 2),
                               rtol=1e-12)
    if 72 % I0 == 0:
        np.testing.assert_allclose(red.stiffness[1:red.links_per_strand], k / I0, rtol=1e-12)
        assert red.stiffness[0] == pytest.approx(2 * k / (I0 + 1), rel=1e-12)
    np.testing.assert_allclose(red.damping / red.stiffness, full.damping[0] / k, rtol=1e-12)
    np.testing.assert_array_equal(red.contact_origin[:red.links_per_strand + 1],
                                  [*range(0, 72, I0), 72])
    np.testing.assert_allclose(red.contact_position, full.contact_position[red.contact_origin])
    np.testing.assert_array_equal(np.bincount(red.element_group), sizes)


def test_lumping_identity_and_errors(paper):
    assert paper.lumped(1) is paper
    with pytest.raises(ModelError, match="I0 = 73 is more than the Ns = 72 links"):
        paper.lumped(73)
    with pytest.raises(ModelError, match="I0 = 0"):
        paper.lumped(0)
    with pytest.raises(ModelError, match="already lumped"):
        paper.lumped(2).lumped(3)


def test_lumped_steady_state_matches_full_at_retained_points(paper):
    full = paper.steady_state().tension
    red_model = paper.lumped(4)
    red = red_model.steady_state().tension
    # the reduced model's steady profile passes through the full one at the retained points
    span = np.ptp(full)
    assert np.max(np.abs(red - full[red_model.table.contact_origin])) < 0.02 * span


# ------------------------------------------------------------------ state space
def test_state_space_matches_plant_rhs_and_control(paper):
    ss = state_space(paper, inputs="droop")
    plant = make_plant("linear", paper)
    rng = np.random.default_rng(0)
    z = rng.standard_normal(paper.n_states) * np.concatenate([np.full(paper.n, 1e3),
                                                              np.full(paper.n, 1e-2)])
    u = plant.inputs(0.3)[0]
    np.testing.assert_allclose(plant.rhs(0.3, z), ss.A @ z + ss.B @ u, rtol=1e-12)
    # the linear and the nonlinear plant agree where no link is slack and v >> v_eps
    z_fwd = z.copy()
    z_fwd[paper.n:] += 0.8
    lumped = make_plant("lumped", paper)
    np.testing.assert_allclose(lumped.rhs(0.3, z_fwd), plant.rhs(0.3, z_fwd), rtol=1e-6,
                               atol=1e-6 * np.abs(plant.rhs(0.3, z_fwd)).max())
    control = pytest.importorskip("control")
    sys_ = ss.to_control()
    poles = np.sort_complex(control.poles(sys_))
    np.testing.assert_allclose(poles, np.sort_complex(np.linalg.eigvals(ss.A.toarray())),
                               rtol=1e-8, atol=1e-6)
    # scaling is a similarity transform: same eigenvalues, same outputs
    sc = ss.scaled()
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(sc.A.toarray())), poles,
                               rtol=1e-7, atol=1e-6)
    np.testing.assert_allclose(sc.C @ (z / ss.state_scale), ss.C @ z, rtol=1e-10)


def test_state_space_outputs(paper):
    ss = state_space(paper, inputs="torque", points=[0, 5, 145])
    assert ss.output_names == ("tension_0", "tension_5", "tension_145", "speed_head",
                               "speed_tail")
    assert isinstance(ss.A, sp.csr_array) and ss.A.nnz < 10 * paper.n_states
    with pytest.raises(ModelError, match="contact point 146 is outside"):
        state_space(paper, points=[146])
    with pytest.raises(ModelError, match="inputs = 'bogus'"):
        state_space(paper, inputs="bogus")
    with pytest.raises(ModelError, match="max_states"):
        ss.to_control(max_states=10)


def test_lumped_jacobian_matches_finite_differences(paper):
    plant = make_plant("lumped", paper)
    rng = np.random.default_rng(1)
    z = np.concatenate([rng.normal(0, 2e3, paper.n), 0.5 + rng.normal(0, 0.05, paper.n)])
    jac = plant.jacobian(0.5, z).toarray()
    scale = np.concatenate([np.full(paper.n, 1.0), np.full(paper.n, 1e-7)])
    for col in rng.choice(paper.n_states, 12, replace=False):
        dz = np.zeros_like(z)
        dz[col] = scale[col]
        fd = (plant.rhs(0.5, z + dz) - plant.rhs(0.5, z - dz)) / (2 * scale[col])
        np.testing.assert_allclose(jac[:, col], fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max())


# ------------------------------------------------------------------ integrators
def test_rk4_and_exact_discretisation_agree(paper):
    """RK4 converges to the exact discretisation at fourth order in the step."""
    exact = simulate(paper, duration=1.2, plant="linear", solver="exact", sample_rate=1000)
    span = np.ptp(exact.outputs.tension)
    plant = make_plant("linear", paper)
    h = 0.8 * rk4_stable_step(plant)
    errors = []
    for step in (h, h / 2):
        rk = simulate(paper, duration=1.2, plant="linear", solver="rk4", sample_rate=1000,
                      step=step)
        errors.append(np.max(np.abs(rk.outputs.tension - exact.outputs.tension)))
    assert errors[0] < 1e-4 * span
    assert errors[1] < errors[0] / 10  # 2**4 = 16 in the asymptotic range


def test_exact_sparse_path_matches_dense(paper, monkeypatch):
    import chaintension.simulation.integrate as integ

    dense = simulate(paper, duration=0.05, plant="linear", solver="exact", sample_rate=1000)
    monkeypatch.setattr(integ, "DENSE_EXACT_LIMIT", 0)
    sparse = simulate(paper, duration=0.05, plant="linear", solver="exact", sample_rate=1000)
    np.testing.assert_allclose(sparse.states, dense.states, rtol=1e-7,
                               atol=1e-9 * np.abs(dense.states).max())


def test_rk4_refuses_a_step_beyond_the_stability_bound(paper):
    plant = make_plant("linear", paper)
    bound = rk4_stable_step(plant)
    # the bound comes from the highest eigenvalue: ~2.8 / (2 sqrt(k / m))
    assert 1e-4 < bound < 2e-4
    times = sample_times(0.01, 1000)
    with pytest.raises(SimulationError, match=f"stability bound .*{bound:.4g} s"):
        integrate(plant, times, solver="rk4", step=1.2 * bound)
    # just below the bound the run is stable
    z = integrate(plant, sample_times(0.2, 1000), solver="rk4", step=0.98 * bound)
    assert np.all(np.isfinite(z))


def test_rk4_stability_radius_known_values():
    r = rk4_stability_radius(np.array([np.pi, np.pi / 2]))
    np.testing.assert_allclose(r, [2.785, 2.828], atol=2e-3)


def test_registries_and_errors(paper):
    assert set(PLANTS) >= {"linear", "lumped"}
    assert set(INTEGRATORS) == {"rk4", "exact", "bdf", "radau", "modal"}
    with pytest.raises(SimulationError, match="unknown plant 'bogus'"):
        make_plant("bogus", paper)
    with pytest.raises(SimulationError, match="unknown solver 'bogus'"):
        simulate(paper, duration=0.01, solver="bogus")
    with pytest.raises(SimulationError, match="needs a linear plant"):
        simulate(paper, duration=0.01, plant="lumped", solver="exact")
    with pytest.raises(SimulationError, match="duration = -1"):
        simulate(paper, duration=-1)
    with pytest.raises(SimulationError, match="z0 has shape"):
        integrate(make_plant("linear", paper), sample_times(0.01, 100), z0=np.zeros(3))


def test_implicit_solvers_agree_with_rk4_on_lumped_plant(paper):
    a = simulate(paper, duration=1.2, plant="lumped", solver="rk4", sample_rate=100)
    for solver in ("bdf", "radau"):
        b = simulate(paper, duration=1.2, plant="lumped", solver=solver, sample_rate=100,
                     rtol=1e-7)
        span = np.ptp(a.outputs.tension)
        assert np.max(np.abs(a.outputs.tension - b.outputs.tension)) < 2e-3 * span


def test_netcdf_round_trip(paper, tmp_path):
    from chaintension.config import config_from_toml
    from chaintension.simulation.run import read_result

    res = simulate(paper, duration=0.05, plant="linear", solver="exact", sample_rate=200)
    path = res.write(tmp_path / "run.nc")
    ds = read_result(path)
    np.testing.assert_allclose(ds["tension"].values, res.outputs.tension)
    assert ds["tension"].dims == ("time", "contact_point")
    assert ds["velocity"].dims == ("time", "element")
    assert list(ds["drive"].values) == ["head", "tail"]
    assert ds["strand"].values[0] == "return" and ds["strand"].values[-1] == "carrying"
    assert ds.attrs["plant"] == "linear"
    assert config_from_toml(ds.attrs["config"]) == load_preset("paper")
