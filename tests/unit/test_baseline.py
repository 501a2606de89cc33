"""The model-free interpolation baseline (observe.baseline) and how estimates are judged
beside it (study.evaluate): closed forms, a calibration check of its 1 sigma, error paths."""

from __future__ import annotations

import numpy as np
import pytest

from chaintension.cli import main
from chaintension.errors import DataError
from chaintension.io.sensors import SensorData, SensorLayout, layout_from_config, synthesize
from chaintension.model.chain import ChainModel, build_model
from chaintension.observe import ESTIMATORS, BaselineResult, estimate_from_data
from chaintension.observe.baseline import interpolate_estimate, loop_interpolation
from chaintension.simulation.run import simulate
from chaintension.study.evaluate import (
    STEADY_WINDOW,
    compare_to_baseline,
    rms_error,
    run_windows,
)


def _record(model, points, tension, dt=1e-3):
    """A record of ``tension`` with the steady drives (so that it fits the conveyor)."""
    n_t = tension.shape[0]
    ss = model.steady_state()
    return SensorData(time=np.arange(n_t) * dt, points=np.asarray(points), tension=tension,
                      speed=np.tile(np.asarray(ss.sprocket_speed, float), (n_t, 1)),
                      torque=np.tile(np.asarray(ss.torque, float), (n_t, 1)))


def _layout(points, noise=0.01):
    return SensorLayout(points=tuple(points), rate=1000.0, tension_noise=noise)


def _periodic_interp(x, xs, ys, length):
    """Straight lines between (xs, ys) around a loop of ``length``, by np.interp on the
    loop unrolled once each way (an independent way of computing the same thing)."""
    order = np.argsort(xs)
    xs, ys = xs[order], ys[order]
    xx = np.concatenate([xs - length, xs, xs + length])
    yy = np.concatenate([ys, ys, ys])
    return np.interp(x, xx, yy)


def test_loop_interpolation_weights_closed_form():
    w, behind, ahead, f = loop_interpolation(np.array([0.0, 1.0, 2.5, 9.0]),
                                             np.array([8.0, 2.0]), 10.0)
    dense = w.toarray()
    # 0.0 lies 2 m after the sensor at 8 m in a 4 m gap (wraps): weights 1/2, 1/2
    np.testing.assert_allclose(dense[0], [0.5, 0.5])
    np.testing.assert_allclose(dense[1], [0.25, 0.75])  # 3 m of 4 after 8 m
    np.testing.assert_allclose(dense[2], [1 / 12, 11 / 12])  # 0.5 m of 6 after 2 m
    np.testing.assert_allclose(dense[3], [0.75, 0.25])
    np.testing.assert_allclose(dense.sum(axis=1), 1.0)
    np.testing.assert_allclose(f, [0.5, 0.75, 1 / 12, 0.25])
    assert list(behind) == [0, 0, 1, 0] and list(ahead) == [1, 1, 0, 1]


def test_a_profile_linear_between_sensors_is_reproduced_exactly(full):
    """Truth = steady profile + any deviation that is straight between sensors (kinks at
    the sensors only, around the loop): the baseline returns it at every contact point."""
    rng = np.random.default_rng(3)
    pts = np.array([5, 30, 60, 80, 100, 140])
    t = full.table
    ss = full.steady_state().tension
    dev = rng.normal(0, 2e3, size=(7, pts.size))
    truth = np.stack([ss + _periodic_interp(t.contact_position, t.contact_position[pts], d,
                                            t.loop_length) for d in dev])
    res = interpolate_estimate(full, _record(full, pts, truth[:, pts]), _layout(pts))
    np.testing.assert_allclose(res.tension, truth, rtol=0, atol=1e-6)


def test_at_the_sensors_it_returns_the_reading_and_its_noise(cfg, full):
    pts = layout_from_config(cfg, q=8).points
    rng = np.random.default_rng(0)
    y = full.steady_state().tension[list(pts)] * (1 + 0.05 * rng.standard_normal((50, 8)))
    res = estimate_from_data(full, _record(full, pts, y), method="interpolate")
    assert isinstance(res, BaselineResult)
    np.testing.assert_array_equal(res.tension[:, list(pts)], y)
    sig = cfg.sensors.tension_noise * full.steady_state().tension[list(pts)]
    np.testing.assert_allclose(res.tension_std[:, list(pts)], np.broadcast_to(sig, (50, 8)))
    ds = res.to_xarray()
    assert ds.attrs["observer"] == "interpolate" and ds["tension"].shape == (50, full.n)
    assert list(ds["sensor_point"].values[:8]) == list(pts)


