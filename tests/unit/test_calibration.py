"""The model-error correction fitted on virtual-prototype runs (observe.calibration): the
least-squares core against a known map, the held-out residuals' closed form, the features'
closed forms, the virtual design, the error paths, the whole route on a short conveyor whose
truth the configuration does not describe (load and pretension off), judged against the
interpolation baseline, the held-out-sensor check that widens the band, and the calibration
as a file (observe.calibration_file; a hypothesis round trip, the CLI's calibrate and
estimate --calibration, and their refusals)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import xarray as xr
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from chaintension.cli import main
from chaintension.config import config_to_toml, load_preset
from chaintension.errors import ConfigError, DataError
from chaintension.io.sensors import SensorData, layout_from_config
from chaintension.model.chain import build_model
from chaintension.observe import (
    ESTIMATORS,
    CalibrationSettings,
    calibration_configs,
    estimate_from_data,
    fit_calibration,
    read_calibration,
    write_calibration,
)
from chaintension.observe.calibration import (
    FEATURE_LAGS,
    Calibration,
    calibration_features,
    fit_map,
    held_out_residuals,
)
from chaintension.observe.calibration_band import (
    design_steps,
    fit_step_map,
    operating_point_band,
    operating_summary,
)
from chaintension.observe.calibration_base import StateBasis
from chaintension.observe.calibration_file import calibration_dataset, feature_names
from chaintension.observe.calibration_runs import calibration_key
from chaintension.observe.resolution import to_full_resolution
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


@pytest.mark.parametrize("chunk", [1, 7, 256])
def test_fit_map_in_chunks_of_runs_is_the_whole_least_squares(chunk):
    """The SVD applied chunk by chunk to a list of runs' corrections against numpy's
    lstsq on the stacked matrix (the same scaling), a nearly collinear column included
    (rows that do not match are refused)."""
    rng = np.random.default_rng(8)
    phi = np.hstack([rng.normal(size=(900, 4)) * [1e4, 1.0, 3e3, 0.1], np.ones((900, 1))])
    phi = np.hstack([phi, phi[:, :1] * 2e-4 + rng.normal(size=(900, 1)) * 1e-3])
    r = rng.normal(size=(900, 23)) * 100 + phi[:, :1] * 0.3
    runs = [r[:300], r[300:650], r[650:]]
    w, sigma = fit_map(phi, runs, chunk=chunk)
    scale = phi.std(axis=0)
    scale[-2] = 1.0  # the constant column keeps its own size, as fit_map scales it
    want, *_ = np.linalg.lstsq(phi / scale, r, rcond=None)
    want /= scale[:, None]
    np.testing.assert_allclose(phi @ w, phi @ want, rtol=0, atol=1e-8 * np.abs(r).max())
    np.testing.assert_allclose(sigma, 0.5 * np.quantile(np.abs(r - phi @ want), 0.9545,
                                                        axis=0), rtol=1e-9)
    w2, sigma2 = fit_map(phi, r, chunk=chunk)
    np.testing.assert_allclose(w2, w, rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="900 feature rows, 650 correction rows"):
        fit_map(phi, runs[:2])


def test_fit_map_band_holds_the_two_sigma_share_of_a_skewed_residual():
    rng = np.random.default_rng(4)
    phi = np.hstack([rng.normal(size=(5000, 2)), np.ones((5000, 1))])
    resid = rng.exponential(size=(5000, 2)) - 1.0  # not normal
    w, sigma = fit_map(phi, resid)
    inside = np.abs(resid - phi @ w) <= 2 * sigma
    np.testing.assert_allclose(inside.mean(axis=0), 0.9545, atol=2e-3)


def test_held_out_residuals_see_what_the_other_runs_do_not():
    rng = np.random.default_rng(5)
    w_true = np.array([[3.0], [0.0]])
    feats, targets = [], []
    for offset in (0.0, 100.0, 200.0):  # each run carries its own constant error
        phi = np.hstack([rng.normal(size=(2000, 1)), np.ones((2000, 1))])
        feats.append(phi)
        targets.append(phi @ w_true + offset)
    res = held_out_residuals(feats, targets)
    # left out, a run's offset is predicted by the others' mean: -150, 0, +150
    np.testing.assert_allclose([r.mean() for r in res], [-150.0, 0.0, 150.0], atol=0.1)
    _, in_sample = fit_map(np.vstack(feats), np.vstack(targets))
    assert 0.5 * np.quantile(np.abs(np.vstack(res)), 0.9545) > 1.4 * in_sample[0]
    with pytest.raises(DataError, match="needs at least two runs"):
        held_out_residuals(feats[:1], targets[:1])
    # the bands of the three kinds, closed form: the fit's, the held-out runs' whole
    # residual, and the fit's with the held-out runs' mean error (+-150, 0) in quadrature
    from chaintension.observe.calibration_fit import band_of_kind as _band

    assert _band("fit", feats, targets, in_sample) is in_sample
    np.testing.assert_allclose(_band("held-out", feats, targets, in_sample),
                               0.5 * np.quantile(np.abs(np.vstack(res)), 0.9545))
    np.testing.assert_allclose(_band("fit+bias", feats, targets, in_sample),
                               np.hypot(in_sample, np.sqrt(2 * 150.0**2 / 3)), rtol=1e-3)
    assert _band("fit+bias", feats[:1], targets[:1], in_sample) is in_sample


def test_calibration_key_is_the_physics_and_the_sensors_noise():
    cfg = load_preset("paper")
    key = calibration_key(cfg)
    assert len(key) == 64
    same = dataclasses.replace(cfg, name="renamed", monitor=dataclasses.replace(
        cfg.monitor, over_tension_alarm=0.35))
    assert calibration_key(same) == key
    assert calibration_key(_with(cfg, "sensors", tension_points=4)) == key
    assert calibration_key(_with(cfg, "conveyor", pretension=49e3)) != key
    assert calibration_key(_with(cfg, "sensors", tension_noise=0.02)) != key


def test_a_new_monitor_setting_keeps_the_calibration_key(monkeypatch):
    """The key hashes the physics, not the [monitor] section even at its defaults: a new
    monitor setting (``opcua_crl`` was one) must not make every calibration file foreign."""
    import chaintension.observe.calibration_runs as cr

    cfg = load_preset("paper")
    key = calibration_key(cfg)
    real = cr.config_to_dict
    calls = []

    def with_a_new_key(c):
        doc = real(c)
        doc["monitor"]["a_setting_added_later"] = ""
        calls.append(1)
        return doc

    monkeypatch.setattr(cr, "config_to_dict", with_a_new_key)
    assert calibration_key(cfg) == key
    assert calls  # the key was made from the document with the new key in it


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
    ({"plant": "exudyn"}, "calibration plant = 'exudyn': expected one of .*prototype"),
    ({"band": "loo"}, "calibration band = 'loo': expected one of operating-point, "
                      "fit\\+bias, held-out, fit"),
    ({"base": "calibrated"}, "calibration base = 'calibrated': expected one of interpolate, "
                             "kalman"),
    ({"phase_harmonics": -1}, "calibration phase_harmonics = -1: expected an integer in 0..10"),
    ({"phase_harmonics": 11}, "phase_harmonics = 11"),
    ({"phase_harmonics": 2.0}, "phase_harmonics = 2.0"),
    ({"phase_harmonics": True}, "phase_harmonics = True"),
    ({"truth_band": 0.0}, "calibration truth_band = 0.0: expected a number of Hz > 0"),
    ({"truth_band": float("nan")}, "truth_band = nan"),
    ({"base": "kalman", "base_modes": 0}, "calibration base_modes = 0: expected a whole "
                                          "number of modes >= 1"),
    ({"base": "kalman", "base_modes": 2.5}, "base_modes = 2.5"),
    ({"base": "kalman", "base_modes": True}, "base_modes = True"),
    ({"base_modes": 4}, "base_modes needs an observer base"),
    ({"base_state": -1}, "calibration base_state = -1: expected a whole number of state "
                         "components in 0..4096"),
    ({"base_state": 5000}, "base_state = 5000"),
    ({"base_state": 2.0}, "base_state = 2.0"),
    ({"base_state": True}, "base_state = True"),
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
def short_face(short_face_runs):
    """The short conveyor of ``conftest.short_face_runs`` with its calibration."""
    cfg, model, truth, data, layout, settings_, runs = short_face_runs
    cal = fit_calibration(model, layout, settings=settings_, runs=runs)
    _RUNS["short_face"] = (settings_, runs)
    return cfg, model, truth, data, layout, cal


_RUNS = {}  # the short face's virtual runs, for fits of other models on them


@pytest.fixture(scope="module")
def short_face_bias(short_face):
    """The short face's calibration with the record-independent ``fit+bias`` band (the
    check's and the gaps' rules are judged against a band that is one array)."""
    cfg, model, truth, data, layout, _ = short_face
    settings_, runs = _RUNS["short_face"]
    cal = fit_calibration(model, layout, runs=runs,
                          settings=dataclasses.replace(settings_, band="fit+bias"))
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
def test_a_modal_observer_as_the_base(short_face):
    """The correction on top of the modal Kalman observer (the paper's other
    dimension-minimized observer, ``base_modes``) of the short face: designed with that
    many modes at the fit and again at each record, and better than both the observer
    alone and the interpolation baseline."""
    cfg, model, truth, data, layout, _ = short_face
    settings_, runs = _RUNS["short_face"]
    modal = fit_calibration(model, layout, runs=runs, settings=dataclasses.replace(
        settings_, base="kalman", base_modes=6))
    est = modal.apply(model, data, layout).to_xarray()
    assert est.attrs["calibration_base"] == "kalman (6 modes), 16 state components"
    base = estimate_from_data(model, data, method="interpolate").to_xarray()
    alone = estimate_from_data(model, data, modes=6).to_xarray()
    assert alone.attrs["n_states"] == 2 * 6 + 4
    c = compare_to_baseline(est, base, truth, window=(1.0, 1.6))
    a = compare_to_baseline(alone, base, truth, window=(1.0, 1.6))
    assert c.estimate.rms_overall < 0.5 * a.estimate.rms_overall, (c, a)
    assert c.estimate.rms_overall < c.baseline.rms_overall


@pytest.mark.slow
def test_calibrated_missing_samples_fall_back_to_the_wider_band(short_face_bias):
    cfg, model, truth, data, layout, cal = short_face_bias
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


@pytest.mark.slow
def test_held_out_band_is_wider_than_the_fit_and_covers(short_face):
    cfg, model, truth, data, layout, cal = short_face
    assert cal.settings.band == "operating-point"  # the default
    settings_, runs = _RUNS["short_face"]
    bias = fit_calibration(model, layout, runs=runs,
                           settings=dataclasses.replace(settings_, band="fit+bias"))
    assert np.all(bias.sigma >= bias.sigma_fit * 0.999)
    np.testing.assert_array_equal(bias.weights, cal.weights)  # only the band differs
    assert cal.check_weights.shape == (cal.weights.shape[0], 4)
    assert np.all(cal.check_rms > 0)


def test_operating_point_band_closed_form():
    # runs: configured, coal x0.75, coal x1.25, speed x0.75 (spread 0.25; no speed x1.25)
    steps = design_steps(["configured", "coal x0.75", "coal x1.25", "speed x0.75"],
                         ("coal", "speed"), 0.25)
    np.testing.assert_allclose(steps, [[0, 0], [-1, 0], [1, 0], [0, -1]])
    run_sigma = np.array([[10.0, 10.0], [30.0, 10.0], [10.0, 4.0], [20.0, 10.0]])
    # at the configuration: the configured run's band
    np.testing.assert_allclose(operating_point_band(run_sigma, steps, [0.0, 0.0]),
                               [10.0, 10.0])
    # half way to less coal and all the way to less speed: 10 + 0.5 * 20 + 1 * 10
    np.testing.assert_allclose(operating_point_band(run_sigma, steps, [-0.5, -1.0]),
                               [30.0, 10.0])
    # past the design (1.5 x the coal step) it extrapolates; a narrower run's band (4 at
    # the second point) does not narrow it
    np.testing.assert_allclose(operating_point_band(run_sigma, steps, [-1.5, 0.0]),
                               [40.0, 10.0])
    np.testing.assert_allclose(operating_point_band(run_sigma, steps, [1.2, 0.0]),
                               [10.0, 10.0])
    # more speed: no run on that side, nothing added
    np.testing.assert_allclose(operating_point_band(run_sigma, steps, [0.0, 0.7]),
                               [10.0, 10.0])
    # the step map recovers a linear relation of the summaries
    rng = np.random.default_rng(3)
    summ = np.column_stack([np.ones(7), rng.normal(0, 1e3, 7), rng.normal(2, 0.1, 7),
                            rng.normal(0, 1e4, 7)])
    b_true = np.array([[0.1, -2.0], [1e-3, 0.0], [0.5, 3.0], [0.0, 1e-4]])
    np.testing.assert_allclose(summ @ fit_step_map(summ, summ @ b_true), summ @ b_true,
                               atol=1e-9)
    phi = np.zeros((5, 8 * 2 + 5))
    phi[:, :2] = [100.0, 300.0]
    phi[:, 16:18] = [2.0, 4.0]
    phi[:, 18:20] = [1e3, 2e3]
    np.testing.assert_allclose(operating_summary(phi, 2), [1.0, 200.0, 3.0, 3e3])
    with pytest.raises(DataError, match="calibration run 'length x2': expected 'configured'"):
        design_steps(["configured", "length x2"], ("coal",), 0.25)
    with pytest.raises(DataError, match="needs the configured run"):
        operating_point_band(run_sigma[1:], steps[1:], [0.0, 0.0])


@pytest.mark.slow
def test_operating_point_band_reads_the_record_s_step(short_face):
    cfg, model, truth, data, layout, cal = short_face
    # the truth is at 0.85 x the pretension: -0.6 of the 0.25 design step
    assert cal.run_step.tolist() == [[0.0], [-1.0], [1.0]]
    op = dataclasses.replace(cal, settings=dataclasses.replace(cal.settings,
                                                               band="operating-point"))
    res = op.apply(model, data, layout)
    step = float(res.attrs["calibration_operating_step"].split()[1])
    assert step == pytest.approx(-0.6, abs=0.15)
    factor = res.attrs["calibration_band_factor"]
    np.testing.assert_allclose(
        res.tension_std[0], factor * operating_point_band(cal.run_sigma, cal.run_step, [step]),
        rtol=1e-2)
    np.testing.assert_array_equal(res.tension, cal.apply(model, data, layout).tension)
    # fitted with the band: its sigma is the configured run's own band
    fitted = fit_calibration(model, layout, settings=op.settings,
                             runs=_RUNS["short_face"][1])
    np.testing.assert_allclose(fitted.sigma, cal.run_sigma[0])
    with pytest.raises(DataError, match="needs the configured run"):
        fit_calibration(model, layout, settings=op.settings, runs=_RUNS["short_face"][1][1:])


@pytest.mark.slow
def test_check_widens_the_band_where_the_record_is_not_like_the_runs(short_face_bias):
    cfg, model, truth, data, layout, cal = short_face_bias
    like = cal.check_ratio(model, data)
    assert like < 1.5  # a record of the same physics: about as predictable as the runs
    res = cal.apply(model, data, layout)
    assert res.attrs["calibration_check_ratio"] == pytest.approx(like)
    assert res.attrs["calibration_plant"] == "prototype"
    np.testing.assert_allclose(res.tension_std[0], max(1.0, like) * cal.sigma)
    # one sensor 5 % off (a chain or a sensor unlike the virtual prototype there)
    tension = data.tension.copy()
    tension[:, 2] *= 1.05
    odd = dataclasses.replace(data, tension=tension)
    ratio = cal.check_ratio(model, odd)
    assert ratio > 1.5 and ratio > 2 * like
    # the sensor check flags that sensor (and only it) and drops it ...
    flagged = cal.faulty_sensors(model, odd)
    assert list(np.flatnonzero(flagged >= 0)) == [2]
    res = cal.apply(model, odd, layout)
    assert res.sensor_fault.tolist() == [False, False, True, False, False, False]
    assert res.attrs["calibration_flagged"] == f"{layout.points[2]}@{res.fault_time[2]:.3f}s"
    # ... without it (a file written before the sensor check) the band widens instead
    cal = dataclasses.replace(cal, check_mean_rms=None)
    assert (cal.faulty_sensors(model, odd) == -1).all()
    res = cal.apply(model, odd, layout)
    assert res.attrs["calibration_band_factor"] == pytest.approx(ratio)
    np.testing.assert_allclose(res.tension_std[0], ratio * cal.sigma)
    off = dataclasses.replace(cal, settings=dataclasses.replace(cal.settings, check=False))
    np.testing.assert_allclose(off.apply(model, odd, layout).tension_std[0], cal.sigma)


@pytest.mark.slow
@pytest.mark.parametrize("sensor", [1, 3])
def test_sensor_check_finds_a_2kN_bias_within_half_a_second_and_nothing_healthy(short_face,
                                                                                sensor):
    """Sensors 1 and 3 of the short face: their held-out prediction's moving mean is good
    to 220-250 N on the three 1.6 s runs (sensor 0, at the head sprocket, to 1.2 kN over
    0.1 s and 660 N over the long window's 0.3 s, measured on this design's 0.6 s of
    steady running per run: a 2 kN bias there is 3 sigma, not seen on this small design;
    the paper preset's figures, where it is, are in benchmarks/sensor_check_bias.py)."""
    cfg, model, truth, data, layout, cal = short_face
    np.testing.assert_allclose(np.diag(cal.bias_sensitivity(model)), 1.0)
    assert (cal.check_long_rms < cal.check_mean_rms).all()  # the long window averages more
    assert (cal.faulty_sensors(model, data) == -1).all()  # the healthy record: no flag
    assert cal.apply(model, data, layout).attrs["calibration_flagged"] == "none"
    tension = data.tension.copy()
    start = 1.05
    tension[data.time >= start, sensor] += 2e3
    bad = dataclasses.replace(data, tension=tension)
    flag = cal.faulty_sensors(model, bad)
    assert list(np.flatnonzero(flag >= 0)) == [sensor]
    assert 0.0 <= data.time[flag[sensor]] - start < 0.5
    res = cal.apply(model, bad, layout)
    assert res.sensor_fault[sensor] and res.fault_time[sensor] == data.time[flag[sensor]]
    assert res.to_xarray()["sensor_fault"].values[sensor] == 1
    # the flagged sensor's readings are not used: the estimate at its point follows the
    # others, not the bias
    j = int(np.flatnonzero(model.table.contact_origin == layout.points[sensor])[0])
    late = data.time >= data.time[flag[sensor]] + 0.1
    act = truth["tension"].sel(contact_point=layout.points[sensor]).interp(
        time=data.time[late]).values
    assert np.abs(np.mean(res.tension[late, j] - act)) < 700.0


@pytest.mark.slow
def test_calibration_refuses_another_conveyor(short_face):
    cfg, model, truth, data, layout, cal = short_face
    other = build_model(_with(cfg, "load", coal_per_metre=400.0))
    with pytest.raises(DataError, match="fitted for another conveyor .configuration key "
                                        f"{cal.config_key[:12]}, this one"):
        cal.apply(other, data, layout)


def _calibrations():
    """Small synthetic calibrations (no virtual runs)."""
    @st.composite
    def build(draw):
        q = draw(st.integers(1, 4))
        points = sorted(draw(st.sets(st.integers(0, 145), min_size=q, max_size=q)))
        n = draw(st.integers(1, 6))
        harmonics = draw(st.sampled_from([0, 1, 3]))
        f = (1 + len(FEATURE_LAGS)) * q + 5 + 12 * harmonics
        finite = st.floats(-1e6, 1e6, allow_nan=False, width=64)
        arr = lambda *shape: np.array(draw(st.lists(finite, min_size=int(np.prod(shape)),  # noqa: E731
                                                    max_size=int(np.prod(shape))))).reshape(shape)
        check = draw(st.booleans()) and q >= 2
        vary = tuple(draw(st.lists(st.sampled_from(["coal", "pretension", "speed"]),
                                   unique=True)))
        settings_ = CalibrationSettings(
            spread=draw(st.floats(0.01, 0.99)),
            duration=draw(st.one_of(st.none(), st.floats(0.2, 100.0))),
            plant=draw(st.sampled_from(["prototype", "multibody"])),
            seed=draw(st.integers(0, 2**31 - 1)), vary=vary,
            band=draw(st.sampled_from(["fit+bias", "held-out", "fit", "operating-point"])),
            check=check,
            base=(base := draw(st.sampled_from(["interpolate", "kalman"]))),
            base_modes=None if base == "interpolate" else draw(
                st.one_of(st.none(), st.integers(1, 500))),
            base_state=draw(st.integers(0, 64)),
            phase_harmonics=harmonics, truth_band=draw(st.sampled_from([None, 20.0, 12.5])))
        basis, f_check = None, f  # the held-out maps read no state
        if base != "interpolate" and draw(st.booleans()):
            big_n = draw(st.integers(1, 6))
            comps = draw(st.integers(1, big_n))
            basis = StateBasis(mean=arr(big_n), basis=arr(big_n, comps))
            f += comps
        k, m = draw(st.integers(1, 7)), max(1, len(vary))
        per_run = draw(st.booleans())
        return Calibration(
            run_sigma=np.abs(arr(k, n)) if per_run else None,
            run_step=arr(k, m) if per_run else None,
            step_map=arr(4, m) if per_run else None, state_basis=basis,
            points=tuple(points), rate=draw(st.floats(1.0, 1e5)),
            contact_point=np.array(sorted(draw(st.sets(st.integers(0, 1000), min_size=n,
                                                       max_size=n)))),
            weights=arr(f, n), sigma=np.abs(arr(n)), sigma_fit=np.abs(arr(n)),
            check_weights=arr(f_check, q) if check else None,
            check_rms=np.abs(arr(q)) if check else None, feature_mean=arr(f),
            check_mean_rms=np.abs(arr(q)) if check else None,
            check_long_rms=np.abs(arr(q)) if check and draw(st.booleans()) else None,
            runs=tuple(draw(st.lists(st.text("abcx .0123456789", min_size=1, max_size=12)
                                     .map(str.strip).filter(bool), max_size=7))),
            settings=settings_, fit_s=draw(st.floats(0.0, 1e4)),
            config_key=draw(st.text("0123456789abcdef", min_size=64, max_size=64)),
            created="2026-12-15T12:00:00+00:00", version="0.1.0")
    return build()


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cal=_calibrations())
def test_calibration_file_round_trip(tmp_path_factory, cal):
    path = tmp_path_factory.mktemp("cal") / "cal.nc"
    write_calibration(cal, path, config_toml="name = 'x'\n")
    back = read_calibration(path)
    for name in ("points", "rate", "runs", "settings", "fit_s", "config_key", "created",
                 "version"):
        assert getattr(back, name) == getattr(cal, name), name
    for name in ("contact_point", "weights", "sigma", "sigma_fit", "feature_mean",
                 "check_weights", "check_rms", "check_mean_rms", "check_long_rms",
                 "run_sigma", "run_step", "step_map"):
        a, b = getattr(back, name), getattr(cal, name)
        assert (a is None) == (b is None), name
        if a is not None:
            np.testing.assert_array_equal(a, b)
    assert (back.state_basis is None) == (cal.state_basis is None)
    if cal.state_basis is not None:
        np.testing.assert_array_equal(back.state_basis.mean, cal.state_basis.mean)
        np.testing.assert_array_equal(back.state_basis.basis, cal.state_basis.basis)


