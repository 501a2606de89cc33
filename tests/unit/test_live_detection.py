"""Detection of the plant's events (issue 13): a jam, a coal heap, a slow pretension loss on
a replayed lumped truth, each raised, placed and with no sensor blamed; the fault monitor's
plant events on constructed signals; the pretension trend's closed form; the new settings'
errors; the scenario kinds ``unequal_speeds`` and ``load_profile`` against their steady
force balance."""

from __future__ import annotations

import asyncio
import dataclasses

import numpy as np
import pytest

from chaintension.config import ScenarioSpec, config_from_toml, load_preset, preset_text
from chaintension.errors import ConfigError, DataError, SimulationError
from chaintension.io.sensors import layout_from_config, synthesize
from chaintension.live import Monitor, ReplaySource
from chaintension.live.conditions import ALARMS, Conditions, _PocketMean, _Running, _Trend
from chaintension.model.chain import build_model
from chaintension.observe.estimator import estimate
from chaintension.observe.faults import FaultMonitor, FaultSettings
from chaintension.simulation.plants.events import plant_events
from chaintension.simulation.run import simulate

AT = 1.9  # s, every event's time (after the fault monitor's calibration of the torques)


def _small(*scenarios, **monitor):
    """20 links per strand, 4 sensors at 500 Hz, a 0.5 s ramp; short trend windows."""
    base = load_preset("paper")
    mon = dataclasses.replace(base.monitor, pretension_window=0.5, pretension_horizon=5.0,
                              settle_time=0.3,
                              **monitor)
    cfg = base.replace(
        conveyor=dataclasses.replace(base.conveyor, centre_distance=20 * base.chain.pitch),
        sensors=dataclasses.replace(base.sensors, tension_points=4, rate=500.0),
        drive=dataclasses.replace(base.drive, ramp_time=0.5), monitor=mon)
    return dataclasses.replace(cfg, scenarios=tuple(scenarios))


_REPLAYS: dict = {}


def _replay(cfg, duration=2.9, seed=4):
    """The monitor over a replayed lumped truth: ``(monitor, raised alarms, truth)``; one
    run per configuration in the module (the tests share them)."""
    key = (repr(cfg), duration, seed)
    if key not in _REPLAYS:
        _REPLAYS[key] = _run_replay(cfg, duration, seed)
    return _REPLAYS[key]


def _run_replay(cfg, duration, seed):
    model = build_model(cfg)
    truth = simulate(model, duration=duration, plant="lumped", sample_rate=500.0).to_xarray()
    data = synthesize(truth, layout_from_config(cfg), rng=np.random.default_rng(seed))
    mon = Monitor(cfg, ReplaySource(data, speed=1e6, block=cfg.monitor.block), model=model)
    asyncio.run(mon.run())
    raised = {e.name: e.state for e in mon.alarms.events if e.after == "UNACK"}
    mon.data = data
    return mon, raised, truth


@pytest.mark.parametrize("event, alarm, stretch", [
    # a stuck scraper at element 10 (1.44 m along the return strand): x1000 its resistance
    (ScenarioSpec("jam", AT, 10, factor=1000.0), "jam", (1.37, 1.52)),
    # a heap over 1 m of the carrying strand from contact point 25
    (ScenarioSpec("coal_heap", AT, 25, factor=5.0, length=1.0), "coal_heap", (4.71, 5.71)),
])
def test_resistance_events_are_raised_placed_and_blame_no_sensor(event, alarm, stretch):
    mon, raised, _ = _replay(_small(event))
    assert alarm in raised, raised
    st = raised[alarm]
    assert AT < st.time < AT + 0.5  # the pocket mean (0.36 s) delays the rise
    # placed at the middle of the stretch between the sensors that holds it: at most half
    # the sensor spacing (41 contact points / 4 sensors, 1.5 m) from the event
    spacing = 1.6
    lo, hi = stretch
    assert lo - spacing / 2 <= st.position <= hi + spacing / 2, st.position
    assert "sensor_fault" not in raised and not mon._estimator.flagged.any()
    assert mon._estimator.monitor.plant_events > 0


