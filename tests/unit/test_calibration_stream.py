"""The calibrated estimator over a stream (observe.calibration_stream): block by block it is
the batch (Calibration.apply) wherever the batch reads nothing of the record's future
(without the pocket phase: the same tension at every sample, the last block's band, the
sensor check's flag at the same sample), blocks of any size give the same numbers, and
its errors are the batch's."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from chaintension.config import load_preset
from chaintension.errors import DataError
from chaintension.model.chain import build_model
from chaintension.observe import CalibrationSettings, fit_calibration
from chaintension.observe.calibration_stream import CalibratedStream
from chaintension.observe.pipeline import record_layout


def _with(cfg, section, **kw):
    return cfg.replace(**{section: dataclasses.replace(getattr(cfg, section), **kw)})


def _blocks(data, sizes):
    """``data`` cut into consecutive blocks of the given sizes (cycled)."""
    out, i, k = [], 0, 0
    while i < data.time.size:
        n = sizes[k % len(sizes)]
        out.append(data.rows(i, i + n))
        i, k = i + n, k + 1
    return out


def _stream(cal, model, layout, data, sizes):
    s = CalibratedStream(cal, model, layout)
    outs = [s.step(b) for b in _blocks(data, sizes)]
    return (np.vstack([o.tension for o in outs]), np.vstack([o.tension_std for o in outs]),
            outs[-1], s)


@pytest.fixture(scope="module")
def short(short_face_runs):
    """The short conveyor of test_calibration (``conftest.short_face_runs``)."""
    cfg, model, _, data, layout, st, runs = short_face_runs
    return cfg, model, data, layout, st, runs


@pytest.mark.slow
@pytest.mark.parametrize("base", ["interpolate", "kalman"])
def test_without_the_phase_the_stream_is_the_batch(short, base):
    cfg, model, data, layout, st, runs = short
    cal = fit_calibration(model, layout, runs=runs, settings=dataclasses.replace(st, base=base))
    batch = cal.apply(model, data, layout)
    ten, std, last, _ = _stream(cal, model, layout, data, [20])
    np.testing.assert_allclose(ten, batch.tension, rtol=0, atol=1e-6)
    # the band of the last block is read at the whole record's operating point
    np.testing.assert_allclose(std[-1], batch.tension_std[-1], rtol=1e-9)
    assert last.attrs["calibration_operating_step"] == batch.attrs["calibration_operating_step"]
    np.testing.assert_allclose(last.attrs["calibration_check_ratio"],
                               batch.attrs["calibration_check_ratio"], rtol=1e-9)
    assert last.attrs["calibration_flagged"] == batch.attrs["calibration_flagged"] == "none"
    assert last.name == "calibrated"
    assert last.tension.shape == ((data.time.size - 1) % 20 + 1, model.table.n)


@pytest.mark.slow
def test_the_stream_flags_a_biased_sensor_at_the_batch_s_sample(short):
    cfg, model, data, layout, st, runs = short
    cal = fit_calibration(model, layout, runs=runs, settings=st)
    tension = data.tension.copy()
    tension[data.time >= 1.05, 1] += 2e3
    bad = dataclasses.replace(data, tension=tension)
    batch = cal.apply(model, bad, layout)
    assert batch.sensor_fault[1] and batch.sensor_fault.sum() == 1
    for sizes in ([20], [333, 1]):
        ten, _, last, s = _stream(cal, model, layout, bad, sizes)
        np.testing.assert_array_equal(last.fault, batch.fault)
        np.testing.assert_array_equal(last.fault_at, batch.fault_at)
        assert s.flagged[1] and s.fault_time[1] == batch.fault_time[1]
        # from the flag on the biased readings are not used, as in the batch
        np.testing.assert_allclose(ten, batch.tension, rtol=0, atol=1e-6)


@pytest.mark.slow
def test_with_the_phase_blocks_of_any_size_give_the_same_numbers(short):
    """With the pocket phase (known 1.2 s into the 1.6 s record: two pocket periods after
    the wheels pass half their speed), and the base's band while it is not known."""
    cfg, model, data, layout, st, runs = short
    cal = fit_calibration(model, layout, runs=runs,
                          settings=dataclasses.replace(st, phase_harmonics=1))
    ten, std, last, _ = _stream(cal, model, layout, data, [data.time.size])
    for sizes in ([20], [1, 37, 250]):
        t2, s2, l2, _ = _stream(cal, model, layout, data, sizes)
        np.testing.assert_allclose(t2, ten, rtol=0, atol=1e-6)
        # the band is read at the operating point and the check's ratio so far, at each
        # block's end: the last block's is the whole stream's
        np.testing.assert_allclose(s2[-1], std[-1], rtol=1e-9)
        assert l2.attrs["calibration_operating_step"] == last.attrs["calibration_operating_step"]
    # before the wheels reach half their speed there is no reference: the base's band
    batch = cal.apply(model, data, layout)
    slow = (data.speed.min(axis=1) < 0.5 * cfg.drive.speed) & (data.time > 0.05)
    assert slow.sum() > 100
    assert np.all(std[slow].mean(axis=1) > 1.5 * batch.tension_std[slow].mean(axis=1))