def test_one_sigma_is_calibrated_on_a_random_walk_between_sensors(full):
    """The band's model: a deviation that is a random walk along the loop. Then about 95 %
    of the errors lie within 2 sigma, at the gaps' middles as well as overall."""
    rng = np.random.default_rng(7)
    n_t = 4000
    steps = rng.normal(0, 300.0, size=(n_t, full.n))
    walk = np.cumsum(steps, axis=1)
    walk -= np.linspace(0, 1, full.n)[None, :] * walk[:, -1:]  # close the loop
    truth = full.steady_state().tension + walk
    pts = np.arange(0, full.n, 18)
    y = truth[:, pts] * (1 + 0.001 * rng.standard_normal((n_t, pts.size)))
    res = interpolate_estimate(full, _record(full, pts, y), _layout(pts, noise=0.001))
    inside = np.abs(res.tension - truth) <= 2 * res.tension_std
    assert 0.93 < inside.mean() < 0.97
    mid = pts[:-1] + 9
    assert np.all((inside[:, mid].mean(axis=0) > 0.92) & (inside[:, mid].mean(axis=0) < 0.98))
    # widest in the middle of a gap, the sensor's noise at the sensor
    assert np.all(res.tension_std[0, mid] > 5 * res.tension_std[0, pts[:-1]])


def test_a_missing_reading_is_interpolated_over(full):
    pts = np.array([0, 36, 73, 109])
    rng = np.random.default_rng(1)
    y = full.steady_state().tension[pts] + rng.normal(0, 1e3, size=(20, 4))
    y_gap = y.copy()
    y_gap[5:9, 1] = np.nan
    with_gap = interpolate_estimate(full, _record(full, pts, y_gap), _layout(pts))
    keep = [0, 2, 3]
    without = interpolate_estimate(full, _record(full, pts[keep], y[:, keep]),
                                   _layout(pts[keep]))
    np.testing.assert_allclose(with_gap.tension[5:9], without.tension[5:9])
    assert not with_gap.measured[5, 1] and with_gap.measured[4, 1]
    assert np.isfinite(with_gap.tension_std).all()


def test_lumped_model_estimates_at_its_points_with_sensors_anywhere(cfg, full):
    red = build_model(cfg, I0=4)
    pts = np.array([3, 41, 77, 120])  # not all retained points
    ss = full.steady_state().tension
    res = interpolate_estimate(red, _record(red, pts, np.tile(ss[pts], (3, 1))), _layout(pts))
    assert res.tension.shape == (3, red.n)
    # readings on the full steady profile: the lumped profile up to its own discretisation
    ss_red = red.steady_state().tension
    assert np.max(np.abs(res.tension[0] - ss_red)) < 0.02 * ss_red.mean()


def test_error_paths(cfg, full):
    red = build_model(cfg, I0=4)
    bare = ChainModel(table=red.table, drive=red.drive, config=None)
    pts = np.array([0, 36])
    with pytest.raises(DataError, match="needs the model's configuration"):
        interpolate_estimate(bare, _record(bare, pts, np.ones((2, 2))), _layout(pts))
    with pytest.raises(DataError, match="at least one tension sensor"):
        interpolate_estimate(full, _record(full, np.array([], int), np.ones((2, 0))),
                             _layout(()))
    with pytest.raises(DataError, match="contact point 400 is outside the loop"):
        interpolate_estimate(full, _record(full, np.array([400]), np.ones((2, 1))),
                             _layout([400]))
    assert "interpolate" in ESTIMATORS and "kalman" in ESTIMATORS


@pytest.fixture(scope="module")
def judged(cfg, full):
    truth = simulate(full, duration=1.3, plant="lumped", solver="bdf").to_xarray()
    data = synthesize(truth, layout_from_config(cfg, q=8), rng=np.random.default_rng(0))
    return truth, data


@pytest.fixture(scope="module")
def observed(full, judged):
    """The baseline and the default observer on ``judged``'s record (designed once)."""
    _, data = judged
    return (estimate_from_data(full, data, method="interpolate").to_xarray(),
            estimate_from_data(full, data).to_xarray())


def test_compare_to_baseline_skill_and_wins(full, judged, observed):
    truth, _ = judged
    base, obs = observed
    same = compare_to_baseline(base, base, truth, window=(1.0, 1.3))
    assert same.skill == 0.0 and same.baseline_wins.size == 0
    c = compare_to_baseline(obs, base, truth, window=(1.0, 1.3))
    e, b = rms_error(obs, truth, window=(1.0, 1.3)), rms_error(base, truth, window=(1.0, 1.3))
    assert c.skill == pytest.approx(1 - e.rms_overall / b.rms_overall)
    assert set(c.baseline_wins) == set(np.flatnonzero(b.rms < e.rms))
    # the model's own truth: the observer knows more than interpolation
    assert c.skill > 0.3
    # coverage per contact point: equal weights, so its mean is the overall coverage
    assert e.coverage_points.shape == (full.n,)
    assert e.coverage_points.mean() == pytest.approx(e.coverage_2sigma)
    d = e.as_dict()
    assert d["coverage_2sigma_min"] == e.coverage_points.min()
    assert e.coverage_points[d["coverage_2sigma_min_point"]] == e.coverage_points.min()
    with pytest.raises(DataError, match="estimate both at full link resolution"):
        compare_to_baseline(obs, base.isel(contact_point=slice(0, 10)), truth,
                            window=(1.0, 1.3))


def test_run_windows_from_the_configuration(judged):
    truth, _ = judged
    assert run_windows(truth) == {"start-up": (0.0, 1.0), "steady": (1.0, 1.3)}
    bare = truth.copy()
    bare.attrs = {}
    assert run_windows(bare) == {"steady": (STEADY_WINDOW[0], 1.3)}


