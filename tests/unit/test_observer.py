"""Observers: convergence, poles, Riccati vs time-varying filter, batch vs streaming, PBH."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.signal as signal

from chaintension.config import load_preset
from chaintension.errors import ModelError
from chaintension.io.sensors import SensorData, SensorLayout, equal_interval_points
from chaintension.model.chain import build_model
from chaintension.model.statespace import state_space
from chaintension.observe import ObserverError, ObserverNoise, design_observer
from chaintension.observe.estimator import Estimator, estimate
from chaintension.observe.filter import initial_state, predict, update
from chaintension.observe.gains import design_kalman, design_luenberger
from chaintension.observe.pbh import observability, q_min
from chaintension.observe.system import observer_system, sensor_rows
from chaintension.simulation.run import simulate


def _layout(model, q, *, noise=0.01, speed_noise=0.001):
    pts = model.table.contact_origin[equal_interval_points(model.n, q)]
    return SensorLayout(points=tuple(int(p) for p in pts), rate=1000.0, tension_noise=noise,
                        speed_noise=speed_noise)


def _data_from(res, layout):
    rows = sensor_rows(res.model, layout)  # the truth may be a lumped model itself
    return SensorData(time=res.time, points=np.array(layout.points),
                      tension=res.outputs.tension[:, rows],
                      speed=res.outputs.speed, torque=res.outputs.torque)


@pytest.fixture(scope="module")
def paper_cfg():
    return load_preset("paper")


@pytest.fixture(scope="module")
def small(paper_cfg):
    return build_model(paper_cfg, I0=9)  # 18 elements, 38 observer states


def test_observer_of_the_same_linear_model_converges(paper_cfg):
    """No noise, the truth is the observer's own linear model: the error vanishes."""
    model = build_model(paper_cfg, I0=4)
    layout = _layout(model, 8, noise=0.0, speed_noise=0.0)
    rng = np.random.default_rng(3)
    z0 = np.concatenate([rng.normal(0, 2e3, model.n), rng.normal(0.3, 0.01, model.n)])
    z0[:model.n] -= (z0[:model.n] / model.table.stiffness).sum() / (
        1 / model.table.stiffness).sum()  # keep the take-up: no pretension change
    torque = model.drive.torque_steady * 1.1
    truth = simulate(model, duration=5.0, plant="linear", solver="exact", z0=z0,
                     torque=lambda t: torque)
    design = design_observer(model, layout,
                             noise=ObserverNoise(force=50.0, pretension=2e3, resistance=0.5))
    res = estimate(design, _data_from(truth, layout))
    err = np.abs(res.tension - truth.outputs.tension) / model.table.pretension
    assert err[:50].max() > 1e-3  # it did start wrong
    assert err[-500:].max() < 1e-6


