"""The estimator's bad-data contract: missing samples, malformed sensor tables, faulty sensors.

- An empty or NaN cell is a missing sample of that channel: the estimate stays finite, the
  sample is not used, and the accuracy barely changes; with missing samples ``kalman``
  becomes ``kalman-tv`` and a channel's uncertainty grows while it is silent.
- A malformed table (time not increasing or duplicated, unknown or out-of-loop columns,
  required columns missing, non-numeric cells, unknown format, missing file) is a
  :class:`DataError` naming the row or column; the command line turns it into exit code 2
  and one line on stderr.
- A stuck or saturated sensor is flagged (that channel only, after the fault starts) and no
  longer used, and a healthy run flags nothing.

The observer is the paper's conveyor lumped to ``I0 = 4`` (38 elements) for speed; the
truth is the full 146-element nonlinear plant, 2 s of start-up.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from chaintension.cli import main
from chaintension.errors import DataError
from chaintension.io.sensors import (
    SensorData,
    SensorLayout,
    equal_interval_points,
    read_sensor_table,
    synthesize,
    write_sensor_table,
)
from chaintension.model.chain import build_model
from chaintension.observe import design_observer
from chaintension.observe.estimator import Estimator, FaultSettings, estimate
from chaintension.observe.pipeline import estimate_from_data
from chaintension.simulation.run import simulate

N_CONTACTS = 146
#: 2 % of the mean tension (the pretension, 50 kN): the accuracy asked of the estimate.
TOLERANCE_FRACTION = 0.02


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def model(cfg):
    return build_model(cfg, I0=4)


@pytest.fixture(scope="module")
def layout(model):
    pts = model.table.contact_origin[equal_interval_points(model.n, 8)]
    return SensorLayout(points=tuple(int(p) for p in pts), rate=1000.0, tension_noise=0.01,
                        speed_noise=0.001)


@pytest.fixture(scope="module")
def run(cfg):
    """The truth: the full model, nonlinear plant, 2 s."""
    res = simulate(build_model(cfg), duration=2.0, plant="lumped", solver="bdf")
    assert res.to_xarray().sizes["contact_point"] == N_CONTACTS
    return res


@pytest.fixture(scope="module")
def truth_ds(run):
    return run.to_xarray()


@pytest.fixture(scope="module")
def truth(truth_ds, model):
    """True tension at the observer's contact points, (T, 38)."""
    return truth_ds["tension"].values[:, model.table.contact_origin]


@pytest.fixture(scope="module")
def data(truth_ds, layout):
    return synthesize(truth_ds, layout, rng=np.random.default_rng(0))


@pytest.fixture(scope="module")
def kalman(model, layout):
    return design_observer(model, layout)


@pytest.fixture(scope="module")
def kalman_tv(model, layout):
    return design_observer(model, layout, method="kalman-tv")


@pytest.fixture(scope="module")
def complete(kalman, data):
    return estimate(kalman, data)


@pytest.fixture(scope="module")
def mean_tension(truth):
    return float(truth.mean())


# --------------------------------------------------------------------------- helpers
def copy_data(d: SensorData) -> SensorData:
    return SensorData(time=d.time.copy(), points=d.points.copy(), tension=d.tension.copy(),
                      speed=d.speed.copy(), torque=d.torque.copy())


def rms(res, truth: np.ndarray, t_from: float = 1.0, t_to: float = np.inf) -> float:
    sel = (res.time >= t_from) & (res.time <= t_to)
    assert sel.sum() > 100
    return float(np.sqrt(np.mean((res.tension[sel] - truth[sel]) ** 2)))


def assert_finite(res) -> None:
    assert np.isfinite(res.tension).all()
    assert np.isfinite(res.tension_std).all()
    assert (res.tension_std > 0).all()
    assert np.isfinite(res.residual).all()
    assert np.isfinite(res.speed).all()


def sensor_index(layout: SensorLayout, model, j: int) -> int:
    """Index, among the observer's contact points, of the ``j``-th tension sensor."""
    return int(np.flatnonzero(model.table.contact_origin == layout.points[j])[0])


def frame_of(d: SensorData, rows: int = 20) -> pd.DataFrame:
    return d.to_frame().iloc[:rows].copy()


