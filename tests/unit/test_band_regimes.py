"""The regime band (observe/band_regimes.py, band_widening.py): closed forms, invariants,
error paths, and a short virtual run of the paper conveyor end to end."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import xarray as xr

import chaintension as ct
from chaintension.errors import ConfigError, DataError
from chaintension.observe.band_regimes import (
    REGIMES,
    TWO_SIGMA,
    BandSettings,
    band_factor,
    fit_regime_band,
    loop_smooth,
)
from chaintension.observe.band_widening import sensor_nis, trailing_mean, widening, windowed_nis
from chaintension.observe.breakaway import breakaway_angle, breakaway_mask
from chaintension.observe.pipeline import design_for_data


@pytest.mark.parametrize("k", [0.3, 1.0, 2.5])
def test_band_factor_of_a_gaussian_is_its_scale(k):
    """error ~ N(0, (k sigma)^2): half the 95.45 % quantile of |error| / sigma is k."""
    rng = np.random.default_rng(3)
    sigma = rng.uniform(100.0, 3000.0, size=(1, 4))
    err = k * sigma * rng.standard_normal((200_000, 4))
    np.testing.assert_allclose(band_factor(err, sigma), k, rtol=0.01)
    assert band_factor(err, sigma, axis=None) == pytest.approx(k, rel=0.01)


def test_band_factor_makes_the_band_hold_its_coverage():
    """Invariant: factor * sigma as a 2-sigma band holds the coverage asked for, whatever
    the errors' law."""
    rng = np.random.default_rng(4)
    err = rng.standard_t(3, size=(50_000, 3)) * [1.0, 5.0, 0.1]
    sigma = np.array([2.0, 1.0, 3.0])
    for c in (0.9, TWO_SIGMA, 0.99):
        f = band_factor(err, sigma, coverage=c)
        np.testing.assert_allclose((np.abs(err) <= 2 * f * sigma).mean(axis=0), c, atol=2e-3)


def test_band_factor_error_paths():
    with pytest.raises(DataError, match="no sample"):
        band_factor(np.zeros((0, 3)), 1.0)
    with pytest.raises(DataError, match="sigma must be finite and > 0"):
        band_factor(np.ones((5, 2)), np.array([1.0, 0.0]))
    with pytest.raises(DataError, match="errors must be finite"):
        band_factor(np.array([[np.nan]]), 1.0)


def test_loop_smooth_keeps_constants_and_does_not_cross_a_sprocket():
    strand = np.repeat(["carrying", "return"], 10)
    step = np.r_[np.full(10, 0.5), np.full(10, 1.0)]
    np.testing.assert_array_equal(loop_smooth(step, 5, strand), step)
    np.testing.assert_array_equal(loop_smooth(step, 1), step)
    rng = np.random.default_rng(5)
    x = rng.uniform(size=40)
    y = loop_smooth(x, 7)
    assert y.shape == x.shape and y.std() < x.std()
    np.testing.assert_allclose(y[3:-3], np.convolve(x, np.full(7, 1 / 7), mode="valid"))


def test_loop_smooth_error_paths():
    with pytest.raises(DataError, match="odd whole number"):
        loop_smooth(np.ones(5), 4)
    with pytest.raises(DataError, match="odd whole number"):
        loop_smooth(np.ones(5), True)
    with pytest.raises(DataError, match="strand labels"):
        loop_smooth(np.ones(5), 3, np.zeros(4))


def test_breakaway_mask_closed_form():
    """Constant acceleration a from rest: the angle turned is a t^2 / 2, so the break-away
    of angle A ends at sqrt(2 A / a); a record that starts moving has none until it stops."""
    t = np.arange(0.0, 3.0, 1e-3)
    a, angle = 2.0, 0.25
    speed = np.c_[a * t, a * t]
    brk = breakaway_mask(t, speed, angle=angle, rest_speed=1e-3)
    assert t[brk][-1] == pytest.approx(np.sqrt(2 * angle / a), abs=2e-3)
    assert brk[: brk.sum()].all()  # one block from the start
    moving = np.full((t.size, 2), 2.56)
    assert not breakaway_mask(t, moving, angle=angle, rest_speed=0.02).any()
    stop = moving.copy()
    stop[1000:1100] = 0.0  # a stop, then a start at full speed: 0.25 / 2.56 s of break-away
    brk = breakaway_mask(t, stop, angle=angle, rest_speed=0.02)
    assert not brk[:1000].any() and brk[1000:1100].all()
    assert t[brk][-1] - t[1099] == pytest.approx(angle / 2.56, abs=2e-3)
    with pytest.raises(DataError, match="speed has shape"):
        breakaway_mask(t, speed[:, :1], angle=angle, rest_speed=0.01)


