"""The stall after sensors are flagged: each new set of sensors needs the steady Kalman
design of the remaining ones (seconds of Riccati at full order). A live stream makes it in
a worker process and goes on with the current design meanwhile, so its lag stays bounded;
a batch estimate makes it at once. The design is slowed here on purpose (a sleep before
the real one, :func:`slow_design_job`, which the worker process imports from this module)
so that the test measures the loop, not this machine's speed."""

from __future__ import annotations

import asyncio
import dataclasses
import os
import time
from pathlib import Path

import numpy as np
import pytest

from chaintension.config import load_preset
from chaintension.io.sensors import SensorData
from chaintension.live import Monitor, ReplaySource
from chaintension.live.plc import plc_data
from chaintension.model.chain import build_model
from chaintension.observe import availability
from chaintension.observe.estimator import Estimator
from chaintension.observe.pipeline import design_for_data

SLOW = 1.5  # s added to every design of a new sensor set


@pytest.fixture(scope="module")
def record():
    """A short conveyor's run whose first tension sensor dies at 0.3 s."""
    base = load_preset("paper")
    cfg = base.replace(
        conveyor=dataclasses.replace(base.conveyor, centre_distance=20 * base.chain.pitch),
        sensors=dataclasses.replace(base.sensors, tension_points=4, rate=500.0),
        drive=dataclasses.replace(base.drive, ramp_time=0.2))
    data = plc_data(cfg, duration=1.2)
    tension = data.tension.copy()
    tension[data.time >= 0.3, 0] = np.nan
    data = SensorData(time=data.time, points=data.points, tension=tension, speed=data.speed,
                      torque=data.torque)
    return cfg, data


def slow_design_job(system, keep):
    time.sleep(SLOW)
    return availability.design_job(system, keep)


@pytest.fixture
def slow_design(monkeypatch):
    monkeypatch.setattr(availability.SteadyRegimes, "designer", staticmethod(slow_design_job))


GATE = "CHAINTENSION_TEST_DESIGN_GATE"  # a file: designs wait until it exists


def gated_design_job(system, keep):
    """The real design once the file named by ``$CHAINTENSION_TEST_DESIGN_GATE`` exists
    (the spawned worker inherits the environment): the test decides when designs end."""
    gate, deadline = Path(os.environ[GATE]), time.monotonic() + 120
    while not gate.exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    return availability.design_job(system, keep)


def _steps(est: Estimator, data: SensorData) -> np.ndarray:
    """Wall time of each step, s."""
    y, u = data.measurements, data.torque
    took = np.empty(data.time.size)
    for k, t in enumerate(data.time):
        t0 = time.perf_counter()
        est.step(t, y[k], u[k], tensions=False)
        took[k] = time.perf_counter() - t0
    return took


@pytest.mark.parametrize("background", [False, True])
def test_new_sensor_set_is_designed_off_the_loop(record, slow_design, background):
    cfg, data = record
    design, _ = design_for_data(build_model(cfg), data, sensors=cfg.sensors)
    est = Estimator(design, background_designs=background)
    took = _steps(est, data)
    est.regimes.wait(30)
    if not background:
        assert took.max() >= SLOW  # the stall this is about: one step waits for Riccati
        assert est.regimes.stand_in_steps == 0 and est.regimes.redesigns == 1
        return
    assert took.max() < SLOW / 3, took.max()
    assert est.regimes.stand_in_steps > 0  # the old design carried on meanwhile ...
    keep = ~np.isnan(data.measurements[-1])
    assert est.regimes.regime(keep).keep.tolist() == keep.tolist()  # ... then the new one
    assert est.regimes.redesigns == 1  # one design: the set without sensor 0
    assert not est.regimes.regime(keep).keep[0]
    est.regimes.close()


def test_monitor_lag_stays_bounded_when_a_sensor_dies(record, slow_design):
    """The service at real time: the lag from a sample to its estimate stays far below
    the design time while the new design is made."""
    cfg, data = record
    mon = Monitor(cfg, ReplaySource(data, speed=1.0, block=cfg.monitor.block))
    report = asyncio.run(asyncio.wait_for(mon.run(), 60))
    assert report.samples == data.time.size
    assert mon._estimator.regimes.stand_in_steps > 0  # the design was on its way
    assert report.lag_max < SLOW / 2, report.line()
    assert np.isfinite(mon.snapshot().tension).all()


def test_losses_in_a_row_design_the_newest_set_not_each_in_turn(record, monkeypatch,
                                                                 tmp_path):
    """Tension sensors 0 and 1 and the tail encoder die 0.1 s apart while the first
    design is still being made (held back by a gate): the set without sensor 0 only is
    finished, the set without 0 and 1 is superseded and never designed, and the next
    design is the final set's (still detectable: two tension sensors and the head
    encoder)."""
    cfg, data = record
    tension, speed = data.tension.copy(), data.speed.copy()
    tension[data.time >= 0.4, 1] = np.nan
    speed[data.time >= 0.5, 1] = np.nan
    data = SensorData(time=data.time, points=data.points, tension=tension, speed=speed,
                      torque=data.torque)
    gate = tmp_path / "gate"
    monkeypatch.setenv(GATE, str(gate))
    monkeypatch.setattr(availability.SteadyRegimes, "designer",
                        staticmethod(gated_design_job))
    design, _ = design_for_data(build_model(cfg), data, sensors=cfg.sensors)
    est = Estimator(design, background_designs=True)
    try:
        _steps(est, data)
        regimes = est.regimes
        assert regimes.redesigns == 0  # all three losses came while the gate was shut
        p = design.system.n_outputs
        sets = [np.ones(p, bool) for _ in range(3)]
        for keep, lost in zip(sets, ([0], [0, 1], [0, 1, p - 1])):
            keep[lost] = False
        first, middle, final = (k.tobytes() for k in sets)
        assert regimes._job[0] == first and regimes._wanted[0] == final
        assert regimes.superseded == 1
        gate.touch()
        regimes.wait(60)
        assert regimes.redesigns == 2
        assert first in regimes._regimes and final in regimes._regimes
        assert middle not in regimes._regimes  # never worked through
        assert list(regimes._regimes)[-1] == final  # the last design: the final set
        before = regimes.stand_in_steps
        assert regimes.regime(sets[2]).keep.tolist() == sets[2].tolist()
        assert regimes.stand_in_steps == before  # in use at once, no stand-in
    finally:
        est.regimes.close()