def write_csv(frame: pd.DataFrame, path: Path) -> Path:
    frame.to_csv(path, index=False, float_format="%.10g")
    return path


def assert_one_line_error(rc: int, out: str, err: str, *fragments: str) -> None:
    assert rc == 2, (rc, out, err)
    assert "Traceback" not in err
    assert err.startswith("chaintension: error: "), err
    assert err.endswith("\n") and err.count("\n") == 1, err
    for fragment in fragments:
        assert fragment in err, (fragment, err)


# --------------------------------------------------------------------------- 1: empty cells
def test_empty_cells_are_missing_samples(tmp_path, cfg, model, data, truth, complete):
    rng = np.random.default_rng(11)
    holey = copy_data(data)
    t_gone = rng.random(holey.tension.shape) < 0.05
    s_gone = rng.random(holey.speed.shape) < 0.05
    t_gone[5, 0] = s_gone[5, 1] = True  # at least one of each, at a known place
    holey.tension[t_gone] = np.nan
    holey.speed[s_gone] = np.nan
    path = write_sensor_table(holey, tmp_path / "holey.csv")

    # written as empty cells, not as "nan"
    lines = path.read_text().splitlines()
    assert "nan" not in path.read_text().lower()
    row5 = lines[1 + 5].split(",")
    header = lines[0].split(",")
    assert row5[header.index(f"tension_{data.points[0]}")] == ""
    assert row5[header.index("speed_tail")] == ""

    back = read_sensor_table(path, n_contacts=N_CONTACTS)
    gone = np.hstack([t_gone, s_gone])
    np.testing.assert_array_equal(np.isnan(back.measurements), gone)
    assert back.n_missing == gone.sum()
    assert not np.isnan(back.torque).any()

    res = estimate_from_data(model, back, sensors=cfg.sensors)
    assert res.design.name == "kalman"  # missing cells keep the steady filter
    assert_finite(res)
    np.testing.assert_array_equal(res.measured, ~gone)
    assert (res.residual[gone] == 0).all()
    assert not res.sensor_fault.any()
    assert rms(res, truth) < 1.5 * rms(complete, truth)


# --------------------------------------------------------------------------- 2: 20 % dropped
def test_random_dropouts_keep_the_steady_filter_and_agree_with_kalman_tv(
        cfg, model, data, truth, mean_tension, kalman_tv):
    rng = np.random.default_rng(5)
    holey = copy_data(data)
    holey.tension[rng.random(holey.tension.shape) < 0.2] = np.nan
    holey.speed[rng.random(holey.speed.shape) < 0.2] = np.nan
    frac = holey.n_missing / holey.measurements.size
    assert 0.18 < frac < 0.22

    res = estimate_from_data(model, holey, sensors=cfg.sensors)
    assert res.design.name == "kalman" and not res.design.time_varying
    assert_finite(res)
    assert not res.sensor_fault.any()
    np.testing.assert_array_equal(res.measured, ~np.isnan(holey.measurements))
    assert rms(res, truth, 1.0, 2.0) < TOLERANCE_FRACTION * mean_tension
    exact = estimate(kalman_tv, holey)
    assert rms(res, truth, 1.0, 2.0) < 1.03 * rms(exact, truth, 1.0, 2.0)
    # the frozen prior misses the covariance growth over runs of lost samples: 1 sigma is
    # low by a median 4 %, 16 % at the 5th percentile (measured), never high; the
    # coverage of the band is the same
    late = res.time >= 1.0
    ratio = res.tension_std[late] / exact.tension_std[late]
    assert np.median(ratio) > 0.93 and np.percentile(ratio, 5) > 0.8 and ratio.max() < 1.01
    err = np.abs(res.tension[late] - truth[late])
    err_tv = np.abs(exact.tension[late] - truth[late])
    assert abs(np.mean(err <= res.tension_std[late])
               - np.mean(err_tv <= exact.tension_std[late])) < 0.005


