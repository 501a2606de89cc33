"""The large-scale (modal, sparse) observer against the dense full-order Kalman filter."""

from __future__ import annotations

import numpy as np
import pytest

from chaintension.config import load_preset
from chaintension.io.sensors import SensorLayout, equal_interval_points, synthesize
from chaintension.model.chain import ChainModel, build_model
from chaintension.model.elements import ElementTable
from chaintension.model.modes import lowest_modes, static_elongation
from chaintension.observe import design_observer
from chaintension.observe.estimator import estimate
from chaintension.observe.modal import default_modes
from chaintension.simulation.run import simulate
from chaintension.study.bench import sprocket_mask
from chaintension.study.evaluate import rms_error


@pytest.fixture(scope="module")
def paper():
    return build_model(load_preset("paper"))


def test_large_scale_observer_within_ten_percent_of_dense_kalman(paper):
    """The stated tolerance: RMS within 10 % of the dense full-order filter on the same data."""
    truth = simulate(paper, duration=4.1, plant="lumped", solver="bdf").to_xarray()
    layout = SensorLayout(points=tuple(int(p) for p in equal_interval_points(paper.n, 8)))
    data = synthesize(truth, layout, rng=np.random.default_rng(0))
    dense = estimate(design_observer(paper, layout), data)
    modes = default_modes(paper, layout.rate)
    large = estimate(design_observer(paper, layout, modes=modes), data)
    assert large.design.system.n_states == 2 * modes + 4 < dense.design.system.n_states
    e_dense = rms_error(dense.to_xarray(), truth)
    e_large = rms_error(large.to_xarray(), truth)
    assert e_large.rms_overall <= 1.10 * e_dense.rms_overall
    assert np.isfinite(large.tension_std).all()


def test_sparse_lowest_modes_match_the_ring_closed_form():
    n, m, k = 1000, 12.3, 1.3e9  # > 400: the sparse shift-invert path
    table = ElementTable.uniform_ring(n, mass=m, stiffness=k)
    model = ChainModel(table=table, drive=build_model(load_preset("paper")).drive)
    omega, phi = lowest_modes(model, 10)
    j = np.arange(0, n)
    exact = np.sort(2 * np.sqrt(k / m) * np.abs(np.sin(np.pi * j / n)))[:11]
    np.testing.assert_allclose(omega[1:], exact[1:], rtol=1e-8)
    assert omega[0] < 1e-3 * omega[1]
    np.testing.assert_allclose(phi.T @ (m * phi), np.eye(11), atol=1e-8)


def test_static_elongation_matches_the_modal_sum(paper):
    """Sparse static solve with inertia relief = sum over all flexible modes."""
    rng = np.random.default_rng(2)
    f = rng.normal(size=(paper.n, 3))
    omega, phi = lowest_modes(paper, paper.n - 1)
    d = paper.difference()
    modal = (d @ phi[:, 1:]) @ ((phi[:, 1:].T @ f) / omega[1:, None] ** 2)
    np.testing.assert_allclose(static_elongation(paper, f), modal, rtol=1e-7,
                               atol=1e-12 * np.abs(modal).max())


def test_design_cost_does_not_grow_with_n_at_fixed_modes():
    """Design at a 6000-element loop stays cheap and builds no n x n matrix (fast test)."""
    import dataclasses
    import time

    cfg = load_preset("face-300")
    cfg = cfg.replace(conveyor=dataclasses.replace(cfg.conveyor, centre_distance=2999 * 0.152))
    model = build_model(cfg)
    layout = SensorLayout(points=tuple(int(p) for p in equal_interval_points(model.n, 16)))
    t0 = time.perf_counter()
    design = design_observer(model, layout, modes=40)
    assert time.perf_counter() - t0 < 30
    assert design.system.tension_rows.shape == (model.n, 84)
    mask = sprocket_mask(model, 5.0)
    assert mask.sum() > 0.9 * model.n and not mask[0] and not mask[-1]


def test_modal_integrator_matches_exact_discretisation(paper):
    exact = simulate(paper, duration=2.0, plant="linear", solver="exact")
    modal = simulate(paper, duration=2.0, plant="linear", solver="modal")
    span = np.ptp(exact.outputs.tension)
    err = np.abs(modal.outputs.tension - exact.outputs.tension)
    assert err.max() < 0.01 * span
    assert np.sqrt((err**2).mean()) < 1e-3 * span
    np.testing.assert_allclose(modal.outputs.speed, exact.outputs.speed, atol=1e-3)
    # with every mode kept the only difference is rounding
    from chaintension.simulation.integrate_modal import modal_integrate
    from chaintension.simulation.plants import make_plant

    plant = make_plant("linear", paper)
    z = modal_integrate(plant, exact.time, z0=np.zeros(paper.n_states), step=None, rtol=0,
                        progress=False, modes=paper.n - 1)
    np.testing.assert_allclose(z, exact.states, atol=1e-6 * np.abs(exact.states).max())
    with pytest.raises(Exception, match="needs a linear plant"):
        simulate(paper, duration=0.01, plant="lumped", solver="modal")


def test_bench_reports_the_contract_keys_and_the_baseline_ratio():
    from chaintension.study.bench import run_bench

    out = run_bench(load_preset("paper"), q=8, duration=1.8, baseline_sizes=(146,))
    for key in ("n_elements", "design_s", "realtime_factor", "rms_relative", "peak_rss_mib"):
        assert np.isfinite(out[key]), key
    base = out["baseline"][0]
    assert base["n_states"] == 294 and base["modes"] is None
    assert base["rms_ratio_ours_over_dense"] < 1.10
    assert "EXTRAPOLATED" in out["dense_extrapolated"]["label"]


@pytest.mark.parametrize("I0", [2, 3, 4, 5, 6, 7, 10, 30])
def test_automatic_reduced_observer_never_has_more_states_than_the_full_one(I0):
    """A 200 m face (Ns = 1370): the full model is observed modally; a lumped one at any
    I0 gets no more states (it was 774 at I0 = 5, 922 nodal at I0 = 6)."""
    import dataclasses

    from chaintension.observe import AUTO_MODAL_STATES, auto_modes

    cfg = load_preset("face-300")
    cfg = cfg.replace(conveyor=dataclasses.replace(cfg.conveyor, centre_distance=1370 * 0.152))
    full = build_model(cfg)
    assert full.table.links_per_strand == 1370
    r_full = auto_modes(full, 1000.0)
    assert r_full is not None and 2 * full.n + 2 > AUTO_MODAL_STATES
    red = full.lumped(I0)
    r = auto_modes(red, 1000.0)
    states = 2 * red.n + 2 if r is None else 2 * r + 4
    assert states <= 2 * r_full + 4


def test_automatic_choice_on_short_loops_stays_nodal(paper):
    from chaintension.observe import auto_modes

    assert [auto_modes(paper.lumped(i), 1000.0) for i in (1, 4, 9)] == [None, None, None]