def test_breakaway_angle_closed_form():
    t = np.arange(0.0, 2.0, 1e-3)
    speed = np.c_[t, t]
    vel = np.c_[np.minimum(t, 1.0), np.clip(t - 0.5, 0.0, None)]  # the slow link moves at 0.53 s
    when, angle = breakaway_angle(t, speed, vel, moving_speed=0.03)
    assert when == pytest.approx(0.53, abs=2e-3)
    assert angle == pytest.approx(when**2 / 2, rel=1e-2)
    with pytest.raises(DataError, match="ends in break-away"):
        breakaway_angle(t, speed, np.zeros_like(vel), moving_speed=0.03)


def test_trailing_mean_in_blocks_is_the_whole():
    rng = np.random.default_rng(6)
    nis = rng.chisquare(1, size=(50, 3))
    used = rng.uniform(size=(50, 3)) > 0.2
    nis = np.where(used, nis, 0.0)  # as nis_series gives it
    whole, _ = trailing_mean(nis, used, 10)
    k = 4
    np.testing.assert_allclose(whole[k], nis[:k + 1].sum(0) / used[:k + 1].sum(0))
    np.testing.assert_allclose(whole[-1], nis[-10:].sum(0) / used[-10:].sum(0))
    carry, parts = None, []
    for a, b in ((0, 3), (3, 20), (20, 50)):
        m, carry = trailing_mean(nis[a:b], used[a:b], 10, carry)
        parts.append(m)
    np.testing.assert_allclose(np.vstack(parts), whole)


def test_widening_closed_form():
    """NIS four times the virtual run's at one sensor: the band doubles there, falls
    linearly to 1 at its neighbours (round the loop), and never narrows."""
    at = np.array([0, 10, 20])
    w = widening(np.array([4.0, 0.5, 1.0]), np.ones(3), at, 30)
    assert w[0] == pytest.approx(2.0)
    np.testing.assert_allclose(w[:11], np.linspace(2.0, 1.0, 11))
    np.testing.assert_allclose(w[20:], np.r_[1.0, np.linspace(1.0, 2.0, 11)[1:-1]])
    assert (w >= 1).all() and w[10:21].max() == 1.0
    np.testing.assert_array_equal(widening(np.full(3, np.nan), np.ones(3), at, 30), 1.0)
    series = widening(np.array([[4.0, 0.5, 1.0], [1.0, 1.0, 9.0]]), np.ones(3), at, 30)
    np.testing.assert_allclose(series[0], w)
    assert series[1][20] == pytest.approx(3.0) and series[1][5] == 1.0


@pytest.mark.parametrize(("field", "value", "match"), [
    ("coverage", 0.4, "band coverage"), ("coverage", 1.0, "band coverage"),
    ("coverage", float("nan"), "band coverage"),
    ("smooth", 4, "band smooth"), ("smooth", 0, "band smooth"), ("smooth", 2.0, "band smooth"),
    ("steady_s", 0.0, "band steady_s"), ("steady_s", float("inf"), "band steady_s"),
    ("plant", "nope", "band plant"), ("seed", -1, "band seed"), ("seed", 1.5, "band seed"),
    ("moving", 0.0, "band moving"), ("rest", 0.0, "band rest"), ("rest", 1.0, "band rest"),
    ("truth_band", 0.0, "band truth_band"), ("truth_band", float("nan"), "band truth_band"),
    ("widen", 1, "band widen"), ("window_s", -0.1, "band window_s"),
])
def test_settings_error_paths(field, value, match):
    with pytest.raises(ConfigError, match=match):
        BandSettings(**{field: value})


@pytest.fixture(scope="module")
def paper_band():
    """A band fitted on a 1.3 s virtual run of the paper conveyor (8 sensors), and a
    record of that conveyor with other sensor noise, estimated by the same observer."""
    cfg = ct.load_preset("paper")
    model = ct.build_model(cfg)
    truth = ct.simulate(model, duration=1.2, plant="lumped").to_xarray()
    data = ct.synthesize(truth, ct.layout_from_config(cfg, q=8), rng=np.random.default_rng(7))
    design, _ = design_for_data(model, data, sensors=cfg.sensors)
    lines = []
    band = fit_regime_band(design, settings=BandSettings(steady_s=0.2), say=lines.append)
    return cfg, design, band, ct.estimate(design, data), truth, lines