def test_one_missing_sample_gives_the_exact_update(data, kalman, kalman_tv):
    """From the steady prior (where kalman-tv sits on a complete record), the update with
    one channel missing is the time-varying filter's, 1 sigma included."""
    holey = copy_data(data)
    k0 = 1200
    holey.tension[k0, 3] = np.nan
    steady, exact = estimate(kalman, holey), estimate(kalman_tv, holey)
    for k in (k0 - 1, k0):
        np.testing.assert_allclose(steady.tension_std[k], exact.tension_std[k], rtol=1e-6)
        np.testing.assert_allclose(steady.tension[k], exact.tension[k], rtol=0, atol=1e-3)
    assert steady.tension_std[k0].max() > steady.tension_std[k0 - 1].max()


def test_a_dead_sensor_switches_to_the_design_without_it(model, layout, data, kalman,
                                                        kalman_tv, truth, mean_tension):
    """A channel silent from 0.5 s: 0.1 s later the filter uses the steady design of the
    other sensors, whose 1 sigma is where the time-varying filter converges to."""
    holey = copy_data(data)
    j = 3
    holey.tension[500:, j] = np.nan
    est = Estimator(kalman)
    for k in range(holey.time.size):
        est.step(holey.time[k], holey.measurements[k], holey.torque[k])
    assert est.regimes.redesigns == 1
    steady, exact = estimate(kalman, holey), estimate(kalman_tv, holey)
    np.testing.assert_allclose(steady.tension_std[-1], exact.tension_std[-1], rtol=0.01)
    near = np.argmin(np.abs(model.table.contact_origin - layout.points[j]))
    assert steady.tension_std[-1, near] > 1.05 * steady.tension_std[400, near]
    assert rms(steady, truth, 1.0, 2.0) < TOLERANCE_FRACTION * mean_tension


def test_no_tension_sensor_left_falls_back_and_stays_finite(data, kalman):
    """Without any tension sensor the model is not detectable: no design without them
    exists, and the filter keeps the complete design's subset update."""
    holey = copy_data(data)
    holey.tension[800:, :] = np.nan
    res = estimate(kalman, holey)
    assert_finite(res)
    assert not res.measured[900:, :-2].any()


def test_absent_rows_are_missing_samples_too(cfg, model, data, truth, mean_tension):
    keep = ~((data.time > 1.0) & (data.time < 1.2))
    gappy = SensorData(time=data.time[keep], points=data.points, tension=data.tension[keep],
                       speed=data.speed[keep], torque=data.torque[keep])
    assert gappy.n_missing == 0
    res = estimate_from_data(model, gappy, sensors=cfg.sensors)
    assert res.design.name == "kalman-tv"
    assert_finite(res)
    np.testing.assert_array_equal(res.time, gappy.time)
    assert rms(res, truth[keep], 1.0, 2.0) < TOLERANCE_FRACTION * mean_tension


# --------------------------------------------------------------------------- 3: silent channel
def test_silent_channel_uncertainty_grows(model, layout, data, kalman_tv, truth,
                                          mean_tension):
    j = 3
    holey = copy_data(data)
    gap = (holey.time >= 0.8) & (holey.time < 1.6)
    holey.tension[gap, j] = np.nan

    res = estimate(kalman_tv, holey)
    assert_finite(res)
    assert not res.measured[gap, j].any()
    assert res.measured[~gap, j].all()
    std = res.tension_std[:, sensor_index(layout, model, j)]
    before = std[(res.time >= 0.6) & (res.time < 0.8)]
    during = std[(res.time >= 0.85) & (res.time < 1.6)]
    after = std[res.time >= 1.8]
    assert during.min() > 1.5 * before.max()
    # the growth is at the silent sensor, not everywhere
    other = res.tension_std[:, sensor_index(layout, model, 0)]
    assert other[(res.time >= 0.85) & (res.time < 1.6)].max() < 1.1 * other[
        (res.time >= 0.6) & (res.time < 0.8)].max()
    # and it shrinks back once the sensor reports again
    assert after.max() < 1.1 * before.max()
    assert rms(res, truth, 1.0, 2.0) < TOLERANCE_FRACTION * mean_tension


