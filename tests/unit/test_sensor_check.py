"""The calibrated estimator's sensor check (observe.sensor_check): the moving mean's closed
form, the one-biased-sensor test's isolation against its neighbours, and the rule's edges;
on a calibration, a 2 kN bias found within 0.5 s and none on the healthy record are in
tests/unit/test_calibration.py (they need its virtual runs)."""

from __future__ import annotations

import numpy as np
import pytest

from chaintension.observe.sensor_check import flag_sensors, moving_mean, moving_mean_rms


def test_moving_mean_closed_form_and_gaps():
    e = np.arange(10.0)
    np.testing.assert_allclose(moving_mean(e, 3), [0, 0.5, 1, 2, 3, 4, 5, 6, 7, 8])
    g = e.copy()
    g[4] = np.nan
    m = moving_mean(g, 3)
    assert m[4] == 2.5 and m[5] == 4.0 and m[6] == 5.5  # NaN skipped, not zero
    two = moving_mean(np.column_stack([e, 2 * e]), 3)
    np.testing.assert_allclose(two[:, 1], 2 * two[:, 0])
    assert np.isnan(moving_mean(np.full(4, np.nan), 2)).all()
    np.testing.assert_allclose(moving_mean_rms([np.ones(5), -np.ones(5)], 2), 1.0)


def _residuals(n=2000, q=6, seed=0):
    return np.random.default_rng(seed).normal(0.0, 1.0, (n, q))


def _ring(q, w=0.5):
    """Each sensor predicted from its two neighbours, half each."""
    s = np.eye(q)
    for i in range(q):
        s[i, (i - 1) % q] = s[i, (i + 1) % q] = -w
    return s


def test_no_flag_on_noise_and_the_biased_sensor_not_its_neighbours():
    z = _residuals()
    sigma = np.ones(6)
    assert (flag_sensors(z, sigma, _ring(6)) == -1).all()
    s = _ring(6)
    biased = z + np.where(np.arange(2000)[:, None] >= 1000, 8.0 * s[:, 2], 0.0)
    flag = flag_sensors(biased, sigma, s)
    assert flag[2] == 1000 and (np.delete(flag, 2) == -1).all()
    # judged alone (no sensitivity) a neighbour whose residual moved as far would be taken
    moved = z.copy()
    moved[1000:, 1] += 9.0
    moved[1000:, 2] += 8.0
    alone = flag_sensors(moved, sigma)
    assert alone[1] == 1000


def test_two_faults_far_apart_are_both_flagged_and_a_scaled_sigma_is_the_same_test():
    z = _residuals(q=8)
    s = _ring(8)
    step = np.arange(2000)[:, None]
    biased = (z + np.where(step >= 500, 10.0 * s[:, 1], 0.0)
              + np.where(step >= 1500, -10.0 * s[:, 5], 0.0))
    flag = flag_sensors(biased, np.ones(8), s)
    assert flag[1] == 500 and flag[5] == 1500
    assert (np.delete(flag, [1, 5]) == -1).all()
    sigma = np.linspace(100.0, 800.0, 8)  # in newtons: the same test in each sensor's scale
    scaled = flag_sensors(biased * sigma, sigma, s)
    np.testing.assert_array_equal(scaled, flag)


def test_missing_residuals_are_not_judged():
    z = _residuals(q=3)
    z[100:, 0] = np.nan  # a sensor silent from sample 100 ...
    assert (flag_sensors(z, np.ones(3)) == -1).all()
    z[150, 0] = 50.0  # ... but for one wild residual, which alone is judged
    assert flag_sensors(z, np.ones(3))[0] == 150


def test_judged_only_where_the_chain_runs_after_the_ramp():
    from chaintension.config import load_preset
    from chaintension.io.sensors import SensorData
    from chaintension.observe.sensor_check import judged_samples

    cfg = load_preset("paper")  # ramp 1 s, nominal 2.56 rad/s
    t = np.arange(3000) * 1e-3
    w = np.where(t < 2.0, 2.56, 1.0)  # slows below half the nominal speed at 2 s
    data = SensorData(time=t, points=np.array([0]), tension=np.zeros((3000, 1)),
                      speed=np.column_stack([w, w]), torque=np.zeros((3000, 2)))
    ok = judged_samples(data, cfg, 100)
    assert not ok[t < 1.0].any() and ok[(t >= 1.0) & (t < 2.0)].all() and not ok[t >= 2.0].any()
    free = judged_samples(data, None, 100)
    assert not free[:100].any() and free[100:].all()


def test_window_samples_and_the_judged_moving_mean_rms():
    from chaintension.observe.sensor_check import window_samples

    assert window_samples(0.3, 1000.0) == 300 and window_samples(0.1, 1.0) == 1
    runs = [np.r_[np.full(4, 10.0), np.ones(4)], np.r_[np.full(4, 10.0), -np.ones(4)]]
    judged = [np.arange(8) >= 5] * 2  # the start-up's 10 N left out
    np.testing.assert_allclose(moving_mean_rms(runs, 1, judged), 1.0)
    np.testing.assert_allclose(moving_mean_rms(runs, 1), np.sqrt((8 * 100 + 8) / 16))
    # nothing judged anywhere: every sample, as without the masks
    none = [np.zeros(8, bool)] * 2
    assert moving_mean_rms(runs, 2, none) == moving_mean_rms(runs, 2)


