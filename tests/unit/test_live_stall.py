"""The stall after sensors are flagged: each new set of sensors needs the steady Kalman
design of the remaining ones (seconds of Riccati at full order). A live stream makes it in
a worker process and goes on with the current design meanwhile, so its lag stays bounded;
a batch estimate makes it at once. The design is slowed here on purpose (a sleep before
the real one, :func:`slow_design_job`, which the worker process imports from this module)
so that the test measures the loop, not this machine's speed."""

from __future__ import annotations

import asyncio
import dataclasses
import time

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