def test_a_file_without_the_long_window_reads_as_the_short_window_alone(tmp_path):
    q, n = 2, 3
    f = (1 + len(FEATURE_LAGS)) * q + 5
    cal = Calibration(points=(0, 9), rate=1000.0, contact_point=np.arange(n),
                      weights=np.ones((f, n)), sigma=np.ones(n), sigma_fit=np.ones(n),
                      check_weights=np.ones((f, q)), check_rms=np.full(q, 300.0),
                      feature_mean=np.zeros(f), runs=("configured",),
                      settings=CalibrationSettings(phase_harmonics=0), fit_s=1.0,
                      check_mean_rms=np.array([900.0, 250.0]),
                      check_long_rms=np.array([240.0, 90.0]))
    ds = calibration_dataset(cal)
    assert ds["check_long_rms"].attrs["units"] == "N"
    ds.drop_vars("check_long_rms").to_netcdf(tmp_path / "old.nc", engine="netcdf4")
    old = read_calibration(tmp_path / "old.nc")
    assert old.check_long_rms is None
    np.testing.assert_array_equal(old.check_mean_rms, cal.check_mean_rms)


def test_feature_names():
    names = feature_names([3, 9])
    assert names[:2] == ["d_3", "d_9"] and names[2:4] == ["d_3-lag2ms", "d_9-lag2ms"]
    assert names[-5:] == ["speed_head", "speed_tail", "torque_head", "torque_tail", "1"]
    assert len(names) == (1 + len(FEATURE_LAGS)) * 2 + 5
    with_phase = feature_names([3, 9], 2)
    assert with_phase[:len(names)] == names and len(with_phase) == len(names) + 24
    assert with_phase[len(names):len(names) + 2] == ["phase_head_cos1", "phase_head_sin1"]
    assert with_phase[-1] == "phase_tail_sin2*speed"
    with_state = feature_names([3, 9], 2, 3)
    assert with_state[:len(with_phase)] == with_phase
    assert with_state[len(with_phase):] == ["state_pc1", "state_pc2", "state_pc3"]


