"""The base a calibration's correction sits on, and its observer's state as features
(:mod:`chaintension.observe.calibration_base`)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from chaintension.config import load_preset
from chaintension.errors import DataError
from chaintension.io.sensors import layout_from_config, synthesize
from chaintension.model.chain import build_model
from chaintension.observe.calibration_base import (
    StateBasis,
    base_and_state,
    fit_state_basis,
)
from chaintension.observe.design import design_observer
from chaintension.observe.estimator import Estimator, estimate, run_rows
from chaintension.simulation.run import simulate


def test_state_basis_closed_form():
    """States along two known directions of unequal spread, plus a little noise: the
    basis finds the larger first, is orthonormal, and the mean state's features are 0."""
    rng = np.random.default_rng(3)
    n = 7
    u = np.linalg.qr(rng.normal(size=(n, 2)))[0]  # two orthonormal directions
    centre = rng.normal(size=n)
    runs = [centre + rng.normal(size=(400, 1)) * 5.0 * u[:, 0]
            + rng.normal(size=(400, 1)) * 1.0 * u[:, 1] + 1e-3 * rng.normal(size=(400, n))
            for _ in range(3)]
    b = fit_state_basis(runs, 2)
    assert b.size == 2 and b.basis.shape == (n, 2)
    np.testing.assert_allclose(b.basis.T @ b.basis, np.eye(2), atol=1e-12)
    assert abs(b.basis[:, 0] @ u[:, 0]) == pytest.approx(1.0, abs=1e-4)
    assert abs(b.basis[:, 1] @ u[:, 1]) == pytest.approx(1.0, abs=1e-4)
    np.testing.assert_allclose(b.mean, np.vstack(runs).mean(axis=0))
    np.testing.assert_allclose(b.features(b.mean[None, :]), 0.0, atol=1e-12)
    # the features reconstruct the state within the two directions
    x = runs[0]
    back = b.mean + b.features(x) @ b.basis.T
    assert np.abs(back - x).max() < 1e-2


@settings(max_examples=25, deadline=None)
@given(n=st.integers(1, 8), k=st.integers(1, 12), seed=st.integers(0, 2**16))
def test_state_basis_keeps_at_most_the_state_s_size(n, k, seed):
    rng = np.random.default_rng(seed)
    b = fit_state_basis([rng.normal(size=(30, n)), rng.normal(size=(20, n))], k)
    assert b.size == min(n, k)
    np.testing.assert_allclose(b.basis.T @ b.basis, np.eye(b.size), atol=1e-9)
    assert b.features(rng.normal(size=(5, n))).shape == (5, b.size)


def test_state_basis_errors():
    with pytest.raises(DataError, match="a state basis needs k >= 1 components, got 0"):
        fit_state_basis([np.zeros((4, 3))], 0)
    b = StateBasis(mean=np.zeros(3), basis=np.eye(3)[:, :2])
    with pytest.raises(DataError, match="the observer's state has 4 components, the "
                                        "calibration's basis 3: another observer"):
        b.features(np.zeros((5, 4)))


@pytest.fixture(scope="module")
def short_record():
    cfg = load_preset("paper")
    cfg = cfg.replace(conveyor=dataclasses.replace(cfg.conveyor,
                                                   centre_distance=30 * cfg.chain.pitch))
    model = build_model(cfg)
    truth = simulate(model, duration=0.6).to_xarray()
    layout = layout_from_config(cfg, q=3)
    data = synthesize(truth, layout, rng=np.random.default_rng(2))
    return cfg, model, layout, data


def test_estimate_keeps_the_state_only_when_asked_and_as_the_step_by_step_filter(
        short_record):
    """The batch's posterior states (its vectorised steady path) against the estimator fed
    sample by sample (two methods); and the tension is the state's linear image."""
    cfg, model, layout, data = short_record
    design = design_observer(model, layout)
    assert estimate(design, data).state is None
    res = estimate(design, data, keep_state=True)
    assert res.state.shape == (data.time.size, design.system.n_states)
    step = run_rows(Estimator(design), data, 0, data.time.size)
    scale = np.abs(step.state).max()
    np.testing.assert_allclose(res.state, step.state, atol=1e-9 * scale)
    np.testing.assert_allclose(res.tension, step.tension, rtol=1e-9, atol=1e-6)


def test_base_and_state(short_record):
    cfg, model, layout, data = short_record
    interp, none = base_and_state(model, data, layout, "interpolate", keep_state=True)
    assert none is None and interp.name == "interpolate"
    kal, x = base_and_state(model, data, layout, "kalman", modes=4, keep_state=True)
    assert x.shape == (data.time.size, 2 * 4 + 4)
    assert kal.tension.shape == interp.tension.shape
    # the observer's estimate in the baseline's result: its residual is the baseline's
    np.testing.assert_array_equal(kal.residual, interp.residual)
    assert base_and_state(model, data, layout, "kalman", modes=4)[1] is None