def test_fit_on_the_paper_conveyor(paper_band, tmp_path):
    cfg, design, band, res, truth, lines = paper_band
    assert band.factor.shape == (len(REGIMES), design.system.model.n)
    assert np.isfinite(band.factor).all() and (band.factor > 0).all()
    assert 0 < band.breakaway_s < 1.2 and band.angle > 0
    assert band.samples.sum() == 1201 and band.samples.min() > 0
    assert any("virtual run" in s for s in lines) and any("break-away until" in s for s in lines)
    out = band.apply(res)
    brk = band.regime(res)
    assert brk[0] and not brk[-1]
    w = band.widening(res)
    assert w.shape == res.tension_std.shape and (w >= 1).all()
    np.testing.assert_allclose(out.tension_std[brk], res.tension_std[brk] * band.factor[0]
                               * w[brk])
    np.testing.assert_allclose(out.tension_std[~brk], res.tension_std[~brk] * band.factor[1]
                               * w[~brk])
    plain = dataclasses.replace(band, settings=BandSettings(widen=False))
    np.testing.assert_allclose(plain.apply(res).tension_std[~brk],
                               res.tension_std[~brk] * band.factor[1])
    np.testing.assert_array_equal(out.tension, res.tension)
    attrs = band.attrs()
    assert attrs["band_factor_running"].shape == (design.system.model.n,)
    assert attrs["band_samples_breakaway"] == band.samples[0]
    ds = out.to_xarray()
    ds.attrs.update(attrs)  # netCDF takes the factors as attributes
    ds.to_netcdf(tmp_path / "est.nc")
    back = xr.open_dataset(tmp_path / "est.nc")
    np.testing.assert_allclose(back.attrs["band_factor_breakaway"], band.factor[0])
    back.close()


def test_sensor_nis_of_the_fitted_conveyor(paper_band):
    """Invariant: on a record of the conveyor the band was fitted on (other noise), every
    sensor's running NIS is the virtual run's to 25 %, so the widening stays near 1."""
    cfg, design, band, res, truth, _ = paper_band
    brk = band.regime(res)
    nis = sensor_nis(res, ~brk)
    assert nis.shape == (8,) and np.isfinite(nis).all()
    np.testing.assert_allclose(nis, band.nis[1], rtol=0.25)
    w = band.widening(res)[~brk]
    assert w.mean() < 1.1 and np.median(w) < 1.05
    assert np.isnan(sensor_nis(res, np.zeros(res.time.size, bool))).all()
    win = windowed_nis(res, 1_000_001)  # trailing: the last sample's window is the record
    np.testing.assert_allclose(win[-1], sensor_nis(res, np.ones(res.time.size, bool)))
    first = np.ones(res.time.size, bool)
    first[1:] = False
    np.testing.assert_allclose(win[0], sensor_nis(res, first))


def test_the_calibrated_band_covers_the_record(paper_band):
    """On a record of the fitted conveyor (other noise) the calibrated band holds 90-99 %
    of the running errors at every contact point."""
    cfg, design, band, res, truth, _ = paper_band
    ds = band.apply(res).to_xarray()
    win = (band.breakaway_s + 0.05, 1.2)
    cover = ct.rms_error(ds, truth, window=win).coverage_points
    assert cover.min() >= 0.9 and cover.max() <= 0.99 + 1e-9


def _rows(res, a, b):
    return dataclasses.replace(res, time=res.time[a:b], tension=res.tension[a:b],
                               tension_std=res.tension_std[a:b], residual=res.residual[a:b],
                               measured=res.measured[a:b], speed=res.speed[a:b],
                               pretension=res.pretension[a:b], resistance=res.resistance[a:b])