def _turning(n=3000, offset=0.0):
    """A record of two turning wheels whose torque ripples with the pockets (z = 7, 9)."""
    t = np.arange(n) * 1e-3
    theta = np.column_stack([2.5 * t, 2.4 * t])
    torque = np.column_stack([3000 + 400 * np.cos(7 * theta[:, 0] - 1.0),
                              2000 + 200 * np.cos(9 * theta[:, 1] + 0.4)])
    rng = np.random.default_rng(7)
    return SensorData(time=t, points=np.array([3, 9]),
                      tension=6e4 + rng.normal(0, 100, (n, 2)),
                      speed=np.column_stack([np.full(n, 2.5), np.full(n, 2.4)]),
                      torque=torque, angle=theta + offset), theta


def test_phase_features_let_the_map_carry_a_pocket_periodic_error_whatever_the_encoder():
    from chaintension.observe.phase import PhaseSpec

    spec = PhaseSpec(pockets=(7, 9), harmonics=2, pretension=5e4, speed=2.5)
    data, theta = _turning()
    # an error periodic in each wheel's pockets, tied to where the torque ripples
    r = (300 * np.cos(7 * theta[:, 0] - 1.0 + 0.5) + 80 * np.sin(2 * (9 * theta[:, 1] + 0.4)))
    profile = np.array([6e4, 6e4])
    plain = calibration_features(data, profile)
    phi = calibration_features(data, profile, phase=spec)
    assert phi.shape[1] == plain.shape[1] + 24
    np.testing.assert_array_equal(phi[:, :plain.shape[1]], plain)
    w, sigma = fit_map(phi, r[:, None])
    assert sigma[0] < 2.0  # carried: the residual is the noise's leak only
    assert fit_map(plain, r[:, None])[1][0] > 100.0  # without the phase: not carried
    # the same weights on a record whose encoder zero is elsewhere
    other, _ = _turning(offset=1.234)
    np.testing.assert_allclose(calibration_features(other, profile, phase=spec) @ w,
                               phi @ w, atol=2.0)