def test_cli_estimate_interpolate_and_evaluate_with_the_baseline(tmp_path, capsys, full,
                                                                 judged):
    truth, data = judged
    tpath, dpath = tmp_path / "truth.nc", tmp_path / "s.csv"
    truth.to_netcdf(tpath)
    data.to_frame().to_csv(dpath, index=False)
    base, est = tmp_path / "base.nc", tmp_path / "est.nc"
    assert main(["estimate", "--preset", "paper", "--data", str(dpath), "--out", str(base),
                 "--observer", "interpolate"]) == 0
    assert main(["estimate", "--preset", "paper", "--data", str(dpath), "--out", str(est),
                 "--quiet"]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(est), "--truth", str(tpath), "--data", str(dpath)]) == 0
    out = capsys.readouterr().out
    assert "start-up: window 0-1 s" in out and "steady: window 1-1.3 s" in out
    assert out.count("skill 1 - RMS/RMS_baseline") == 2
    assert main(["evaluate", str(est), "--truth", str(tpath), "--baseline", str(base),
                 "--window", "1,1.3"]) == 0
    out2 = capsys.readouterr().out
    assert out2.count("skill") == 1 and out2.splitlines()[-1] == out.splitlines()[-1]
    assert "judged against the truth low-pass filtered at 20 Hz" in out
    assert "above 20 Hz the truth peaks at" in out
    import json

    assert main(["evaluate", str(est), "--truth", str(tpath), "--window", "1,1.3",
                 "--truth-band", "0", "--json"]) == 0
    raw = json.loads(capsys.readouterr().out)
    assert raw["truth_band_Hz"] is None and "above_band_peak_N" not in raw
    assert main(["evaluate", str(est), "--truth", str(tpath), "--window", "1,1.3",
                 "--json"]) == 0
    banded = json.loads(capsys.readouterr().out)
    assert banded["truth_band_Hz"] == 20.0 and banded["above_band_peak_N"] >= 0
    assert main(["evaluate", str(est), "--truth", str(tpath), "--truth-band", "-3"]) == 2
    assert "expected a finite number >= 0" in capsys.readouterr().err
    rc = main(["estimate", "--preset", "paper", "--data", str(dpath), "--out", str(base),
               "--observer", "interpolate", "--tune-noise"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "has no process noise" in err


def test_plot_window_and_baseline(tmp_path, capsys, judged, observed):
    pytest.importorskip("matplotlib")
    from chaintension.plot import steady_window

    truth, _ = judged
    assert steady_window(truth) == (1.0, 1.3)
    tpath, est, base = tmp_path / "truth.nc", tmp_path / "est.nc", tmp_path / "base.nc"
    truth.to_netcdf(tpath)
    observed[1].to_netcdf(est)
    observed[0].to_netcdf(base)
    out = tmp_path / "fig.png"
    assert main(["plot", str(est), "--truth", str(tpath), "--baseline", str(base),
                 "--window", "1,1.3", "--out", str(out)]) == 0
    assert out.stat().st_size > 10_000
    capsys.readouterr()
    assert main(["plot", str(est), "--window", "1,1.3", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "give --truth RUN.nc" in err


def test_structured_noise_on_the_lumped_truth_and_its_errors(cfg, full, judged, observed):
    """Regression on the observer's own model family: the per-strand uniform noise
    (opt-in, for the multibody prototype) costs accuracy on the lumped truth but keeps
    it well under 1 % and ahead of the baseline; the default is unchanged."""
    from chaintension.errors import ModelError
    from chaintension.observe import ObserverNoise, design_observer

    truth, data = judged
    base, obs = observed
    win = (1.0, 1.3)
    default = compare_to_baseline(obs, base, truth, window=win)
    noise = ObserverNoise(pretension=2e4, strand=1e5)
    structured = compare_to_baseline(estimate_from_data(full, data, noise=noise).to_xarray(),
                                     base, truth, window=win)
    assert default.estimate.rms_relative < 0.007 and default.skill > 0.2
    assert structured.estimate.rms_relative < 0.009 and structured.skill > 0.05
    assert structured.estimate.coverage_2sigma > 0.95
    with pytest.raises(ModelError, match="ObserverNoise.strand"):
        ObserverNoise(strand=-1.0)
    with pytest.raises(ModelError, match="per-strand uniform noise is for nodal observers"):
        design_observer(full, layout_from_config(cfg, q=8), noise=noise, modes=20)


def test_cli_baseline_refuses_a_record_beyond_memory(tmp_path, capsys, monkeypatch, judged):
    from chaintension.observe import streaming

    _, data = judged
    dpath = tmp_path / "s.csv"
    data.to_frame().to_csv(dpath, index=False)
    monkeypatch.setattr(streaming, "STREAM_ABOVE_BYTES", 1000)
    rc = main(["estimate", "--preset", "paper", "--data", str(dpath), "--out",
               str(tmp_path / "b.nc"), "--observer", "interpolate"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "give it a shorter stretch" in err
    assert not (tmp_path / "b.nc").exists()