@pytest.mark.parametrize("event, alarm, companions", [
    # each event raises its own alarm and none of the others'; a jam x1000 also takes the
    # plant outside the observer's model (one element resisting like 1000), and the
    # innovations say so
    (ScenarioSpec("jam", AT, 10, factor=1000.0), "jam", {"estimator_degraded"}),
    (ScenarioSpec("coal_heap", AT, 25, factor=5.0, length=1.0), "coal_heap", set()),
    # the tail's drive 2 % faster: the load moves to it, the resistance does not change
    (ScenarioSpec("unequal_speeds", AT, factor=1.02), "load_imbalance", set()),
])
def test_each_event_raises_its_own_alarm_only(event, alarm, companions):
    mon, raised, _ = _replay(_small(event))
    assert alarm in raised and set(raised) - companions == {alarm}, sorted(raised)
    assert raised[alarm].time > AT


def test_a_chain_break_is_no_jam_and_no_heap():
    # a break unloads the chain: the tension collapses below the pretension (a closed
    # loop's largest tension cannot) and the encoders part; the jam (torque rising) and
    # the heap (the drives taking up more resistance) must not be raised
    mon, raised, _ = _replay(_small(ScenarioSpec("chain_break", AT, 25)))
    st = raised["chain_break"]
    assert AT < st.time < AT + 0.05
    assert "jam" not in raised and "coal_heap" not in raised, sorted(raised)


def test_pocket_mean_removes_the_polygon_action_whatever_the_speed_and_blocks():
    # a ripple periodic in the sprocket angle (7 pockets) on a level of 3, at a speed
    # varying by +-10 %: the mean over one pocket of rotation is the level, up to one
    # sample of rotation (out of ~350) at either end of the window
    z, dt, n = 7, 1e-3, 3000
    t = np.arange(n) * dt
    speed = 2.5 * (1 + 0.1 * np.sin(2 * np.pi * 0.3 * t))
    angle = np.cumsum(speed * dt)
    x = np.column_stack([3.0 + np.sin(z * angle) + 0.5 * np.cos(2 * z * angle), angle])
    period = 2 * np.pi / z
    whole = _PocketMean(period, dt, 2000, 2).mean(x, speed)
    pm = _PocketMean(period, dt, 2000, 2)
    cut = np.vstack([pm.mean(x[a:b], speed[a:b]) for a, b in ((0, 1), (1, 400), (400, n))])
    np.testing.assert_array_equal(cut, whole)
    settled = t > 0.5
    assert np.max(np.abs(whole[settled, 0] - 3.0)) < 1.5 * 2 * speed.max() * dt / period
    # the raw ripple is +-1.5: the mean is 300 times smaller
    assert np.max(np.abs(x[settled, 0] - 3.0)) > 1.4


def test_running_seconds_count_from_the_start_and_from_each_restart():
    t = np.arange(10) * 0.5
    run = np.array([1, 1, 1, 0, 0, 1, 1, 1, 1, 1], bool)
    r = _Running()
    got = np.concatenate([r.seconds(t[:4], run[:4], 0.5), r.seconds(t[4:], run[4:], 0.5)])
    np.testing.assert_array_equal(got, [0, 0.5, 1.0, -np.inf, -np.inf, 0, 0.5, 1, 1.5, 2])
    # without a start at the stream's start, a condition that held from the first sample
    # has held forever
    assert np.isinf(_Running(start=False).seconds(t[:3], run[:3], 0.5)).all()


def test_slow_pretension_loss_is_raised_from_its_trend_before_the_band():
    # 5 % per second: the estimate follows with a lag (the observer's pretension is a
    # random walk of 200 N / sqrt(s): 1 kN behind after 1 s), but its trend over 0.5 s
    # carried 5 s ahead leaves the band (0.8) while the pretension is still 5 % low only
    mon, raised, truth = _replay(_small(ScenarioSpec("pretension_loss", AT, rate=0.05)))
    st = raised["pretension_low"]
    assert AT < st.time < AT + 1.0
    assert 1 - 0.05 * (st.time - AT) > 0.95  # the pretension itself far inside the band
    assert set(raised) == {"pretension_low"}, raised
    assert not mon._estimator.flagged.any()