def test_read_calibration_refuses_what_is_not_one(tmp_path):
    with pytest.raises(DataError, match="no such calibration file"):
        read_calibration(tmp_path / "absent.nc")
    (tmp_path / "junk.nc").write_text("not netCDF")
    with pytest.raises(DataError, match="junk.nc: not a netCDF calibration"):
        read_calibration(tmp_path / "junk.nc")
    xr.Dataset(attrs={"title": "chaintension estimate"}).to_netcdf(tmp_path / "est.nc")
    with pytest.raises(DataError, match="not a chaintension calibration .title "
                                        "'chaintension estimate'"):
        read_calibration(tmp_path / "est.nc")
    xr.Dataset(attrs={"title": "chaintension calibration",
                      "feature_lags_s": [0.005, 0.02]}).to_netcdf(tmp_path / "old.nc")
    with pytest.raises(DataError, match=r"made with other features \(lags \[0.005, 0.02\] s"):
        read_calibration(tmp_path / "old.nc")


def _short_config(tmp_path, cfg):
    path = tmp_path / "short.toml"
    path.write_text(config_to_toml(cfg))
    return path


def test_cli_calibrate_writes_a_calibration(tmp_path, capsys):
    cfg = load_preset("paper")
    cfg = _with(cfg, "conveyor", centre_distance=40 * cfg.chain.pitch)
    toml = _short_config(tmp_path, cfg)
    out = tmp_path / "cal.nc"
    rc = main(["calibrate", str(toml), "--q", "4", "--plant", "linear", "--duration", "0.3",
               "--vary", "speed", "--out", str(out)])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "calibrating on 3 virtual linear runs of 0.3 s each" in cap.err
    assert cap.err.count("calibration run ") == 3 and "calibration run 3/3 (speed x1.25" in cap.err
    assert f"wrote {out}: calibration of paper (I0 = 1) for tension sensors at 0, " in cap.out
    cal = read_calibration(out)
    assert cal.settings.plant == "linear" and cal.runs == ("configured", "speed x0.75",
                                                           "speed x1.25")
    assert cal.config_key == calibration_key(cfg) and len(cal.points) == 4
    assert xr.load_dataset(out).attrs["config"] == config_to_toml(cfg)


