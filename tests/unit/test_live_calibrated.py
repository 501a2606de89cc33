"""The live service with a calibration (Monitor(calibration=), monitor --calibration): the
tension, band and alarms are the calibrated estimator's over the stream, the same numbers
as CalibratedStream block by block, the history holds them, and a calibration of another
conveyor or sensor set is refused before the stream starts."""

from __future__ import annotations

import asyncio
import dataclasses

import numpy as np
import pytest
import xarray as xr
from livekit import short_conveyor

from chaintension.cli import main
from chaintension.config import config_to_toml
from chaintension.errors import DataError
from chaintension.io.sensors import layout_from_config, synthesize, write_sensor_table
from chaintension.live import Monitor, ReplaySource, history_files
from chaintension.model.chain import build_model
from chaintension.observe import CalibrationSettings, fit_calibration, write_calibration
from chaintension.observe.calibration_stream import CalibratedStream
from chaintension.observe.pipeline import record_layout
from chaintension.simulation.run import simulate


@pytest.fixture(scope="module")
def calibrated():
    """A short conveyor (20 links per strand, 4 sensors at 500 Hz, 0.5 s ramp), 2 s of
    prototype truth at 0.85 x the pretension, and a calibration over the pretension."""
    cfg = short_conveyor(ramp_time=0.5)
    model = build_model(cfg)
    tcfg = cfg.replace(conveyor=dataclasses.replace(
        cfg.conveyor, pretension=0.85 * cfg.conveyor.pretension))
    truth = simulate(build_model(tcfg), duration=2.0, plant="prototype",
                     sample_rate=500.0).to_xarray()
    data = synthesize(truth, layout_from_config(cfg), rng=np.random.default_rng(4))
    layout = record_layout(model, data)
    cal = fit_calibration(model, layout, settings=CalibrationSettings(
        duration=2.0, vary=("pretension",), phase_harmonics=1))
    return cfg, model, data, layout, cal


@pytest.mark.slow
def test_the_monitor_shows_the_calibrated_estimate(calibrated, tmp_path):
    cfg, model, data, layout, cal = calibrated
    src = ReplaySource(data, speed=1e6, block=cfg.monitor.block)
    lines = []
    mon = Monitor(cfg, src, model=model, history=tmp_path, calibration=cal,
                  say=lines.append)
    report = asyncio.run(mon.run())
    assert report.samples == data.time.size
    assert any(line.startswith("calibrated: a correction fitted on virtual prototype runs")
               for line in lines), lines
    # the same blocks through the stream estimator alone
    stream = CalibratedStream(cal, model, layout)
    k = int(round(cfg.monitor.block * cfg.sensors.rate))
    outs = [stream.step(data.rows(i, i + k)) for i in range(0, data.time.size, k)]
    ten = np.vstack([o.tension for o in outs])
    std = np.vstack([o.tension_std for o in outs])
    live = xr.open_dataset(history_files(tmp_path)[0])
    np.testing.assert_allclose(live["tension"].values, ten, atol=1e-6, rtol=0)
    np.testing.assert_allclose(live["tension_std"].values, std, rtol=1e-9)
    assert live.attrs["tension_estimator"] == "calibrated"
    assert live.attrs["calibration_plant"] == "prototype"
    live.close()
    snap = mon.snapshot()
    np.testing.assert_allclose(snap.tension, ten[-1], atol=1e-6)
    assert snap.max_tension == pytest.approx(ten[-1].max())
    # and it is not the Kalman observer's tension
    plain = Monitor(cfg, ReplaySource(data, speed=1e6, block=cfg.monitor.block), model=model)
    asyncio.run(plain.run())
    assert np.abs(plain.snapshot().tension - snap.tension).max() > 100.0


@pytest.mark.slow
def test_a_calibration_of_other_sensors_is_refused_before_the_stream(calibrated):
    cfg, model, data, layout, cal = calibrated
    moved = dataclasses.replace(data, points=data.points + 1)
    mon = Monitor(cfg, ReplaySource(moved, speed=1e6, block=cfg.monitor.block), model=model,
                  calibration=cal)
    with pytest.raises(DataError, match="fitted for sensors at"):
        asyncio.run(mon.run())
    other = cfg.replace(conveyor=dataclasses.replace(cfg.conveyor, pretension=4e4))
    mon = Monitor(other, ReplaySource(data, speed=1e6, block=cfg.monitor.block),
                  calibration=cal)
    with pytest.raises(DataError, match="fitted for another conveyor"):
        asyncio.run(mon.run())


@pytest.mark.slow
def test_cli_monitor_with_a_calibration(calibrated, tmp_path, capsys):
    cfg, model, data, layout, cal = calibrated
    conf = tmp_path / "c.toml"
    conf.write_text(config_to_toml(cfg))
    sensors = write_sensor_table(data, tmp_path / "s.csv")
    path = tmp_path / "cal.nc"
    write_calibration(cal, path)
    rc = main(["monitor", str(conf), "--source", f"replay:{sensors}", "--speed", "1000",
               "--history", str(tmp_path / "h"), "--calibration", str(path),
               "--status-every", "0"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "calibrated: a correction fitted on virtual prototype runs" in err
    assert out.startswith("monitor: ") and "wrote " in out
    rc = main(["monitor", str(conf), "--source", f"replay:{sensors}", "--calibration",
               str(tmp_path / "absent.nc")])
    err = capsys.readouterr().err
    assert rc == 2 and "no such calibration file" in err and err.count("\n") == 1