# --------------------------------------------------------------------------- 4: time column
@pytest.mark.parametrize("kind", ["not increasing", "duplicated"])
def test_bad_timestamps_name_the_data_row(tmp_path, data, kind):
    frame = frame_of(data)
    # data rows are numbered from 1 below the header; break data row 7
    frame.loc[6, "time"] = frame.loc[5, "time"] - (0.0005 if kind == "not increasing" else 0)
    path = write_csv(frame, tmp_path / "t.csv")
    with pytest.raises(DataError, match=rf"data row 7: time .* is {kind}") as exc:
        read_sensor_table(path)
    assert "data row 6:" not in str(exc.value)
    assert "previous row" in str(exc.value)


def test_missing_time_and_off_grid_name_the_data_row(tmp_path, data):
    frame = frame_of(data)
    frame["time"] = frame["time"].astype(object)
    frame.loc[3, "time"] = ""
    with pytest.raises(DataError, match=r"data row 4: time is missing"):
        read_sensor_table(write_csv(frame, tmp_path / "a.csv"))
    frame = frame_of(data)
    frame.loc[9:, "time"] += 0.0004
    with pytest.raises(DataError, match=r"data row 10: .*off the regular grid"):
        read_sensor_table(write_csv(frame, tmp_path / "b.csv"))


# --------------------------------------------------------------------------- 5: columns, files
def test_contact_point_outside_the_loop(tmp_path, data):
    frame = frame_of(data).rename(columns={f"tension_{data.points[-1]}": "tension_500"})
    path = write_csv(frame, tmp_path / "s.csv")
    with pytest.raises(DataError, match=r"'tension_500'.*outside the loop \(0\.\.145\)"):
        read_sensor_table(path, n_contacts=N_CONTACTS)
    # without the loop size the column is a sensor at point 500
    assert 500 in read_sensor_table(path).points


@pytest.mark.parametrize(("old", "new", "hint"), [
    ("tension_0", "tension_x", "did you mean 'tension_"),
    ("speed_head", "speeed_head", "did you mean 'speed_head'?"),
    ("torque_tail", "ambient_temperature", None),
])
def test_unknown_column(tmp_path, data, old, new, hint):
    frame = frame_of(data).rename(columns={old: new})
    with pytest.raises(DataError, match=rf"unknown column '{new}'") as exc:
        read_sensor_table(write_csv(frame, tmp_path / "s.csv"), n_contacts=N_CONTACTS)
    if hint is None:
        assert "did you mean" not in str(exc.value)
    else:
        assert hint in str(exc.value)


def test_no_tension_column(tmp_path, data):
    frame = frame_of(data)
    frame = frame.drop(columns=[c for c in frame.columns if c.startswith("tension_")])
    with pytest.raises(DataError, match=r"no tension column"):
        read_sensor_table(write_csv(frame, tmp_path / "s.csv"))


@pytest.mark.parametrize("column", ["time", "speed_head", "torque_tail"])
def test_missing_required_column(tmp_path, data, column):
    frame = frame_of(data).drop(columns=[column])
    with pytest.raises(DataError, match=rf"column '{column}' is missing"):
        read_sensor_table(write_csv(frame, tmp_path / "s.csv"))


def test_torque_column_without_any_value(tmp_path, data):
    frame = frame_of(data)
    frame["torque_head"] = np.nan
    with pytest.raises(DataError, match=r"torque column has no value"):
        read_sensor_table(write_csv(frame, tmp_path / "s.csv"))


def test_non_numeric_cell_names_column_and_row(tmp_path, data):
    frame = frame_of(data)
    col = f"tension_{data.points[2]}"
    frame[col] = frame[col].astype(object)
    frame.loc[11, col] = "12.3kN"
    with pytest.raises(DataError, match=rf"column '{col}', data row 12: '12.3kN' is not a number"):
        read_sensor_table(write_csv(frame, tmp_path / "s.csv"))


def test_infinite_cell_names_column_and_row(tmp_path, data):
    frame = frame_of(data)
    frame.loc[4, "speed_tail"] = np.inf
    with pytest.raises(DataError, match=r"column 'speed_tail', data row 5: infinite"):
        read_sensor_table(write_csv(frame, tmp_path / "s.csv"))