def test_healthy_replay_raises_nothing_and_the_values_ignore_the_block_cut():
    cfg = _small()
    mon, raised, _ = _replay(cfg, duration=2.4)
    assert raised == {}
    # every alarm's values (the windows, the trend, the stretches carried from block to
    # block) are those of one block over the whole record, however it is cut
    data = mon.data
    est = estimate(mon.design, data)

    def rows(a, b):
        e = dataclasses.replace(est, time=est.time[a:b], tension=est.tension[a:b],
                                residual=est.residual[a:b], measured=est.measured[a:b],
                                pretension=est.pretension[a:b],
                                resistance=est.resistance[a:b])
        d = dataclasses.replace(data, time=data.time[a:b], tension=data.tension[a:b],
                                speed=data.speed[a:b], torque=data.torque[a:b])
        return e, d

    n = data.time.size
    whole = Conditions(cfg, mon.design).evaluate(*rows(0, n))
    cond = Conditions(cfg, mon.design)
    cuts = [0, 3, 250, 251, 700, n]
    parts = [cond.evaluate(*rows(a, b)) for a, b in zip(cuts, cuts[1:])]
    for name in ALARMS:
        for i in range(2):
            np.testing.assert_allclose(np.concatenate([p[name][i] for p in parts]),
                                       whole[name][i], rtol=1e-9, atol=1e-9, err_msg=name)