@pytest.mark.slow
def test_stream_errors(short):
    cfg, model, data, layout, st, runs = short
    cal = fit_calibration(model, layout, runs=runs, settings=st)
    s = CalibratedStream(cal, model, layout)
    with pytest.raises(ValueError, match="empty block"):
        s.step(data.rows(0, 0))
    with pytest.raises(DataError, match="a block measures contact points"):
        s.step(dataclasses.replace(data.rows(0, 10), points=data.points + 1))
    other = record_layout(model, dataclasses.replace(data, points=data.points + 1))
    with pytest.raises(DataError, match="fitted for sensors at"):
        CalibratedStream(cal, model, other)


def test_gap_spread_over_blocks_is_the_record_s():
    """The interpolation band's spreads carried over blocks (GapSpread) against the
    whole record's (two methods; NaN gaps included)."""
    from chaintension.observe.baseline import GapSpread, _gap_variance, _spread

    rng = np.random.default_rng(3)
    dev = rng.normal(0, [100.0, 300.0, 50.0, 800.0], (997, 4)).cumsum(axis=0) / 30
    dev[rng.random(dev.shape) < 0.05] = np.nan
    sig = np.array([10.0, 20.0, 5.0, 40.0])
    a, b = np.array([0, 1, 2, 3, 2]), np.array([1, 2, 3, 0, 2])
    g = GapSpread(4)
    for i in range(0, 997, 100):
        g.update(dev[i:i + 100])
    np.testing.assert_allclose(g.gap_variance(sig, a, b), _gap_variance(dev, sig, a, b),
                               rtol=1e-9)
    np.testing.assert_allclose(g.spread(sig), _spread(dev, sig), rtol=1e-12)
    assert GapSpread(4).spread(sig) == 40.0  # nothing seen: the largest noise


@pytest.mark.parametrize("harmonics,start", [(0, 0), (2, 0), (2, 137)])
def test_held_out_residuals_in_one_pass_are_the_loop_over_sensors(harmonics, start):
    """sensor_residuals (one feature matrix, the held-out column's changes added) against
    the features of each sensor held out in turn (held_out_sensor, what the fit uses):
    random maps, missing readings, the pocket phase, a stream's start row."""
    from chaintension.io.sensors import SensorData
    from chaintension.observe.calibration_check import sensor_residuals
    from chaintension.observe.calibration_features import (
        held_out_sensor,
        phase_spec,
        sensor_positions,
        sensor_profile,
    )

    cfg = load_preset("paper")
    model = build_model(cfg)
    points = np.array([0, 18, 36, 54, 73, 91, 109, 127])
    q, n = points.size, 600
    rng = np.random.default_rng(11)
    t = np.arange(n) * 1e-3
    profile = sensor_profile(model, points)
    tension = profile + rng.normal(0, 800, (n, q)).cumsum(axis=0) / 20
    tension[rng.random((n, q)) < 0.03] = np.nan
    w = np.column_stack([np.full(n, 2.5), np.full(n, 2.4)]) + rng.normal(0, 0.01, (n, 2))
    torque = 3000 + 300 * np.cos(7 * np.cumsum(w, axis=0) * 1e-3) + rng.normal(0, 10, (n, 2))
    data = SensorData(time=t, points=points, tension=tension, speed=w, torque=torque)
    phase = phase_spec(model, CalibrationSettings(phase_harmonics=harmonics)) \
        if harmonics else None
    f = 8 * q + 5 + 12 * harmonics
    cw = rng.normal(0, 0.05, (f, q))
    got = sensor_residuals(model, data, points, cw, phase, start=start)
    pos, loop = sensor_positions(model, points)
    want = np.empty((n - start, q))
    for i in range(q):
        pred, phi = held_out_sensor(data, profile, pos, loop, i, phase, start=start)
        want[:, i] = data.tension[start:, i] - pred - phi @ cw[:, i]
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-6)
    assert np.isnan(got).any()  # a missing reading has no residual