def test_unknown_extension_and_missing_file(tmp_path, data):
    txt = tmp_path / "s.txt"
    write_csv(frame_of(data), txt)
    with pytest.raises(DataError, match=r"unknown sensor file format '\.txt'"):
        read_sensor_table(txt)
    with pytest.raises(DataError, match=r"unknown sensor file format"):
        write_sensor_table(data, tmp_path / "s.xlsx")
    with pytest.raises(DataError, match=r"sensor file not found: .*nothere\.csv"):
        read_sensor_table(tmp_path / "nothere.csv")
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(DataError, match=r"cannot read sensor file"):
        read_sensor_table(empty)


@pytest.mark.parametrize("exc", [KeyError("numpy_type"), TypeError("data type 'flout64' not "
                                                                "understood"),
                                 IndexError("list index out of range")])
def test_a_corrupt_parquet_fails_in_one_line_whatever_pandas_raises(tmp_path, data, exc,
                                                                  monkeypatch):
    """pandas rebuilds the frame from JSON metadata in the file; bytes flipped there raised
    ``KeyError``/``TypeError`` past the reader (found by the corrupt-file property test: 10
    of 3,000 random flips). Each is a one-line DataError naming the file."""
    path = write_sensor_table(data, tmp_path / "s.parquet")

    def broken(*args, **kwargs):
        raise exc

    monkeypatch.setattr(pd, "read_parquet", broken)
    with pytest.raises(DataError, match=r"cannot read sensor file .*s\.parquet.*not a "
                                        r"readable Parquet table") as info:
        read_sensor_table(path)
    assert "\n" not in str(info.value) and type(exc).__name__ in str(info.value)


def test_parquet_round_trip_equals_csv_round_trip(tmp_path, data):
    holey = copy_data(data)
    holey.tension[::7, 1] = np.nan
    holey.speed[3::11, 0] = np.nan
    pq = read_sensor_table(write_sensor_table(holey, tmp_path / "s.parquet"),
                           n_contacts=N_CONTACTS)
    csv = read_sensor_table(write_sensor_table(holey, tmp_path / "s.csv"),
                            n_contacts=N_CONTACTS)
    for name in ("time", "points", "tension", "speed", "torque"):
        a, b, c = getattr(pq, name), getattr(csv, name), getattr(holey, name)
        assert a.shape == b.shape == c.shape, name
        np.testing.assert_array_equal(a, c, err_msg=name)  # parquet is exact
        np.testing.assert_allclose(b, a, rtol=1e-9, atol=0, err_msg=name)  # CSV: 10 digits
        np.testing.assert_array_equal(np.isnan(np.asarray(b, float)),
                                      np.isnan(np.asarray(a, float)), err_msg=name)
    assert pq.n_missing == csv.n_missing == holey.n_missing > 0


# --------------------------------------------------------------------------- 6: faults
def test_healthy_runs_raise_no_false_alarm(truth_ds, layout, kalman, kalman_tv, complete):
    assert not complete.sensor_fault.any()
    assert (complete.fault_time == -1).all()
    assert complete.measured.all()
    for seed in (1, 2, 3):
        res = estimate(kalman, synthesize(truth_ds, layout, rng=np.random.default_rng(seed)))
        assert not res.sensor_fault.any(), (seed, res.fault_time)
    res = estimate(kalman_tv, synthesize(truth_ds, layout, rng=np.random.default_rng(4)))
    assert not res.sensor_fault.any(), res.fault_time


def _assert_flagged_only(res, j: int, t_fault: float, truth, mean_tension) -> None:
    expected = np.zeros(res.sensor_fault.size, dtype=bool)
    expected[j] = True
    np.testing.assert_array_equal(res.sensor_fault, expected)
    assert t_fault < res.fault_time[j] < t_fault + 0.2
    assert (res.fault_time[~expected] == -1).all()
    # the flag is raised by the sample at fault_time; from the next one on it is not used
    after = res.time > res.fault_time[j]
    assert not res.measured[after, j].any()
    assert res.measured[after][:, ~expected].all()
    assert_finite(res)
    assert rms(res, truth, res.fault_time[j]) < TOLERANCE_FRACTION * mean_tension