def test_cli_calibrate_on_a_modal_observer_with_its_state(tmp_path, capsys):
    """``--base kalman --modes 3 --base-state 5``: the file keeps the modal base and five
    state components (the state's leading directions, orthonormal)."""
    cfg = load_preset("paper")
    cfg = _with(cfg, "conveyor", centre_distance=40 * cfg.chain.pitch)
    out = tmp_path / "cal.nc"
    rc = main(["calibrate", str(_short_config(tmp_path, cfg)), "--q", "4", "--plant", "linear",
               "--duration", "0.3", "--vary", "speed", "--base", "kalman", "--modes", "3",
               "--base-state", "5", "--out", str(out), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    cal = read_calibration(out)
    assert cal.settings.base == "kalman" and cal.settings.base_modes == 3
    assert cal.settings.base_state == 5 and cal.state_basis.size == 5
    assert cal.state_basis.mean.size == 2 * 3 + 4
    np.testing.assert_allclose(cal.state_basis.basis.T @ cal.state_basis.basis, np.eye(5),
                               atol=1e-9)
    assert list(xr.load_dataset(out)["feature"].values[-5:]) == [f"state_pc{i}" for i in
                                                                 range(1, 6)]


def test_cli_a_lumped_calibration_estimates_every_link(tmp_path, capsys):
    """``calibrate --I0 2 --base kalman`` then ``estimate --observer calibrated --I0 2
    --calibration``: the file has every link of the full model (the correction fitted at
    every link), says the base's I0, and keeps the lumped model's points."""
    cfg = load_preset("paper")
    cfg = _with(cfg, "conveyor", centre_distance=40 * cfg.chain.pitch)
    toml = _short_config(tmp_path, cfg)
    origin = build_model(cfg, I0=2).table.contact_origin
    pts = ",".join(str(int(origin[i])) for i in (0, 10, 21, 31))
    truth, data, calpath, est = (tmp_path / n for n in ("t.nc", "s.csv", "cal.nc", "e.nc"))
    assert main(["simulate", str(toml), "--duration", "0.4", "--plant", "linear",
                 "--out", str(truth), "--quiet"]) == 0
    assert main(["sensors", str(truth), "--points", pts, "--out", str(data)]) == 0
    rc = main(["calibrate", str(toml), "--data", str(data), "--I0", "2", "--base", "kalman",
               "--plant", "linear", "--duration", "0.3", "--vary", "speed", "--out",
               str(calpath), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    cal = read_calibration(calpath)
    assert cal.contact_point.size == build_model(cfg).n == 82
    assert np.array_equal(cal.base_points, origin)
    capsys.readouterr()
    rc = main(["estimate", str(toml), "--data", str(data), "--observer", "calibrated",
               "--I0", "2", "--calibration", str(calpath), "--out", str(est), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    with xr.open_dataset(est) as ds:
        assert ds.sizes["contact_point"] == 82 and ds.attrs["calibration_base_I0"] == 2
        assert np.isfinite(ds["tension"].values).all()
        assert (ds["tension_std"].values > 0).all()


@pytest.mark.parametrize(("argv", "match"), [
    (["--spread", "1.5"], "calibration spread = 1.5"),
    (["--vary", "coal,length"], "calibration vary = 'length'"),
    (["--data", "s.csv", "--rate", "500"], "--rate comes from the record with --data"),
    (["--modes", "4"], "calibration base_modes needs an observer base"),
    (["--base", "kalman", "--base-state", "5000"], "calibration base_state = 5000"),
])
def test_cli_calibrate_errors(tmp_path, capsys, argv, match):
    (tmp_path / "s.csv").write_text("time\n0\n")
    rc = main(["calibrate", "--preset", "paper", "--out", str(tmp_path / "c.nc"),
               *[str(tmp_path / a) if a == "s.csv" else a for a in argv]])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and match in err, err
    assert not (tmp_path / "c.nc").exists()


@pytest.mark.slow
def test_cli_estimate_reuses_a_calibration_and_refuses_another_conveyors(
        tmp_path, capsys, short_face):
    cfg, model, truth, data, layout, cal = short_face
    toml = _short_config(tmp_path, cfg)
    calpath = tmp_path / "cal.nc"
    write_calibration(cal, calpath, config_toml=config_to_toml(cfg))
    csv = tmp_path / "s.csv"
    data.to_frame().to_csv(csv, index=False)
    est = tmp_path / "est.nc"
    rc = main(["estimate", str(toml), "--data", str(csv), "--observer", "calibrated",
               "--calibration", str(calpath), "--out", str(est)])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "calibrated on prototype runs, band x" in cap.out
    ds = xr.load_dataset(est)
    assert ds.attrs["observer"] == "calibrated" and ds.attrs["calibration_plant"] == "prototype"
    direct = cal.apply(model, data, layout)
    np.testing.assert_allclose(ds["tension"].values, direct.tension, rtol=1e-6, atol=1e-3)
    other = _short_config(tmp_path / "o", _with(cfg, "load", coal_per_metre=400.0)) \
        if (tmp_path / "o").mkdir() is None else None
    rc = main(["estimate", str(other), "--data", str(csv), "--observer", "calibrated",
               "--calibration", str(calpath), "--out", str(tmp_path / "e2.nc")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "fitted for another conveyor" in err, err
    rc = main(["estimate", str(toml), "--data", str(csv), "--calibration", str(calpath),
               "--out", str(tmp_path / "e3.nc")])
    err = capsys.readouterr().err
    assert rc == 2 and "--calibration and --calibration-plant need --observer calibrated" in err
    rc = main(["estimate", str(toml), "--data", str(csv), "--observer", "calibrated",
               "--calibration", str(calpath), "--calibration-plant", "multibody",
               "--out", str(tmp_path / "e4.nc")])
    err = capsys.readouterr().err
    assert rc == 2 and "not both" in err


@pytest.mark.slow
def test_correction_on_top_of_a_reduced_observer(short_face):
    """The correction fitted on top of the Kalman observer of a lumped model (I0 = 2), on
    the same virtual runs: better than that observer alone (< 0.5 x) and than the
    baseline. With the observer's state among the features (the default ``base_state``)
    it is 0.18 x the baseline (measured), against 0.72 x from the readings alone
    (``base_state = 0``): the map undoes the filter's own error once it reads the state
    (:mod:`chaintension.observe.calibration_base`)."""
    cfg, model, truth, data, layout, cal = short_face
    settings_, runs = _RUNS["short_face"]
    lumped = build_model(cfg, I0=2)
    cal2 = fit_calibration(lumped, layout, runs=runs,
                           settings=dataclasses.replace(settings_, base="kalman"))
    plain = fit_calibration(lumped, layout, runs=runs, settings=dataclasses.replace(
        settings_, base="kalman", base_state=0))
    _RUNS["lumped_cal"] = cal2
    assert cal2.runs == cal.runs
    res = cal2.apply(lumped, data, layout)
    n_states = 2 * lumped.n + 2
    assert res.attrs["calibration_base"] == f"kalman, {min(64, n_states)} state components"
    assert plain.apply(lumped, data, layout).attrs["calibration_base"] == "kalman"
    own = list(lumped.table.contact_origin)  # judged at the lumped model's points
    est = res.to_xarray().sel(contact_point=own)
    alone = estimate_from_data(lumped, data).to_xarray()
    base = estimate_from_data(lumped, data, method="interpolate").to_xarray()
    c = compare_to_baseline(est, base, truth, window=(1.0, 1.6))
    a = compare_to_baseline(alone, base, truth, window=(1.0, 1.6))
    p = compare_to_baseline(plain.apply(lumped, data, layout).to_xarray()
                            .sel(contact_point=own), base, truth, window=(1.0, 1.6))
    assert c.estimate.rms_overall < 0.5 * a.estimate.rms_overall, (c, a)
    assert p.estimate.rms_overall < 0.85 * p.baseline.rms_overall, p
    assert c.estimate.rms_overall < 0.35 * c.baseline.rms_overall, c
    assert c.estimate.rms_overall < 0.5 * p.estimate.rms_overall, (c, p)


def test_the_correction_of_a_lumped_base_at_every_link(short_face, tmp_path):
    """``every_link`` (the default) fits the lumped observer's correction at every link of
    the full model: at the retained points the same estimate as the fit at the model's
    own points (least squares column by column on the same features: two methods), and
    between them better than that estimate carried on the steady slope
    (:func:`to_full_resolution`), against the truth. The file keeps where the base
    estimates, and the calibration refuses a model of another I0."""
    cfg, model, truth, data, layout, _ = short_face
    settings_, runs = _RUNS["short_face"]
    lumped = build_model(cfg, I0=2)
    every = _RUNS.get("lumped_cal") or fit_calibration(
        lumped, layout, runs=runs, settings=dataclasses.replace(settings_, base="kalman"))
    own = fit_calibration(lumped, layout, runs=runs, settings=dataclasses.replace(
        settings_, base="kalman", every_link=False))
    pts = np.asarray(lumped.table.contact_origin, dtype=int)
    assert np.array_equal(every.contact_point, np.arange(model.n))
    assert np.array_equal(every.base_points, pts) and own.base_points is None
    res, res_own = every.apply(lumped, data, layout), own.apply(lumped, data, layout)
    assert res.tension.shape == (data.time.size, model.n)
    assert res.attrs["calibration_base_I0"] == 2
    scale = float(np.abs(res_own.tension).max())
    np.testing.assert_allclose(res.tension[:, pts], res_own.tension, rtol=0,
                               atol=1e-9 * scale)
    np.testing.assert_allclose(res.tension_std[:, pts], res_own.tension_std, rtol=1e-9)
    ds = res.to_xarray()
    assert ds.attrs["I0"] == 1 and ds.sizes["contact_point"] == model.n
    carried = to_full_resolution(res_own.to_xarray(), model)
    between = [i for i in range(model.n) if i not in set(pts)]
    base = estimate_from_data(model, data, method="interpolate").to_xarray()
    c = compare_to_baseline(ds.sel(contact_point=between), base.sel(contact_point=between),
                            truth, window=(1.0, 1.6))
    k = compare_to_baseline(carried.sel(contact_point=between),
                            base.sel(contact_point=between), truth, window=(1.0, 1.6))
    assert c.estimate.rms_overall < 0.8 * k.estimate.rms_overall, (c, k)
    path = tmp_path / "every.nc"
    write_calibration(every, path)
    back = read_calibration(path)
    assert back.settings.every_link and np.array_equal(back.base_points, pts)
    np.testing.assert_array_equal(back.apply(lumped, data, layout).tension, res.tension)
    with pytest.raises(DataError, match="base estimates 42 contact points, the model has "
                                        "82"):
        every.check(model, layout)
    with pytest.raises(ConfigError, match="every_link"):
        CalibrationSettings(every_link="yes")


def test_a_diverged_virtual_run_is_refused_in_one_line():
    """A virtual run that blew up (the multibody plant at 1.35 x pretension reached 1e68 N)
    is refused, naming the run; a healthy one passes."""
    import xarray as xr

    from chaintension.errors import SimulationError
    from chaintension.observe.calibration_runs import DIVERGED, check_run

    cfg = load_preset("paper")
    ok = np.full((4, 3), 0.2 * cfg.chain.breaking_force)
    check_run("configured", xr.Dataset({"tension": (("time", "p"), ok)}), cfg, "multibody")
    for bad, match in [(ok * 0 + 1e68, r"tension 1e\+68 N, over 10 x the breaking force"),
                       (np.where(np.eye(4, 3) > 0, np.nan, ok), "3 tensions not a number"),
                       (ok * 0 + 1.01 * DIVERGED * cfg.chain.breaking_force, "over 10 x")]:
        with pytest.raises(SimulationError, match=match) as info:
            check_run("pretension x1.35", xr.Dataset({"tension": (("time", "p"), bad)}), cfg,
                      "multibody")
        assert "'pretension x1.35' on the multibody plant diverged" in str(info.value)
        assert "\n" not in str(info.value)
    with pytest.raises(SimulationError, match="calibration run 'pretension x1.25' on the "
                                              "multibody plant lost the chain's tension "
                                              r"\(largest 0 N, under 0.05 x its") as info:
        check_run("pretension x1.25", xr.Dataset({"tension": (("time", "p"), ok * 0)}), cfg,
                  "multibody")
    assert "\n" not in str(info.value)

