"""The sprockets' pocket phase from a record (observe.phase): the angle from the columns or
the integrated speed, gaps bridged, the phase referred to the torque ripple whatever the
encoder's zero, the features' closed forms; and the sensor table's optional angle columns
(io.sensors)."""

from __future__ import annotations

import numpy as np
import pytest

from chaintension.errors import DataError
from chaintension.io.sensors import SensorData, read_sensor_table, write_sensor_table
from chaintension.observe.phase import (
    PhaseSpec,
    phase_feature_names,
    phase_features,
    pocket_phase,
    sprocket_angle,
)

Z = (7, 9)


def _record(n=4000, dt=1e-3, offset=(0.0, 0.0), angle=False):
    t = np.arange(n) * dt
    w = np.column_stack([2.5 + 0.1 * np.sin(3 * t), 2.4 + 0.05 * np.cos(2 * t)])
    # the exact angle of that speed from 0
    theta = np.column_stack([2.5 * t + 0.1 * (1 - np.cos(3 * t)) / 3,
                             2.4 * t + 0.05 * np.sin(2 * t) / 2])
    # torque ripple tied to the pockets: peaks where z theta = 0.7 (mod 2 pi)
    torque = np.column_stack([3000 + 500 * np.cos(Z[0] * theta[:, 0] - 0.7),
                              2000 + 300 * np.cos(Z[1] * theta[:, 1] - 0.7)])
    ang = theta + np.asarray(offset) if angle else None
    return SensorData(time=t, points=np.array([0, 40]), tension=np.full((n, 2), 6e4),
                      speed=w, torque=torque, angle=ang), theta


def test_the_integrated_speed_is_the_angle_from_zero():
    data, theta = _record()
    np.testing.assert_allclose(sprocket_angle(data), theta, atol=1e-6)


def test_angle_columns_are_used_and_gaps_bridged_by_the_speed():
    data, theta = _record(angle=True, offset=(5.0, -2.0))
    a = data.angle.copy()
    a[100:300, 0] = np.nan  # a gap in the head encoder's angle
    a[:50, 1] = np.nan      # the tail's angle only from sample 50
    got = sprocket_angle(SensorData(data.time, data.points, data.tension, data.speed,
                                    data.torque, angle=a))
    np.testing.assert_allclose(got[:, 0], theta[:, 0] + 5.0, atol=1e-6)
    np.testing.assert_allclose(got[50:, 1], theta[50:, 1] - 2.0, atol=1e-6)
    np.testing.assert_allclose(got[:50, 1], theta[:50, 1], atol=1e-6)  # before: from 0


def test_a_missing_speed_is_held_at_the_last_one():
    data, theta = _record()
    w = data.speed.copy()
    w[1000:1010, 0] = np.nan
    got = sprocket_angle(SensorData(data.time, data.points, data.tension, w, data.torque))
    assert np.isfinite(got).all()
    np.testing.assert_allclose(got[-1, 0], theta[-1, 0], atol=2.6 * 11e-3)


@pytest.mark.parametrize("offset", [(0.0, 0.0), (1.234, -4.0), (100.0, 0.3)])
def test_the_phase_is_referred_to_the_torque_ripple_whatever_the_encoder_zero(offset):
    data, theta = _record(angle=True, offset=offset)
    psi = pocket_phase(data, Z)
    # the ripple peaks at z theta = 0.7: referred to it, psi = z theta - 0.7 (mod 2 pi)
    for j in range(2):
        d = np.angle(np.exp(1j * (psi[:, j] - (Z[j] * theta[:, j] - 0.7))))
        assert np.abs(d).max() < 0.02, (j, np.abs(d).max())


def test_phase_features_closed_form_and_names():
    data, theta = _record()
    spec = PhaseSpec(pockets=Z, harmonics=2, pretension=5e4, speed=2.5)
    dev = np.full((data.time.size, 2), 1e3)
    f = phase_features(data, spec, dev)
    names = phase_feature_names(2)
    assert f.shape == (data.time.size, 24) and len(names) == 24
    psi = pocket_phase(data, Z)
    np.testing.assert_allclose(f[:, names.index("phase_tail_sin2")], np.sin(2 * psi[:, 1]))
    np.testing.assert_allclose(f[:, names.index("phase_head_cos1*load")],
                               np.cos(psi[:, 0]) * 1e3 / 5e4)
    speed_term = data.speed.mean(axis=1) / 2.5 - 1
    np.testing.assert_allclose(f[:, names.index("phase_head_sin1*speed")],
                               np.sin(psi[:, 0]) * speed_term)


def test_a_wheel_at_rest_or_a_flat_torque_leaves_the_phase_unrotated():
    data, theta = _record()
    flat = SensorData(data.time, data.points, data.tension, data.speed,
                      np.full_like(data.torque, 3000.0))
    np.testing.assert_allclose(pocket_phase(flat, Z), np.asarray(Z) * theta, atol=1e-5)
    rest = SensorData(data.time, data.points, data.tension, np.zeros_like(data.speed),
                      data.torque)
    np.testing.assert_array_equal(pocket_phase(rest, Z), 0.0)


