"""The fault monitor's table (issue 16), one parametrised case per fault.

Paper preset, 8 equal-interval sensors with 1 % noise, the observer lumped to I0 = 4, the
full nonlinear lumped plant as truth for 3 s of start-up. Each fault of
:data:`chaintension.study.fault_table.FAULTS` goes on sensor 2 (contact 36, the return
strand) from 1 s (the bias from the first sample): it must be flagged on that channel and
no other, soon enough; a single odd sample must be rejected as an outlier and the sensor
kept. The healthy record flags nothing and rejects nothing.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from chaintension.io.sensors import equal_interval_layout, synthesize
from chaintension.model.chain import build_model
from chaintension.observe import design_observer
from chaintension.observe.estimator import estimate
from chaintension.observe.faults import FaultMonitor, FaultSettings, channel_limits
from chaintension.simulation.run import simulate
from chaintension.study.fault_table import FAULTS, fault_row

#: Largest delay from the fault's start to its flag, s (0.05 s where not listed). The
#: residual test runs from the end of the baseline period (1.5 s): a step or a drift that
#: starts in it (at 1 s) is flagged then; spikes need 5 within 1 s.
MAX_DELAY = {"drift to 20 kN": 2.0, "step 10 kN": 0.55, "saturation": 0.1,
             "spikes 20 kN, 1 %": 1.0, "bias 10 kN from t = 0": 0.1}


@pytest.fixture(scope="module")
def setup(cfg):
    full = build_model(cfg)
    truth = simulate(full, duration=3.0, plant="lumped").to_xarray()
    red = full.lumped(4)
    layout = equal_interval_layout(red, 8, cfg.sensors)
    design = design_observer(red, layout)
    data = synthesize(truth, layout, rng=np.random.default_rng(0))
    return design, data


def test_healthy_record_flags_and_rejects_nothing(setup) -> None:
    from chaintension.observe.estimator import Estimator

    design, data = setup
    est = Estimator(design)
    for k in range(data.time.size):
        est.step(data.time[k], data.measurements[k], data.torque[k], tensions=False)
    assert not est.flagged.any() and not est.monitor.outliers.any()
    res = estimate(design, data)  # and the vectorised path agrees
    assert not res.sensor_fault.any()


@pytest.mark.parametrize("name", list(FAULTS))
def test_fault_table(setup, name: str) -> None:
    design, data = setup
    row = fault_row(design, data, name)
    assert row.detected, row
    assert row.false_flags == (), row
    if FAULTS[name].outlier:
        assert row.flagged == () and row.outliers == 1
    else:
        assert 0 <= row.delay_s <= MAX_DELAY.get(name, 0.05), row


@pytest.mark.parametrize("name", ["gain x10", "one sample 1e300", "bias 10 kN from t = 0"])
def test_batch_estimate_agrees_with_the_table(setup, name: str) -> None:
    # estimate() takes the vectorised path only where the monitor would do nothing
    from chaintension.study.fault_table import inject

    design, data = setup
    bad, _ = inject(data, name, 2, 1.0)
    res = estimate(design, bad)
    row = fault_row(design, data, name)
    assert tuple(np.flatnonzero(res.sensor_fault)) == row.flagged
    assert np.isfinite(res.tension).all()
    assert float(np.abs(res.tension).max()) < 2 * design.system.model.config.chain.breaking_force


def test_channel_limits_follow_the_configuration(setup) -> None:
    design, _ = setup
    s = design.system
    lo, hi = channel_limits(s, FaultSettings())
    pre = s.model.table.pretension
    assert lo[0] == pytest.approx(-0.25 * pre - 6 * s.y_sigma[0])
    assert hi[0] == pytest.approx(4 * s.model.steady_state().tension.max() + 6 * s.y_sigma[0])
    assert hi[-1] == pytest.approx(1.5 * s.model.drive.speed + 6 * s.y_sigma[-1])


def test_outliers_need_repeating_to_flag() -> None:
    noisy = np.ones(4, bool)
    lims = (np.full(4, -1.0), np.full(4, 1.0))
    mon = FaultMonitor(FaultSettings(outlier_count=3, outlier_window_s=1.0), noisy, 1e-3,
                       limits=lims)
    y = np.zeros(4)
    for k, t in enumerate([0.0, 0.5, 1.6, 1.7, 1.8]):
        y[0] = 5.0  # out of range every time
        out = mon.screen(t, y, np.zeros(4), np.ones(4, bool))
        assert out[0] and not out[1:].any()
        assert mon.flagged[0] == (k == 4)  # three within 1 s only from the fifth
    assert mon.outliers[0] == 5 and math.isclose(mon.fault_time[0], 1.8)


def test_a_slack_chain_reading_zero_is_not_a_stuck_sensor() -> None:
    """After a chain break the slack sensors read exactly 0 N (the noise scales with the
    reading): the stuck and saturated rules leave zero or less to the residual test, and
    still flag a channel stuck at a positive value."""
    rng = np.random.default_rng(3)
    for stuck_at, flagged in ((0.0, False), (-1.0, False), (3e4, True)):
        mon = FaultMonitor(FaultSettings(), np.ones(6, bool), 1e-3, sigma=SIGMA_6)
        var, ok = np.ones(6), np.ones(6, bool)
        for k in range(1500):
            t = k * 1e-3
            y = 5e4 + rng.normal(0.0, 1.0, 6) * SIGMA_6
            nu = rng.normal(0.0, 1.0, 6)
            if t >= 1.0 and (stuck_at > 0 or k % 3):
                y[1] = stuck_at  # from 1 s: equal readings (zero: between slack-side
                # readings that are not, as the wave passes; the saturated rule counts them)
            out = mon.screen(t, y, nu, ok)
            mon.observe(t, y, nu, ok & ~out, var)
        assert bool(mon.flagged[1]) is flagged, stuck_at
        assert mon.flagged.sum() == flagged


SIGMA_6 = np.array([100.0] * 4 + [1e-3] * 2)


@pytest.mark.parametrize(("field", "value"), [("jump_gate", 0.0), ("z_gate", -1.0),
                                              ("outlier_count", 0), ("outlier_count", 1.5),
                                              ("rest_tolerance", float("nan"))])
def test_new_fault_settings_are_validated(field: str, value) -> None:
    from chaintension.errors import DataError

    with pytest.raises(DataError, match=f"FaultSettings.{field}"):
        FaultSettings(**{field: value})


def _isolated_outliers(data):
    """Three single odd samples on two channels, far enough apart not to flag either."""
    from chaintension.study.fault_table import inject

    bad, _ = inject(data, "one sample 5 N", 2, 1.0)
    bad, _ = inject(bad, "one sample 1e300", 5, 1.7)
    bad, _ = inject(bad, "one sample 0", 2, 2.5)
    return bad


@pytest.mark.parametrize("name", ["one sample 5 N", "one sample 0", "one sample 1e300",
                                  "three on two channels"])
def test_vectorised_path_rejects_outliers_as_the_stream_does(setup, monkeypatch, name):
    """A record with isolated outliers stays on the vectorised path (it used to fall back
    to the sample-by-sample one) and gives the stream's numbers: the rejected samples
    updated without the channel, their band wider, nothing flagged."""
    from chaintension.observe import estimator as est_mod
    from chaintension.study.fault_table import inject

    design, data = setup
    bad = _isolated_outliers(data) if name.startswith("three") else inject(data, name, 2,
                                                                           1.0)[0]
    stream = est_mod._streaming_batch(design, bad, FaultSettings(), False)

    def no_stream(*_a, **_k):
        raise AssertionError("the vectorised path fell back to the stream")

    monkeypatch.setattr(est_mod, "_streaming_batch", no_stream)
    fast = estimate(design, bad)
    n_out = 3 if name.startswith("three") else 1
    assert (~fast.measured).sum() == n_out
    np.testing.assert_array_equal(fast.measured, stream.measured)
    assert not stream.sensor_fault.any()
    for attr in ("tension", "tension_std", "speed", "pretension", "resistance"):
        np.testing.assert_allclose(getattr(fast, attr), getattr(stream, attr), rtol=1e-9,
                                   atol=1e-6, err_msg=attr)
    k = int(np.flatnonzero(~fast.measured.all(axis=1))[0])
    assert (fast.tension_std[k] >= fast.tension_std[k - 1] - 1e-9).all()
    assert (fast.tension_std[k] > fast.tension_std[k - 1] + 1e-6).any()


def test_repeated_outliers_still_flag_the_channel(setup) -> None:
    """Five odd samples within a second on one channel flag it (the stream's rule, reached
    from the vectorised path by falling back)."""
    from chaintension.study.fault_table import inject

    design, data = setup
    bad = data
    for i in range(5):
        bad, _ = inject(bad, "one sample 5 N", 2, 1.0 + 0.1 * i)
    res = estimate(design, bad)
    assert tuple(np.flatnonzero(res.sensor_fault)) == (2,)


@pytest.mark.parametrize("seed", range(6))
def test_vectorised_drive_event_is_the_monitors(seed) -> None:
    """The vectorised torque rule (would_flag's) and FaultMonitor.drive agree sample for
    sample: seeded torque records with ripple, a settling transient after the ramp, and
    (for odd seeds) a step after the ripple's calibration."""
    from chaintension.observe.fault_record import _drive_event

    rng = np.random.default_rng(seed)
    dt, ramp, rated = 1e-3, 0.5, 1e4
    time = np.arange(3000) * dt
    ripple = rng.uniform(0, 0.2) * rated
    u = (0.5 * rated + ripple * np.sin(2 * np.pi * rng.uniform(1, 20) * time)[:, None]
         + rng.normal(0, 0.01 * rated, (time.size, 2)))
    u += 0.3 * rated * np.exp(-(time - ramp) / 0.3)[:, None] * (time > ramp)[:, None]
    if seed % 2:
        u[time > rng.uniform(2.0, 2.8), int(rng.integers(2))] += rng.uniform(0.5, 1.5) * rated
    settings = FaultSettings()
    monitor = FaultMonitor(settings, np.ones(4, bool), dt, load=(rated, ramp))
    for k in range(time.size):
        monitor.drive(time[k], u[k])
    assert _drive_event(settings, time, u, (rated, ramp)) == (monitor.plant_events > 0)
    assert (monitor.plant_events > 0) == bool(seed % 2)