def test_stuck_sensor_is_flagged(data, kalman, truth, mean_tension):
    j = 4  # contact point 73: its tension still drifts by ~1.5 kN after 1 s
    bad = copy_data(data)
    k0 = int(np.searchsorted(bad.time, 1.0))
    bad.tension[k0:, j] = bad.tension[k0, j]
    res = estimate(kalman, bad)
    assert res.measured[:k0, j].all()
    _assert_flagged_only(res, j, bad.time[k0], truth, mean_tension)
    # from the flag on, the filter runs the steady design without the flagged sensor
    est = Estimator(kalman)
    for k in range(bad.time.size):
        est.step(bad.time[k], bad.measurements[k], bad.torque[k])
    assert est.flagged[j] and est.regimes.redesigns == 1


def test_stuck_sensor_is_flagged_through_dropouts(data, kalman_tv, truth, mean_tension):
    j = 4
    bad = copy_data(data)
    k0 = int(np.searchsorted(bad.time, 1.0))
    bad.tension[k0:, j] = bad.tension[k0, j]
    rng = np.random.default_rng(3)
    bad.tension[rng.random(bad.tension.shape) < 0.2] = np.nan
    bad.tension[k0, j] = bad.tension[k0 - 1, j] = data.tension[k0, j]
    res = estimate(kalman_tv, bad)
    expected = np.zeros(res.sensor_fault.size, dtype=bool)
    expected[j] = True
    np.testing.assert_array_equal(res.sensor_fault, expected)
    assert bad.time[k0] < res.fault_time[j] < bad.time[k0] + 0.2
    assert rms(res, truth, res.fault_time[j]) < TOLERANCE_FRACTION * mean_tension


def test_saturated_sensor_is_flagged(cfg, layout, data, kalman, truth, mean_tension):
    j = 7  # contact point 129, carrying strand near the head: rises from 50 kN to 55 kN
    point = layout.points[j]
    ceiling = 0.97 * float(build_model(cfg).steady_state().tension[point])
    assert ceiling > data.tension[0, j]  # not saturated at the start
    bad = copy_data(data)
    bad.tension[:, j] = np.minimum(bad.tension[:, j], ceiling)
    k0 = int(np.flatnonzero(bad.tension[:, j] == ceiling)[0])
    assert 0 < bad.time[k0] < 1.0
    res = estimate(kalman, bad)
    _assert_flagged_only(res, j, bad.time[k0], truth, mean_tension)


def test_fault_monitor_can_be_disabled(data, kalman):
    bad = copy_data(data)
    bad.tension[1000:, 4] = bad.tension[1000, 4]
    res = estimate(kalman, bad, faults=FaultSettings(enabled=False))
    assert not res.sensor_fault.any()
    assert res.measured.all()



@pytest.mark.parametrize(("bias", "observer"), [(3e3, "kalman"), (1e4, "kalman"),
                                                (3e3, "kalman_tv")])
def test_bias_fault_is_flagged_and_isolated(request, data, truth, mean_tension, bias,
                                            observer):
    """A sensor that jumps by 6 % (3 kN) or 20 % of the tension at 1.6 s, past the
    baseline period, is flagged within 0.2 s; its neighbours, whose residuals it pulls up
    too, are not."""
    j = 2
    bad = copy_data(data)
    k0 = int(np.searchsorted(bad.time, 1.6))
    bad.tension[k0:, j] += bias
    if observer == "kalman_tv":
        bad.tension[np.random.default_rng(5).random(bad.tension.shape) < 0.1] = np.nan
    res = estimate(request.getfixturevalue(observer), bad)
    expected = np.zeros(res.sensor_fault.size, dtype=bool)
    expected[j] = True
    np.testing.assert_array_equal(res.sensor_fault, expected)
    assert bad.time[k0] < res.fault_time[j] < bad.time[k0] + 0.2
    assert rms(res, truth, res.fault_time[j] + 0.1) < TOLERANCE_FRACTION * mean_tension


def test_small_healthy_change_is_no_fault(data, kalman):
    """A 0.5 kN (1 %, the noise level) step is within what the monitor lets pass."""
    bad = copy_data(data)
    bad.tension[int(np.searchsorted(bad.time, 1.6)):, 2] += 500.0
    assert not estimate(kalman, bad).sensor_fault.any()


@pytest.fixture(scope="module")
def prototype_truth(cfg):
    return simulate(build_model(cfg), duration=2.5, plant="prototype").to_xarray()