def test_luenberger_error_dynamics_have_the_requested_poles(small):
    layout = _layout(small, 4)
    sysm = observer_system(small, layout)
    rng = np.random.default_rng(0)
    n = sysm.n_states
    half = rng.uniform(0.3, 0.8, n // 2) * np.exp(1j * rng.uniform(0.1, 2.5, n // 2))
    poles = np.concatenate([half, half.conj()])
    gain = design_luenberger(sysm, poles)
    closed = sysm.Phi @ (np.eye(n) - gain.K @ sysm.H)
    got = np.sort_complex(np.linalg.eigvals(closed))
    np.testing.assert_allclose(got, np.sort_complex(poles), atol=1e-8)


def test_luenberger_refuses_ill_conditioned_placement(small):
    sysm = observer_system(small, _layout(small, 2))
    n = sysm.n_states
    # all poles at one radius and nearly coincident: no robust placement from 4 outputs
    poles = 0.5 + 1e-9 * np.arange(n)
    with pytest.raises(ObserverError, match="luenberger: .*(ill-conditioned|missed|failed)"):
        design_luenberger(sysm, poles)
    with pytest.raises(ObserverError, match="inside the unit circle"):
        design_luenberger(sysm, np.full(n, 1.2))
    with pytest.raises(ObserverError, match="expected 38 poles"):
        design_luenberger(sysm, np.full(3, 0.5))


def test_steady_kalman_gain_is_the_limit_of_the_time_varying_filter(small):
    layout = _layout(small, 4)
    sysm = observer_system(small, layout)
    gain = design_kalman(sysm)
    p = sysm.Qd * 10 + np.eye(sysm.n_states) * 1e-3
    state = dataclasses.replace(initial_state(sysm, gain, time_varying=True), P=p)
    mask = np.ones(sysm.n_outputs, dtype=bool)
    y = np.zeros(sysm.n_outputs)
    for _ in range(20000):
        upd = update(sysm, gain, state, y, mask)
        state = predict(sysm, upd, np.zeros(2))
    k_tv = np.linalg.solve(sysm.H @ state.P @ sysm.H.T + np.eye(sysm.n_outputs),
                           sysm.H @ state.P).T
    np.testing.assert_allclose(k_tv, gain.K, rtol=1e-6, atol=1e-9 * np.abs(gain.K).max())
    np.testing.assert_allclose(state.P, gain.P_prior, rtol=1e-6,
                               atol=1e-9 * np.abs(gain.P_prior).max())


@pytest.fixture(scope="module")
def paper_truth(paper_cfg):
    return simulate(build_model(paper_cfg), duration=4.1, plant="lumped", solver="bdf")


def _noisy(res, layout, seed=0):
    from chaintension.io.sensors import synthesize

    return synthesize(res.to_xarray(), layout, rng=np.random.default_rng(seed))


def test_batch_equals_streaming_and_the_lti_form(paper_cfg, paper_truth):
    model = build_model(paper_cfg, I0=2)
    layout = _layout(model, 8)
    data = _noisy(paper_truth, layout)
    design = design_observer(model, layout)
    batch = estimate(design, data)
    est = Estimator(design)
    stream = np.array([est.step(t, y, u).tension
                       for t, y, u in zip(data.time, data.measurements, data.torque)])
    np.testing.assert_allclose(stream, batch.tension, rtol=1e-9)
    # the steady filter is an LTI system in (y, u): scipy's dlsim gives the same estimate
    s, g = design.system, design.gain
    n = s.n_states
    ikh = np.eye(n) - g.K @ s.H
    rows = s.tension_rows.toarray()
    a_f = s.Phi @ ikh
    b_f = np.hstack([s.Phi @ g.K, s.Gamma])
    c_f = rows @ ikh
    d_f = np.hstack([rows @ g.K, np.zeros((rows.shape[0], 2))])
    ytil = data.measurements / s.y_sigma - s.y_offset
    _, y_out, _ = signal.dlsim((a_f, b_f, c_f, d_f, s.dt), np.hstack([ytil, data.torque]),
                               x0=s.x0 + 0.0)
    # dlsim's first state is x0 = prior at t0 and it adds y_offset-free outputs
    lti = y_out + model.table.pretension
    np.testing.assert_allclose(lti, batch.tension, rtol=1e-9)


def test_paper_accuracy_q8_one_percent_noise(paper_cfg, paper_truth):
    """The issue's target: RMS over 1-4.1 s at every contact point <= 2 % of mean tension."""
    model = build_model(paper_cfg)
    layout = _layout(model, 8)
    res = estimate(design_observer(model, layout), _noisy(paper_truth, layout))
    w = (res.time >= 1.0) & (res.time <= 4.1)
    truth = paper_truth.outputs.tension[w]
    rms = np.sqrt(((res.tension[w] - truth) ** 2).mean(axis=0))
    assert rms.max() <= 0.02 * truth.mean()
    assert np.isfinite(res.tension).all() and np.isfinite(res.tension_std).all()
    assert not res.sensor_fault.any()
    # the 1-sigma band is honest (conservative): at least 90 % of errors within 2 sigma
    assert (np.abs(res.tension[w] - truth) <= 2 * res.tension_std[w]).mean() > 0.9


def test_robust_to_pretension_and_load_that_differ_from_the_config(paper_cfg):
    """Truth: pretension +30 %, coal load from 160 % at the head to 80 % at the tail."""
    truth_cfg = paper_cfg.replace(
        conveyor=dataclasses.replace(paper_cfg.conveyor, pretension=6.5e4),
        load=dataclasses.replace(paper_cfg.load,
                                 profile=((0.0, 768.0), (5.0, 624.0), (10.944, 384.0))))
    truth = simulate(build_model(truth_cfg), duration=4.1, plant="lumped", solver="bdf")
    model = build_model(paper_cfg)
    layout = _layout(model, 8)
    res = estimate(design_observer(model, layout), _noisy(truth, layout))
    w = (res.time >= 1.0) & (res.time <= 4.1)
    actual = truth.outputs.tension[w]
    rms = np.sqrt(((res.tension[w] - actual) ** 2).mean(axis=0))
    assert rms.max() <= 0.02 * actual.mean()
    assert res.pretension[-1] == pytest.approx(6.5e4, rel=0.01)
    assert res.resistance[-1, 1] > 1.1  # the carrying strand's extra coal was found


def test_modal_pbh_agrees_with_dense_pbh_and_the_riccati_solver(small):
    for q, expected in ((1, False), (2, True), (4, True)):
        layout = _layout(small, q)
        rep = observability(small, layout)
        assert rep.observable is expected
        sysm = observer_system(small, layout)
        # dense PBH on the discrete pair: rank [Phi - z I; H] for each eigenvalue z
        vals = np.linalg.eigvals(sysm.Phi)
        worst = min(np.linalg.svd(np.vstack([sysm.Phi - z * np.eye(sysm.n_states), sysm.H]),
                                  compute_uv=False)[-1] for z in vals)
        assert bool(worst > 1e-7) is expected, (q, worst)
        if expected:
            design_kalman(sysm)
        else:
            with pytest.raises(ObserverError, match="kalman"):
                design_kalman(sysm)
    assert q_min(small, _layout(small, 1)) == 2


def test_observer_registry_and_errors(small):
    layout = _layout(small, 4)
    with pytest.raises(ObserverError, match="unknown observer 'bogus'"):
        design_observer(small, layout, method="bogus")
    full = build_model(load_preset("paper"))
    # a sensor inside a merged element measures that element's link (the nearest kept one)
    anywhere = SensorLayout(points=(3, 5, 77, 140, 145), rate=1000.0)
    np.testing.assert_array_equal(sensor_rows(small, anywhere), [0, 1, 9, 16, 17])
    assert design_observer(small, _layout(full, 5)).system.n_outputs == 7
    with pytest.raises(ModelError, match=r"contact point 146 is outside the loop \(0\.\.145\)"):
        sensor_rows(small, SensorLayout(points=(146,), rate=1000.0))
    with pytest.raises(ValueError, match="ObserverNoise.force"):
        ObserverNoise(force=-1.0)
    # the state-space pieces agree with the system's measurement rows
    ss = state_space(small, inputs="torque", points=list(range(small.n)))
    assert ss.C.shape == (small.n + 2, small.n_states)