def test_sensor_table_angle_columns_round_trip_and_are_optional(tmp_path):
    data, theta = _record(n=50, angle=True)
    back = read_sensor_table(write_sensor_table(data, tmp_path / "a.csv"))
    np.testing.assert_array_equal(back.angle, data.angle)
    frame = data.to_frame().drop(columns=["angle_tail"])
    frame.to_csv(tmp_path / "b.csv", index=False)
    one = read_sensor_table(tmp_path / "b.csv")
    np.testing.assert_array_equal(one.angle[:, 0], data.angle[:, 0])
    assert np.isnan(one.angle[:, 1]).all()
    frame.drop(columns=["angle_head"]).to_csv(tmp_path / "c.csv", index=False)
    assert read_sensor_table(tmp_path / "c.csv").angle is None


def test_a_misspelt_angle_column_is_named(tmp_path):
    data, _ = _record(n=20, angle=True)
    data.to_frame().rename(columns={"angle_tail": "angel_tail"}).to_csv(tmp_path / "x.csv",
                                                                         index=False)
    with pytest.raises(DataError, match="did you mean 'angle_tail'"):
        read_sensor_table(tmp_path / "x.csv")


def _blocks(data, sizes):
    """``data`` cut into consecutive blocks of the given sizes (cycled)."""
    out, i, k = [], 0, 0
    while i < data.time.size:
        n = sizes[k % len(sizes)]
        out.append(data.rows(i, i + n))
        i, k = i + n, k + 1
    return out


@pytest.mark.parametrize("angle", [False, True])
def test_a_stream_s_phase_is_the_same_in_blocks_of_any_size(angle):
    from chaintension.observe.phase import StreamPhase

    data, _ = _record(angle=angle, offset=(0.3, -1.1))
    whole = StreamPhase(Z, 2.5, ramp_time=0.2, settle_samples=300).advance(data)
    for sizes in ([1, 7, 250], [999], [3]):
        s = StreamPhase(Z, 2.5, ramp_time=0.2, settle_samples=300)
        got = np.vstack([s.advance(b) for b in _blocks(data, sizes)])
        np.testing.assert_allclose(got, whole, rtol=0, atol=1e-9)


def test_a_stream_s_phase_is_unknown_until_settled_then_the_record_s():
    """Before the ramp's end and the settling samples: NaN; then within a small angle of
    the whole record's phase, and closer as the reference grows; the encoder's zero
    does not matter."""
    from chaintension.observe.phase import StreamPhase

    data, theta = _record(n=6000)
    psi = StreamPhase(Z, 2.5, ramp_time=0.5, settle_samples=400).advance(data)
    # 500 samples of ramp, then the 400th sample of the reference (index 899) is known
    assert np.isnan(psi[:899]).all()
    assert np.isfinite(psi[899:]).all()
    ref = pocket_phase(data, Z)
    err = np.abs(np.angle(np.exp(1j * (psi - ref))))
    assert err[900:1500].max() < 0.2 and err[-1000:].max() < 0.02
    # the ripple peaks at z theta = 0.7: the phase is 0 there, whatever the encoder
    np.testing.assert_allclose(np.angle(np.exp(1j * (psi[-1] - (np.asarray(Z) * theta[-1]
                                                                 - 0.7)))), 0, atol=0.02)
    shifted, _ = _record(n=6000, angle=True, offset=(1.0, 2.0))
    psi2 = StreamPhase(Z, 2.5, ramp_time=0.5, settle_samples=400).advance(shifted)
    np.testing.assert_allclose(np.angle(np.exp(1j * (psi2[-1000:] - psi[-1000:]))), 0,
                               atol=1e-6)


def test_a_stream_at_rest_has_no_phase():
    import dataclasses

    from chaintension.observe.phase import StreamPhase

    data, _ = _record(n=500)
    rest = dataclasses.replace(data, speed=np.zeros_like(data.speed))
    assert np.isnan(StreamPhase(Z, 2.5, settle_samples=10).advance(rest)).all()
    assert StreamPhase(Z, 2.5).advance(data.rows(0, 0)).shape == (0, 2)


def test_phase_features_of_an_unknown_phase_are_zero():
    data, _ = _record(n=20)
    spec = PhaseSpec(pockets=Z, harmonics=2, pretension=5e4, speed=2.5)
    psi = np.full((20, 2), np.nan)
    f = phase_features(data, spec, np.zeros((20, 2)), psi=psi)
    assert f.shape == (20, 24) and (f == 0).all()


def test_sensor_data_rows_are_views_of_every_column():
    data, _ = _record(n=50, angle=True)
    part = data.rows(10, 20)
    assert part.time.size == 10 and np.shares_memory(part.tension, data.tension)
    for name in ("time", "tension", "speed", "torque", "angle"):
        np.testing.assert_array_equal(getattr(part, name), getattr(data, name)[10:20])
    np.testing.assert_array_equal(data.rows(-5).time, data.time[-5:])
    assert _record(n=5)[0].rows(1, 3).angle is None