def test_block_by_block_is_the_whole_record(paper_band, tmp_path):
    """Cross-check: the band applied to consecutive blocks (a stream, a long record's
    estimate_to_file) gives the whole record's numbers; the file gets the attributes."""
    from chaintension.observe.streaming import estimate_to_file

    cfg, design, band, res, truth, _ = paper_band
    whole = band.apply(res)
    stream = band.stream()
    cuts = [0, 7, 40, 333, 900, res.time.size]  # blocks shorter than the 100-sample window too
    parts = [stream.apply(_rows(res, a, b)) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
    np.testing.assert_allclose(np.vstack([p[0].tension_std for p in parts]),
                               whole.tension_std, rtol=1e-12)
    np.testing.assert_array_equal(np.concatenate([p[1] for p in parts]), band.regime(res))
    data = ct.synthesize(truth, ct.layout_from_config(cfg, q=8), rng=np.random.default_rng(7))
    path = tmp_path / "blocks.nc"
    estimate_to_file(design, data, path, block=250, band=band)
    with xr.open_dataset(path) as ds:
        np.testing.assert_allclose(ds["tension_std"].values, whole.tension_std, rtol=1e-9)
        np.testing.assert_array_equal(ds["band_regime"].values.astype(bool), band.regime(res))
        np.testing.assert_allclose(ds.attrs["band_factor_running"], band.factor[1])


def test_apply_refuses_another_observer(paper_band):
    cfg, design, band, res, truth, _ = paper_band
    other = dataclasses.replace(band, contact_point=band.contact_point[:-1])
    with pytest.raises(DataError, match="fitted at 145 contact points"):
        other.apply(res)


def test_fit_needs_a_configuration(paper_band):
    cfg, design, band, res, truth, _ = paper_band
    bare = ct.ChainModel(table=design.system.model.table, drive=design.system.model.drive)
    sysm = dataclasses.replace(design.system, model=bare)
    with pytest.raises(DataError, match="configuration"):
        fit_regime_band(dataclasses.replace(design, system=sysm))


def test_cli_calibrate_band(tmp_path, capsys, monkeypatch):
    """``estimate --calibrate-band``: the file's band_* attributes give the factors and the
    band is the steady one times them; without the flag the estimate is as before."""
    from chaintension.cli import main
    from chaintension.observe import band_regimes

    fit = band_regimes.fit_regime_band  # a shorter virtual run (1.2 s, not 3 s), for time
    monkeypatch.setattr(band_regimes, "fit_regime_band", lambda design, say=None: fit(
        design, settings=BandSettings(steady_s=0.2), say=say))

    truth, data = tmp_path / "truth.nc", tmp_path / "s.csv"
    assert main(["simulate", "--preset", "paper", "--duration", "1.2", "--plant", "lumped",
                 "--out", str(truth), "--quiet"]) == 0
    assert main(["sensors", str(truth), "--q", "8", "--out", str(data)]) == 0
    plain, cal = tmp_path / "plain.nc", tmp_path / "cal.nc"
    assert main(["estimate", "--data", str(data), "--preset", "paper", "--out", str(plain),
                 "--quiet"]) == 0
    capsys.readouterr()
    assert main(["estimate", "--data", str(data), "--preset", "paper", "--out", str(cal),
                 "--quiet", "--calibrate-band"]) == 0
    out, err = capsys.readouterr()
    assert "band calibration: a 1.2 s virtual run" in err and "band calibrated" in out
    with xr.open_dataset(plain) as p, xr.open_dataset(cal) as c:
        assert not any(k.startswith("band_") for k in p.attrs)
        assert "band_regime" not in p
        f = np.stack([c.attrs["band_factor_breakaway"], c.attrs["band_factor_running"]])
        assert f.shape == (2, 146) and c.attrs["band_breakaway_angle_rad"] > 0
        regime = c["band_regime"].values.astype(bool)
        assert regime[0] and not regime[-1]
        np.testing.assert_allclose(c["tension"].values, p["tension"].values, rtol=1e-12)
        ratio = c["tension_std"].values / p["tension_std"].values
        base = np.where(regime[:, None], f[0], f[1])
        assert (ratio >= base * (1 - 1e-12)).all()  # the factor, times a widening >= 1
        assert np.median(ratio / base) < 1.05
        # the record's largest widening, one per regime, is what the band was widened by
        peak = np.atleast_1d(c.attrs["band_record_widening_max"])
        assert peak.shape == (2,) and (peak >= 1).all()
        wide = ratio / base
        np.testing.assert_allclose(peak, [wide[regime].max(), wide[~regime].max()],
                                   rtol=1e-9)
    assert f"widen it up to {peak[0]:.3g}x in the break-away and {peak[1]:.3g}x running" in out


def test_cli_calibrate_band_refuses_a_baseline(tmp_path, capsys):
    from chaintension.cli import main

    rc = main(["estimate", "--data", str(tmp_path / "none.csv"), "--preset", "paper",
               "--out", str(tmp_path / "e.nc"), "--observer", "interpolate",
               "--calibrate-band"])
    out, err = capsys.readouterr()
    assert rc == 2 and "--calibrate-band calibrates an observer's band" in err