@pytest.mark.parametrize("i0", [4, 8])
@pytest.mark.parametrize("method", ["lumped", "modal"])
def test_prototype_truth_raises_no_false_alarm(cfg, prototype_truth, i0, method):
    """The prototype's chordal ripple, which no observer model has, raises the residuals
    next to the sprockets far above the filter's prediction; an absolute residual test
    dropped those healthy sensors at I0 >= 4. Each channel is judged against itself."""
    from chaintension.io.sensors import equal_interval_layout

    full = build_model(cfg)
    red = full.lumped(i0)
    layout = equal_interval_layout(red, 8, cfg.sensors)
    design = (design_observer(red, layout) if method == "lumped"
              else design_observer(full, layout, modes=red.n - 1))
    res = estimate(design, synthesize(prototype_truth, layout,
                                      rng=np.random.default_rng(0)))
    assert not res.sensor_fault.any(), res.fault_time


@pytest.mark.parametrize(("field", "value"), [
    ("window_s", 0.0), ("threshold", -1.0), ("warmup_s", float("nan")),
    ("baseline_s", "1"), ("flat_samples", 1), ("flat_samples", 2.5)])
def test_fault_settings_are_validated(field, value):
    with pytest.raises(DataError, match=f"FaultSettings.{field}"):
        FaultSettings(**{field: value})


# --------------------------------------------------------------------------- 7: CLI
def test_cli_sensors_then_estimate(tmp_path, capsys, run):
    nc = run.write(tmp_path / "run.nc")
    sensors = tmp_path / "s.csv"
    out = tmp_path / "e.nc"
    assert main(["sensors", str(nc), "--out", str(sensors), "--q", "8", "--seed", "1"]) == 0
    assert sensors.exists()
    table = read_sensor_table(sensors, n_contacts=N_CONTACTS)
    np.testing.assert_array_equal(table.points, equal_interval_points(N_CONTACTS, 8))
    assert main(["estimate", "--preset", "paper", "--data", str(sensors), "--out",
                 str(out)]) == 0
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    with xr.open_dataset(out) as ds:
        assert ds["tension"].dims == ("time", "contact_point")
        assert ds["tension_std"].dims == ("time", "contact_point")
        assert ds["residual"].dims == ("time", "sensor")
        assert ds["sensor_fault"].dims == ("sensor",)
        assert ds.sizes["contact_point"] == N_CONTACTS
        assert ds.sizes["sensor"] == 10
        for name in ("tension", "tension_std", "residual", "sensor_fault", "measured",
                     "fault_time", "speed"):
            assert not ds[name].isnull().any(), name
        assert int(ds["sensor_fault"].sum()) == 0
        truth = run.to_xarray()["tension"].values
        late = ds["time"].values >= 1.0
        err = ds["tension"].values[late] - truth[late]
        assert np.sqrt(np.mean(err**2)) < TOLERANCE_FRACTION * 50e3


def test_cli_bad_data_file_is_one_line(tmp_path, capsys, data):
    bad = frame_of(data, rows=50)
    bad.loc[20, "time"] = bad.loc[19, "time"]
    path = write_csv(bad, tmp_path / "bad.csv")
    rc = main(["estimate", "--preset", "paper", "--data", str(path), "--out",
               str(tmp_path / "e.nc"), "--quiet"])
    out, err = capsys.readouterr()
    assert_one_line_error(rc, out, err, "data row 21", "duplicated")
    assert not (tmp_path / "e.nc").exists()

    rc = main(["estimate", "--preset", "paper", "--data", str(tmp_path / "none.csv"),
               "--out", str(tmp_path / "e.nc"), "--quiet"])
    out, err = capsys.readouterr()
    assert_one_line_error(rc, out, err, "sensor file not found")


def test_cli_sensor_column_outside_the_loop(tmp_path, capsys, data):
    frame = frame_of(data).rename(columns={f"tension_{data.points[-1]}": "tension_500"})
    path = write_csv(frame, tmp_path / "s.csv")
    rc = main(["estimate", "--preset", "paper", "--data", str(path), "--out",
               str(tmp_path / "e.nc"), "--quiet"])
    out, err = capsys.readouterr()
    assert_one_line_error(rc, out, err, "'tension_500'", "outside the loop")


