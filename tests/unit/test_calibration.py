"""The model-error correction fitted on virtual-prototype runs (observe.calibration): the
least-squares core against a known map, the features' closed forms, the virtual design, the
error paths, and the whole route on a short conveyor whose truth the configuration does
not describe (load and pretension off), judged against the interpolation baseline."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from chaintension.config import load_preset
from chaintension.errors import ConfigError, DataError
from chaintension.io.sensors import SensorData, layout_from_config, synthesize
from chaintension.model.chain import build_model
from chaintension.observe import (
    ESTIMATORS,
    CalibrationSettings,
    calibration_configs,
    estimate_from_data,
    fit_calibration,
)
from chaintension.observe.calibration import FEATURE_LAGS, calibration_features, fit_map
from chaintension.observe.pipeline import record_layout
from chaintension.simulation.run import simulate
from chaintension.study.evaluate import compare_to_baseline


def _with(cfg, section, **kw):
    return cfg.replace(**{section: dataclasses.replace(getattr(cfg, section), **kw)})


def test_fit_map_recovers_a_linear_map_and_its_band():
    rng = np.random.default_rng(3)
    phi = np.hstack([rng.normal(size=(4000, 5)) * [1e4, 1.0, 3e3, 0.1, 50.0],
                     np.ones((4000, 1))])
    w_true = rng.normal(size=(6, 3)) * [[1e-2], [1e3], [1e-1], [1e4], [10.0], [100.0]]
    noise = rng.normal(size=(4000, 3)) * [10.0, 50.0, 200.0]
    w, sigma = fit_map(phi, phi @ w_true + noise)
    np.testing.assert_allclose(phi @ w, phi @ w_true, atol=0.1 * 200.0 * 3)
    np.testing.assert_allclose(sigma, [10.0, 50.0, 200.0], rtol=0.08)  # normal: quantile/2


def test_fit_map_band_holds_the_two_sigma_share_of_a_skewed_residual():
    rng = np.random.default_rng(4)
    phi = np.hstack([rng.normal(size=(5000, 2)), np.ones((5000, 1))])
    resid = rng.exponential(size=(5000, 2)) - 1.0  # not normal
    w, sigma = fit_map(phi, resid)
    inside = np.abs(resid - phi @ w) <= 2 * sigma
    np.testing.assert_allclose(inside.mean(axis=0), 0.9545, atol=2e-3)


def test_features_closed_form():
    t = np.arange(100) * 1e-3
    y = np.column_stack([1000.0 + 5e4 * t, 2000.0 + 0 * t])  # a 50 N/ms ramp and a constant
    data = SensorData(time=t, points=np.array([3, 9]), tension=y,
                      speed=np.full((100, 2), 2.0), torque=np.full((100, 2), 7.0))
    phi = calibration_features(data, np.array([900.0, 2000.0]))
    nl = len(FEATURE_LAGS)
    assert phi.shape == (100, (1 + nl) * 2 + 5)
    np.testing.assert_allclose(phi[:, 0], y[:, 0] - 900.0)
    np.testing.assert_allclose(phi[:, 1], 0.0)
    for j, lag in enumerate(FEATURE_LAGS):  # the difference over the lag: slope x lag
        k = int(round(lag / 1e-3))
        np.testing.assert_allclose(phi[k:, 2 + 2 * j], 5e4 * lag, rtol=1e-9)
        np.testing.assert_allclose(phi[:k, 2 + 2 * j], 5e4 * t[:k], rtol=1e-9)
    np.testing.assert_allclose(phi[:, 2 + 2 * nl:6 + 2 * nl], [[2.0, 2.0, 7.0, 7.0]] * 100)
    np.testing.assert_allclose(phi[:, -1], 1.0)


def test_features_fill_missing_readings():
    t = np.arange(10) * 1e-3
    y = np.full((10, 1), 1000.0)
    y[4] = np.nan
    sp = np.full((10, 2), 2.0)
    sp[5, 1] = np.nan
    data = SensorData(time=t, points=np.array([3]), tension=y, speed=sp,
                      torque=np.zeros((10, 2)))
    phi = calibration_features(data, np.array([900.0]), filled=np.full((10, 1), 950.0),
                               fill_speed_torque=np.array([1.5, 1.5, 0.0, 0.0]))
    assert np.isfinite(phi).all()
    assert phi[4, 0] == 50.0 and phi[5, 2 + len(FEATURE_LAGS)] == 1.5


def test_calibration_configs_one_at_a_time():
    cfg = load_preset("paper")
    runs = calibration_configs(cfg, 0.25)
    assert list(runs) == ["configured", "coal x0.75", "pretension x0.75", "speed x0.75",
                          "coal x1.25", "pretension x1.25", "speed x1.25"]
    assert runs["configured"] is cfg
    assert runs["coal x0.75"].load.coal_per_metre == pytest.approx(
        0.75 * cfg.load.coal_per_metre)
    assert runs["coal x0.75"].conveyor == cfg.conveyor
    assert runs["pretension x1.25"].conveyor.pretension == pytest.approx(
        1.25 * cfg.conveyor.pretension)
    assert runs["speed x1.25"].drive.speed == pytest.approx(1.25 * cfg.drive.speed)
    dry = _with(cfg, "load", coal_per_metre=0.0)
    assert "coal x0.75" not in calibration_configs(dry, 0.25)
    assert list(calibration_configs(cfg, 0.1, ("speed",))) == ["configured", "speed x0.9",
                                                                "speed x1.1"]


@pytest.mark.parametrize(("kw", "match"), [
    ({"spread": 0.0}, "calibration spread = 0.0: expected a number between 0 and 1"),
    ({"spread": 1.5}, "calibration spread = 1.5"),
    ({"spread": float("nan")}, "calibration spread = nan"),
    ({"duration": 0.05}, "calibration duration = 0.05: expected more than 0.1 s"),
    ({"vary": ("pretension", "length")},
     "calibration vary = 'length': expected one of coal, pretension, speed"),
])
def test_settings_validated(kw, match):
    with pytest.raises(ConfigError, match=match):
        CalibrationSettings(**kw)


def test_calibrated_is_an_estimator():
    assert "calibrated" in ESTIMATORS


def test_fit_needs_the_configuration():
    cfg = load_preset("paper")
    model = build_model(cfg)
    bare = dataclasses.replace(model, config=None)
    with pytest.raises(DataError, match="needs the model's configuration"):
        fit_calibration(bare, layout_from_config(cfg, q=4))


@pytest.fixture(scope="module")
def short_face():
    """A 40-pitch paper conveyor, its calibration over the pretension (3 virtual runs of
    1.6 s: each prototype run's settling costs a few seconds) and a truth at 0.85 x the
    configured pretension."""
    cfg = load_preset("paper")
    cfg = _with(cfg, "conveyor", centre_distance=40 * cfg.chain.pitch)
    truth_cfg = _with(cfg, "conveyor", pretension=0.85 * cfg.conveyor.pretension)
    truth = simulate(build_model(truth_cfg), duration=1.6, plant="prototype").to_xarray()
    model = build_model(cfg)
    data = synthesize(truth, layout_from_config(cfg, q=4), rng=np.random.default_rng(1))
    layout = record_layout(model, data)
    cal = fit_calibration(model, layout, settings=CalibrationSettings(
        duration=1.6, vary=("pretension",)))
    return cfg, model, truth, data, layout, cal


@pytest.mark.slow
def test_calibrated_beats_the_baseline_on_a_truth_off_the_configuration(short_face):
    cfg, model, truth, data, layout, cal = short_face
    assert cal.runs == ("configured", "pretension x0.75", "pretension x1.25")
    est = cal.apply(model, data, layout).to_xarray()
    assert est.attrs["observer"] == "calibrated"
    assert "model-error correction" in est["tension"].attrs["long_name"]
    base = estimate_from_data(model, data, method="interpolate").to_xarray()
    c = compare_to_baseline(est, base, truth, window=(1.0, 1.6))
    assert c.estimate.rms_overall <= 0.5 * c.baseline.rms_overall, c
    assert c.baseline_wins.size == 0, c.baseline_wins
    assert c.estimate.rms_relative < 0.015
    assert 0.85 <= c.estimate.coverage_points.min() and c.estimate.coverage_2sigma <= 0.995


@pytest.mark.slow
def test_calibrated_missing_samples_fall_back_to_the_wider_band(short_face):
    cfg, model, truth, data, layout, cal = short_face
    tension = data.tension.copy()
    tension[500:520, 1] = np.nan
    gappy = dataclasses.replace(data, tension=tension)
    res = cal.apply(model, gappy, layout)
    base = estimate_from_data(model, gappy, method="interpolate")
    assert np.isfinite(res.tension).all()
    assert np.all(res.tension_std[500:520] >= base.tension_std[500:520])
    np.testing.assert_array_equal(res.tension_std[0], cal.sigma)


@pytest.mark.slow
def test_calibration_refuses_another_layout(short_face):
    cfg, model, truth, data, layout, cal = short_face
    other = dataclasses.replace(layout, points=tuple(p + 1 for p in layout.points))
    with pytest.raises(DataError, match=r"fitted for sensors at \[0, "):
        cal.apply(model, data, other)
    with pytest.raises(DataError, match="fitted at 1000 Hz, the record is sampled at 500 Hz"):
        cal.apply(model, data, dataclasses.replace(layout, rate=500.0))
    with pytest.raises(DataError, match="another I0 or conveyor"):
        cal.check(build_model(cfg, I0=2), layout)