def test_check_means_one_row_per_window_nan_where_not_judged():
    from chaintension.io.sensors import SensorData
    from chaintension.observe.sensor_check import check_means

    t = np.arange(50) * 1e-3
    ten = np.zeros((50, 2))
    ten[20, 1] = np.nan
    data = SensorData(time=t, points=np.array([0, 5]), tension=ten,
                      speed=np.ones((50, 2)), torque=np.zeros((50, 2)))
    e = np.column_stack([np.ones(50), 2.0 * np.ones(50)])
    m = check_means(e, data, None, [3, 10])
    assert m.shape == (2, 50, 2)
    assert np.isnan(m[0, :3]).all() and np.isnan(m[1, :10]).all()  # one window first
    assert np.isnan(m[:, 20, 1]).all() and not np.isnan(m[:, 20, 0]).any()
    np.testing.assert_allclose(m[1, 10:, 0], 1.0)
    np.testing.assert_allclose(m[0, 21:, 1], 2.0)


def _step(n, start, b, q):
    """A bias ``b`` on sensor 0 from sample ``start``, no noise, ``(n, q)``."""
    e = np.zeros((n, q))
    e[start:, 0] = b
    return e


def test_the_long_window_finds_a_bias_the_short_one_misses_closed_form():
    # a sprocket sensor: its short window's scale 1 kN (a 2 kN bias is 2 sigma), its long
    # window's 250 N (8 sigma); the others' residuals unmoved (each judged alone)
    q, k_short, k_long, start, b = 3, 100, 300, 1000, 2e3
    e = _step(3000, start, b, q)
    means = np.array([moving_mean(e, k_short), moving_mean(e, k_long)])
    short, long_ = np.array([1e3, 300.0, 300.0]), np.array([250.0, 100.0, 100.0])
    assert (flag_sensors(means[0], short) == -1).all()  # the old rule: missed
    flag = flag_sensors(means, np.array([short, long_]))
    # the long mean b (t - start + 1) / k_long passes 5 x 250 N at t - start + 1 > 187.5
    assert flag[0] == start + 187 and (flag[1:] == -1).all()
    with pytest.raises(ValueError, match=r"sigma has shape \(3,\), the moving means "
                                         r"\(2, 3000, 3\): one \(q,\) row per window"):
        flag_sensors(means, short)


def test_a_flagged_bias_is_not_taken_again_for_a_far_sensor():
    # sensor 0's bias moves sensors 2 and 3 by 0.15 of itself (not blinded, |S| < 0.2):
    # 0.15 x 40 sigma = 6 sigma there; the flagged bias is an unknown of the later tests,
    # so neither is flagged for it
    q = 5
    s = np.eye(q)
    s[1, 0] = -0.5  # its neighbour, blinded once 0 is flagged
    s[2, 0] = s[3, 0] = 0.15
    e = np.zeros((2000, q))
    e[500:] = 40.0 * s[:, 0]
    flag = flag_sensors(moving_mean(e, 10), np.ones(q), s)
    assert flag[0] >= 500 and (flag[1:] == -1).all()
    # a second bias, on sensor 4, is still found
    e[1500:, 4] += 20.0
    flag = flag_sensors(moving_mean(e, 10), np.ones(q), s)
    assert flag[0] >= 500 and 1500 <= flag[4] < 1510 and (flag[1:4] == -1).all()


@pytest.mark.parametrize("cut", [1, 499, 500, 1000, 1499, 1999])
def test_a_record_in_two_blocks_is_flagged_as_the_whole(cut):
    """The second block given the sensors the first flagged (``already``) flags what the
    whole record flags, at the same samples (the live service's check, block by block)."""
    q = 8
    z = _residuals(q=q)
    s = _ring(q)
    step = np.arange(2000)[:, None]
    biased = (z + np.where(step >= 500, 10.0 * s[:, 1], 0.0)
              + np.where(step >= 1500, -10.0 * s[:, 5], 0.0))
    whole = flag_sensors(biased, np.ones(q), s)
    first = flag_sensors(biased[:cut], np.ones(q), s)
    second = flag_sensors(biased[cut:], np.ones(q), s, already=first >= 0)
    got = np.where(first >= 0, first, np.where(second >= 0, second + cut, -1))
    np.testing.assert_array_equal(got, whole)


def test_judged_samples_of_a_later_block_count_from_the_stream_s_start():
    from chaintension.config import load_preset
    from chaintension.io.sensors import SensorData
    from chaintension.observe.sensor_check import judged_samples

    cfg = load_preset("paper")  # ramp 1 s
    t = np.arange(3000) * 1e-3
    w = np.full(3000, 2.56)
    data = SensorData(time=t, points=np.array([0]), tension=np.zeros((3000, 1)),
                      speed=np.column_stack([w, w]), torque=np.zeros((3000, 2)))
    whole = judged_samples(data, cfg, 100)
    for cut in (50, 999, 1000, 2500):
        import dataclasses
        part = dataclasses.replace(data, time=t[cut:], tension=data.tension[cut:],
                                   speed=data.speed[cut:], torque=data.torque[cut:])
        np.testing.assert_array_equal(
            judged_samples(part, cfg, 100, offset=cut, first_time=0.0), whole[cut:])
    free = judged_samples(data, None, 100)
    np.testing.assert_array_equal(
        judged_samples(dataclasses.replace(data, time=t[50:], tension=data.tension[50:],
                                           speed=data.speed[50:], torque=data.torque[50:]),
                       None, 100, offset=50), free[50:])