# --------------------------------------------------------------------------- 8: step
def test_step_validates_its_input(kalman, data):
    est = Estimator(kalman)
    y, u = data.measurements, data.torque
    with pytest.raises(DataError, match=r"y has shape \(9,\), expected \(10,\)"):
        est.step(0.0, y[0, :-1], u[0])
    with pytest.raises(DataError, match=r"y has shape \(1, 10\)"):
        est.step(0.0, y[:1], u[0])
    with pytest.raises(DataError, match=r"u has shape \(3,\), expected \(2,\)"):
        est.step(0.0, y[0], np.zeros(3))
    with pytest.raises(DataError, match=r"time nan s is not finite"):
        est.step(float("nan"), y[0], u[0])
    with pytest.raises(DataError, match=r"tension_.* = inf is infinite"):
        est.step(0.0, np.where(np.arange(10) == 2, np.inf, y[0]), u[0])
    with pytest.raises(DataError, match=r"torque_tail = -inf is infinite"):
        est.step(0.0, y[0], np.array([u[0, 0], -np.inf]))
    est.step(data.time[0], y[0], u[0])
    est.step(data.time[1], y[1], u[1])
    with pytest.raises(DataError, match=r"time 0\.001 s is not after the previous sample"):
        est.step(data.time[1], y[2], u[2])
    with pytest.raises(DataError, match=r"is not after the previous sample"):
        est.step(data.time[0], y[2], u[2])
    with pytest.raises(DataError, match=r"is not after the previous sample"):
        est.step(data.time[1] + 0.4 * kalman.system.dt, y[2], u[2])
    # the rejected samples changed nothing: the stream goes on as if they never came
    got = [est.step(data.time[k], y[k], u[k]).tension for k in range(2, 200)]
    ref = Estimator(kalman)
    want = [ref.step(data.time[k], y[k], u[k]).tension for k in range(200)][2:]
    np.testing.assert_array_equal(np.array(got), np.array(want))


def test_step_matches_batch_with_missing_samples(kalman_tv, data):
    holey = copy_data(data)
    holey.tension[::3, 1] = np.nan
    holey.speed[::5, 0] = np.nan
    holey.torque[10:20, 0] = np.nan  # inputs: held at the last value
    n = 300
    short = SensorData(time=holey.time[:n], points=holey.points, tension=holey.tension[:n],
                       speed=holey.speed[:n], torque=holey.torque[:n])
    batch = estimate(kalman_tv, short)
    est = Estimator(kalman_tv)
    for k in range(n):
        s = est.step(short.time[k], short.measurements[k], short.torque[k])
        np.testing.assert_array_equal(s.tension, batch.tension[k])
        np.testing.assert_array_equal(s.measured, batch.measured[k])
    assert_finite(batch)
    # a NaN torque is the previous torque held
    held = short.torque.copy()
    held[10:20, 0] = held[9, 0]
    explicit = estimate(kalman_tv, SensorData(time=short.time, points=short.points,
                                              tension=short.tension, speed=short.speed,
                                              torque=held))
    np.testing.assert_array_equal(explicit.tension, batch.tension)


def test_pattern_caches_stay_bounded(data, kalman, monkeypatch):
    """Random dropouts over 10 channels make hundreds of patterns; a long record must not
    keep a gain and a 1-sigma for each: the least recently used are dropped (and the
    numbers do not change)."""
    import chaintension.observe.availability as av

    holey = copy_data(data)
    rng = np.random.default_rng(9)
    holey.tension[rng.random(holey.tension.shape) < 0.3] = np.nan
    holey.speed[rng.random(holey.speed.shape) < 0.3] = np.nan
    free = estimate(kalman, holey)
    monkeypatch.setattr(av, "PATTERNS_KEPT", 16)
    monkeypatch.setattr(av.BoundedCache.__init__, "__defaults__", (16,))
    est = Estimator(kalman)
    stds = [est.step(holey.time[k], holey.measurements[k], holey.torque[k]).tension_std
            for k in range(holey.time.size)]
    full = est.regimes.full
    assert len(full.cache) <= 16 and len(full._std) <= 16
    np.testing.assert_allclose(np.array(stds), free.tension_std, rtol=1e-12)