def test_trend_is_the_least_squares_line_whatever_the_blocks():
    rng = np.random.default_rng(0)
    x = 3.0 - 0.25 * np.arange(300) + rng.normal(0, 0.1, 300)
    w = 40
    whole = _Trend(w).fit(x)
    tr = _Trend(w)
    parts = [tr.fit(x[a:b]) for a, b in ((0, 7), (7, 100), (100, 101), (101, 300))]
    cut = tuple(np.concatenate([p[i] for p in parts]) for i in range(2))
    np.testing.assert_allclose(cut[0], whole[0], rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(cut[1], whole[1], rtol=1e-10, atol=1e-10)
    assert np.isnan(whole[1][:w - 1]).all()
    for k in (w - 1, 150, 299):
        slope, icpt = np.polyfit(np.arange(k - w + 1, k + 1), x[k - w + 1:k + 1], 1)
        assert whole[1][k] == pytest.approx(slope, rel=1e-9)
        assert whole[0][k] == pytest.approx(slope * k + icpt, rel=1e-9)


def _monitor():
    noisy = np.ones(6, dtype=bool)  # 4 tension channels and 2 speeds
    sigma = np.array([100.0] * 4 + [1e-3] * 2)
    return FaultMonitor(FaultSettings(), noisy, 1e-3, sigma=sigma, load=(5000.0, 0.0))


SIGMA = np.array([100.0] * 4 + [1e-3] * 2)


def test_a_torque_step_is_a_plant_event_and_holds_the_flags():
    rng = np.random.default_rng(1)
    for step, flagged in ((600.0, False), (0.0, True)):
        mon = _monitor()
        var, ok = np.ones(6), np.ones(6, bool)
        for k in range(3000):
            t = k * 1e-3
            y = rng.normal(0.0, 1.0, 6) * SIGMA
            mon.drive(t, np.array([1000.0, 1000.0]) + (step if t >= 2.0 else 0.0))
            # from 2 s one channel's residual 5 times larger (25 times its power), as a
            # biased sensor's: held while the drives say the plant changed
            nu = rng.normal(0.0, 1.0, 6) * np.where((t >= 2.0) & (np.arange(6) == 2), 5, 1)
            out = mon.screen(t, y, nu, ok)
            mon.observe(t, y, nu, ok & ~out, var)
        assert bool(mon.flagged[2]) is flagged and mon.flagged.sum() == flagged
        assert (mon.plant_events > 0) is not flagged


def test_coincident_jumps_on_two_channels_are_the_chain_one_channel_is_a_fault():
    rng = np.random.default_rng(2)
    for channels, flagged in (((0, 1), False), ((0,), True)):
        mon = _monitor()
        var, ok = np.ones(6), np.ones(6, bool)
        for k in range(2000):
            t = k * 1e-3
            y = 5e4 + rng.normal(0.0, 1.0, 6) * SIGMA
            nu = rng.normal(0.0, 1.0, 6)
            if t >= 1.8 and k % 20 == 0:  # 20 kN jumps the model did not predict
                y[list(channels)] += 2e4
                nu[list(channels)] = 100.0
            mon.drive(t, np.array([1000.0, 1000.0]))
            out = mon.screen(t, y, nu, ok)
            mon.observe(t, y, nu, ok & ~out, var)
        assert bool(mon.flagged[0]) is flagged, channels
        assert (mon.plant_events > 0) is not flagged


@pytest.mark.parametrize("key, value, match", [
    ("jam_speed_fall", "0", r"monitor.jam_speed_fall = 0: expected a number > 0"),
    ("heap_resistance_rise", "-0.1", r"monitor.heap_resistance_rise = -0.1: expected"),
    ("heap_window", "0.0001", r"monitor.heap_window = 0.0001: expected at least one sample"),
    ("pretension_low", "1.5", r"monitor.pretension_low = 1.5: expected a number < 1"),
    ("pretension_high", "0.9", r"monitor.pretension_high = 0.9: expected a number > 1"),
    ("pretension_window", "0", r"monitor.pretension_window = 0: expected a number > 0"),
    ("pretension_horizon", "-1", r"monitor.pretension_horizon = -1: expected a number >= 0"),
    ("heap_torque_rise", "0", r"monitor.heap_torque_rise = 0: expected a number > 0"),
    ("running_speed", "1", r"monitor.running_speed = 1: expected a number < 1"),
    ("settle_time", "-2", r"monitor.settle_time = -2: expected a number >= 0"),
])
def test_bad_detection_settings(key, value, match):
    text = preset_text("paper")
    lines = [ln if not ln.startswith(f"{key} =") else f"{key} = {value}"
             for ln in text.splitlines()]
    with pytest.raises(ConfigError, match=match):
        config_from_toml("\n".join(lines))


def test_bad_fault_setting():
    with pytest.raises(DataError, match=r"FaultSettings.load_step = 0: expected a number > 0"):
        FaultSettings(load_step=0)


@pytest.mark.parametrize("edit, match", [
    ('kind = "unequal_speeds"\ntime = 1\nfactor = 2\n',
     r"scenario\[0\].factor = 2.0: expected a tail / head speed ratio from 0.9 to 1.1"),
    ('kind = "load_profile"\ntime = 1\n', r"scenario\[0\].profile = \[\]: expected"),
    ('kind = "load_profile"\ntime = 1\nprofile = [[2, 100], [1, 50]]\n',
     r"scenario\[0\].profile\[1\] = \[1, 50\]: distances must increase"),
])
def test_bad_new_scenarios(edit, match):
    with pytest.raises(ConfigError, match=match):
        config_from_toml(preset_text("paper") + "\n[[scenario]]\n" + edit)


def test_unequal_speeds_need_two_droop_drives():
    cfg = _small(ScenarioSpec("unequal_speeds", AT, factor=1.02))
    one = cfg.replace(drive=dataclasses.replace(cfg.drive, tail=False))
    with pytest.raises(SimulationError, match="unequal_speeds at 1.9 s: needs two droop"):
        plant_events(build_model(dataclasses.replace(one, scenarios=cfg.scenarios)))


def test_unequal_speeds_share_the_load_by_the_droop_line():
    # one chain, one speed: M_head = g (w_s - w), M_tail = g (f w_s - w), so in steady
    # running M_tail - M_head = g (f - 1) w_s and their sum is the unchanged resistance
    f = 1.02
    cfg = _small(ScenarioSpec("unequal_speeds", AT, factor=f))
    model = build_model(cfg)
    res = simulate(model, duration=2.9, plant="lumped", sample_rate=500.0)
    tq = res.outputs.torque[-1]
    ref_tq = res.outputs.torque[res.time < AT - 1e-9][-1]  # steady before the event
    g = model.drive.gain[0]
    assert tq[1] - tq[0] == pytest.approx(g * (f - 1) * cfg.drive.speed, rel=0.02)
    assert tq.sum() == pytest.approx(ref_tq.sum(), rel=0.02)


def test_a_load_profile_event_moves_the_torque_by_its_resistance():
    prof = ((0.0, 200.0), (3.0, 900.0))
    cfg = _small(ScenarioSpec("load_profile", AT, profile=prof))
    res = simulate(build_model(cfg), duration=3.1, plant="lumped", sample_rate=500.0)
    after = build_model(cfg.replace(load=dataclasses.replace(cfg.load, profile=prof)))
    t = res.time < AT - 1e-9
    before = build_model(_small())
    # steady: the drives' force sum(M) / R equals the loop's trough resistance
    r = before.table.radii[0]
    tq = res.outputs.torque
    assert tq[t][-1].sum() / r == pytest.approx(before.table.resistance.sum(), rel=0.03)
    assert tq[-1].sum() / r == pytest.approx(after.table.resistance.sum(), rel=0.03)
