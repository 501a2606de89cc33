"""The live service on a replayed record: the same estimate as the batch, lag measured, no
sample dropped behind a full queue, rolling history, SIGTERM and crash recovery."""

from __future__ import annotations

import asyncio
import dataclasses
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from livekit import short_conveyor

from chaintension.cli import main
from chaintension.config import config_to_toml, load_preset
from chaintension.errors import DataError
from chaintension.io.sensors import layout_from_config, synthesize, write_sensor_table
from chaintension.live import Monitor, ReplaySource, RollingHistory, history_files, recover
from chaintension.live.sources import open_source
from chaintension.model.chain import build_model
from chaintension.observe.estimator import estimate
from chaintension.simulation.run import simulate


@pytest.fixture(scope="module")
def small():
    """A short conveyor (20 links per strand), 4 sensors at 500 Hz, 2 s of lumped truth."""
    cfg = short_conveyor(ramp_time=0.5)
    model = build_model(cfg)
    truth = simulate(model, duration=2.0, plant="lumped", sample_rate=500.0).to_xarray()
    data = synthesize(truth, layout_from_config(cfg), rng=np.random.default_rng(4))
    return cfg, model, data


def run_monitor(cfg, model, data, **kw):
    speed = kw.pop("speed", 1e6)
    src = ReplaySource(data, speed=speed, block=cfg.monitor.block)
    mon = Monitor(cfg, src, model=model, **kw)
    report = asyncio.run(mon.run())
    return mon, report


def test_live_estimate_is_the_batch_estimate(small, tmp_path):
    cfg, model, data = small
    mon, report = run_monitor(cfg, model, data, history=tmp_path)
    assert report.samples == data.time.size and report.blocks == 101  # 0.02 s, the last: 1 sample
    files = history_files(tmp_path)
    assert len(files) == 1 and not list(tmp_path.glob("*.partial"))
    live = xr.open_dataset(files[0])
    batch = estimate(mon.design, data)
    np.testing.assert_allclose(live["time"].values, data.time)
    np.testing.assert_allclose(live["tension"].values, batch.tension, atol=1e-6, rtol=0)
    np.testing.assert_allclose(live["tension_std"].values, batch.tension_std, rtol=1e-9)
    assert live.attrs["history_closed"] == 1 and "config" in live.attrs
    live.close()
    snap = mon.snapshot()
    assert snap.time == pytest.approx(data.time[-1])
    np.testing.assert_allclose(snap.tension, batch.tension[-1], atol=1e-6)
    assert snap.max_tension == pytest.approx(batch.tension[-1].max())
    assert snap.position[np.argmax(snap.tension)] == snap.max_position
    assert 0 < snap.max_share < 1 and snap.running and snap.direction == 1
    d = snap.as_dict()
    assert len(d["tension"]) == model.n and all(type(x) is float for x in d["tension"])


def test_lag_is_measured_at_real_pace(small):
    cfg, model, data = small
    part = dataclasses.replace(data, time=data.time[:250], tension=data.tension[:250],
                               speed=data.speed[:250], torque=data.torque[:250])
    t0 = time.perf_counter()
    mon, report = run_monitor(cfg, model, part, speed=1.0)
    wall = time.perf_counter() - t0
    assert wall >= 0.45  # 0.5 s of stream took (about) 0.5 s: paced, not as fast as it can
    assert report.samples == 250
    # every sample's lag: from when it was due to its estimate; positive, bounded by
    # the block (20 ms) plus the work, far below the stream's length on this small model
    assert 0 < report.lag_p50 <= report.lag_p99 <= report.lag_max < 0.4
    assert "lag p50" in report.line()


def _blas_threads():
    from threadpoolctl import threadpool_info

    return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]


def test_the_stream_runs_with_one_blas_thread_and_gives_the_setting_back(small):
    from threadpoolctl import threadpool_limits

    cfg, model, data = small
    if not _blas_threads():
        pytest.skip("no BLAS library that threadpoolctl controls")
    seen = []

    class Probe:
        name = "probe"

        async def start(self, monitor):
            pass

        async def publish(self, snap):
            seen.append(_blas_threads())

        async def stop(self):
            pass

    with threadpool_limits(limits=2, user_api="blas"):
        before = _blas_threads()
        run_monitor(cfg, model, data, outputs=[Probe()])
        after = _blas_threads()
    assert seen and all(threads == [1] * len(before) for threads in seen), seen
    assert after == before


def test_a_full_queue_holds_the_source_back_and_drops_nothing(small):
    cfg, model, data = small
    cfg = cfg.replace(monitor=dataclasses.replace(cfg.monitor, queue_blocks=1, block=0.004))
    mon, report = run_monitor(cfg, model, data, speed=1e9)
    assert report.samples == data.time.size  # nothing dropped
    assert report.queue_max <= 2
    assert report.source_wait > 0  # the source waited on the full queue
    assert report.lag_max > report.lag_p50 > 0  # and the lag grew, measured


def test_history_rolls_by_time_and_concatenates_to_the_stream(small, tmp_path):
    cfg, model, data = small
    cfg = cfg.replace(monitor=dataclasses.replace(cfg.monitor, history_roll=0.5))
    old = tmp_path / "estimate-20000101T000000Z-0001.nc"
    old.write_bytes(b"old")
    os.utime(old, (1e9, 1e9))  # 2001: past any retention
    keep = tmp_path / "unrelated.nc"
    keep.write_bytes(b"x")
    os.utime(keep, (1e9, 1e9))
    mon, _ = run_monitor(cfg, model, data, history=tmp_path)
    files = history_files(tmp_path)
    assert not old.exists() and keep.exists()  # retention prunes history files only
    assert len(files) == 5  # [0, 0.5), ..., [1.5, 2), and the last sample at 2 s
    parts = [xr.load_dataset(f) for f in files]
    ds = xr.concat(parts, dim="time", data_vars="minimal", coords="minimal",
                   compat="override")
    batch = estimate(mon.design, data)
    np.testing.assert_allclose(ds["tension"].values, batch.tension, atol=1e-6)
    assert all(float(p.time[-1] - p.time[0]) < 0.5 for p in parts)


def test_history_rolls_by_size(small, tmp_path):
    cfg, model, data = small
    mon, _ = run_monitor(cfg, model, data)
    res = estimate(mon.design, data)
    row = 8 * (2 * model.n + 2 * 6 + 2 + 1 + 2 + 1) + 6  # about one row of the file
    hist = RollingHistory(tmp_path, max_bytes=300 * row)
    from chaintension.observe.estimator import Estimator, run_rows

    est = Estimator(mon.design)
    for a in range(0, data.time.size, 50):
        hist.append(run_rows(est, data, a, min(a + 50, data.time.size)))
    hist.close()
    files = history_files(tmp_path)
    sizes = [xr.open_dataset(f).sizes["time"] for f in files]
    assert sum(sizes) == data.time.size and len(files) >= 3
    assert max(sizes) <= 350
    assert res.time.size == data.time.size


def _group_means(x: np.ndarray, n: int) -> np.ndarray:
    """Closed form: the mean of each run of ``n`` rows, the last run shorter."""
    return np.stack([x[a:a + n].mean(axis=0) for a in range(0, x.shape[0], n)])


def test_a_decimated_history_is_the_mean_of_each_group_and_loses_no_sample(small, tmp_path):
    """Every 10 samples one row, fed in blocks of 37 (groups span blocks) and rolled by
    size: the rows over all files are the means of consecutive groups of 10 of the whole
    estimate, the last one (7 samples) written when the history closes."""
    cfg, model, data = small
    mon, _ = run_monitor(cfg, model, data)
    from chaintension.observe.estimator import Estimator, run_rows

    est = Estimator(mon.design)
    parts = [run_rows(est, data, a, min(a + 37, data.time.size))
             for a in range(0, data.time.size, 37)]
    whole = xr.concat([p.to_xarray() for p in parts], dim="time", data_vars="minimal",
                      coords="minimal", compat="override")
    row = 8 * (2 * model.n + 2 * 4 + 2 + 1 + 2 + 1) + 4
    hist = RollingHistory(tmp_path, max_bytes=30 * row, every=10)
    resid = whole["residual"].values.copy()
    resid[5:12, 1] = np.nan  # a reading missing for 7 samples, across a group's edge
    for p, (a, b) in zip(parts, [(k, k + p.time.size) for k, p in
                                 zip(range(0, data.time.size, 37), parts)]):
        p.residual[:] = resid[a:b]
        p.measured[:] = np.isfinite(resid[a:b])
        hist.append(p)
    hist.close()
    files = history_files(tmp_path)
    assert len(files) >= 3
    got = xr.concat([xr.open_dataset(f) for f in files], dim="time", data_vars="minimal",
                    coords="minimal", compat="override")
    n = data.time.size
    assert n % 10 == 1 and got.sizes["time"] == n // 10 + 1  # 1001 samples: 101 rows
    assert np.all(np.diff(got["time"].values) > 0)
    for name in ("time", "tension", "tension_std", "speed", "pretension"):
        np.testing.assert_allclose(got[name].values, _group_means(whole[name].values, 10),
                                   rtol=1e-12, err_msg=name)
    # the residual's mean over the samples that have one; measured only if in every one
    np.testing.assert_allclose(got["residual"].values[1, 1], np.nanmean(resid[10:20, 1]))
    np.testing.assert_allclose(got["residual"].values[0, 0], resid[:10, 0].mean())
    assert got["measured"].values[:2, 1].tolist() == [0, 0]
    assert got["measured"].values[2:, 1].all()
    assert all(xr.open_dataset(f).attrs["history_samples_per_row"] == 10 for f in files)


def test_row_bytes_is_what_the_history_measures(small, tmp_path):
    """The size the monitor announces at start per row is the row the file gets."""
    from chaintension.live.history import row_bytes
    from chaintension.observe.estimator import Estimator, run_rows

    cfg, model, data = small
    mon, _ = run_monitor(cfg, model, data)
    hist = RollingHistory(tmp_path)
    hist.append(run_rows(Estimator(mon.design), data, 0, 10))
    assert hist._row_bytes == row_bytes(model.n, mon.design.system.n_outputs)
    hist.close()


@pytest.mark.parametrize("every", [0, -2, 2.5])
def test_bad_history_grouping_is_refused(tmp_path, every):
    with pytest.raises(DataError, match="every = .*whole number"):
        RollingHistory(tmp_path, every=every)


def test_history_rate_divides_the_sensor_rate():
    from chaintension.config import config_from_dict, config_to_dict
    from chaintension.errors import ConfigError
    from chaintension.live.history import history_every

    assert history_every(load_preset("paper")) == 1
    assert history_every(load_preset("face-300")) == 10
    doc = config_to_dict(load_preset("paper"))
    for bad in (300.0, 2000.0, -1.0):
        doc["monitor"]["history_rate"] = bad
        with pytest.raises(ConfigError, match="monitor.history_rate") as info:
            config_from_dict(doc)
        assert "\n" not in str(info.value)
    doc["monitor"]["history_rate"] = 250.0
    assert history_every(config_from_dict(doc)) == 4


def test_recover_refuses_what_is_not_a_partial_history(small, tmp_path):
    with pytest.raises(DataError, match="expected an existing"):
        recover(tmp_path / "nothing.nc")
    bad = tmp_path / "estimate-x.nc.partial"
    bad.write_bytes(b"not netcdf")
    with pytest.raises(DataError, match="cannot be read"):
        recover(bad)


# played at 0.2x (10 s of wall for the 2 s record): the signal comes after the first
# flush, a second or two in, and at 0.5x a loaded machine (load 7) let the child finish
# the record before it
SIGTERM_CHILD = """
import os, sys
sys.argv = ["chaintension", "monitor", sys.argv[1], "--source", "replay:" + sys.argv[2],
            "--history", sys.argv[3], "--speed", "0.2", "--status-every", "0"]
from chaintension.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _flushed(hist: Path, copy: Path) -> int:
    """Samples in a copy of the history's partial file (0: none yet, or caught while the
    child writes it: the next look tells)."""
    partial = list(hist.glob("*.partial"))
    if not partial:
        return 0
    try:
        shutil.copyfile(partial[0], copy)
        with xr.open_dataset(copy, engine="netcdf4") as ds:
            return int(ds.sizes["time"])
    except (OSError, ValueError, KeyError):
        return 0


def _child(tmp_path, small, kill):
    cfg, _, data = small
    conf = tmp_path / "conv.toml"
    conf.write_text(config_to_toml(cfg))
    sensors = write_sensor_table(data, tmp_path / "s.csv")
    hist = tmp_path / "hist"
    proc = subprocess.Popen([sys.executable, "-c", SIGTERM_CHILD, str(conf), str(sensors),
                             str(hist)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        # a condition, not a clock: the partial file holds a flush after the first block
        deadline = time.time() + 120
        while _flushed(hist, tmp_path / "copy.nc") < 20:
            if proc.poll() is not None or time.time() > deadline:
                pytest.fail(f"no second flush of the history (rc {proc.returncode}): "
                            f"{proc.stderr.read() if proc.poll() is not None else ''}")
            time.sleep(0.05)
        proc.send_signal(kill)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, out, err, hist, data


def test_sigterm_closes_the_history_cleanly(tmp_path, small):
    rc, out, err, hist, data = _child(tmp_path, small, signal.SIGTERM)
    assert rc == 0, err
    assert not list(hist.glob("*.partial"))
    files = history_files(hist)
    assert len(files) == 1
    with xr.open_dataset(files[0]) as ds:
        n = ds.sizes["time"]
        assert 0 < n < data.time.size  # stopped part-way, at a block's end
        assert n % 10 == 0
        np.testing.assert_allclose(ds["time"].values, data.time[:n])
    assert "history closed" in err and f"wrote {files[0]}" in out


def test_sigkill_leaves_a_recoverable_partial(tmp_path, small):
    rc, _, _, hist, data = _child(tmp_path, small, signal.SIGKILL)
    assert rc == -signal.SIGKILL
    (partial,) = hist.glob("*.partial")
    path = recover(partial)
    with xr.open_dataset(path) as ds:
        t = ds["time"].values
        assert t.size > 0
        good = np.isfinite(t) & (t < 1e30)
        # flushed at least every second: everything up to the last flush is there
        np.testing.assert_allclose(t[good][:200], data.time[:min(200, good.sum())])


# ------------------------------------------------------------------ bad input
def test_bad_sources_one_line(tmp_path, capsys):
    for argv, frag in [
            (["monitor", "--preset", "paper"], "--source is required"),
            (["monitor", "--preset", "paper", "--source", "ftp:x"], "unknown scheme 'ftp'"),
            (["monitor", "--preset", "paper", "--source", "replay"], "expected SCHEME:WHERE"),
            (["monitor", "--preset", "paper", "--source", f"replay:{tmp_path}/none.csv"],
             "sensor file not found")]:
        rc = main(argv)
        out, err = capsys.readouterr()
        assert rc == 2 and err.count("\n") == 1 and frag in err, err


def test_bad_monitor_setting_is_exit_2(tmp_path, capsys):
    text = config_to_toml(load_preset("paper")).replace("queue_blocks = 64",
                                                         "queue_blocks = 0")
    p = tmp_path / "c.toml"
    p.write_text(text)
    rc = main(["monitor", str(p), "--source", "replay:x.csv"])
    err = capsys.readouterr().err
    assert rc == 2 and "monitor.queue_blocks = 0: expected an integer >= 1" in err
    p.write_text(config_to_toml(load_preset("paper")).replace(
        "over_tension_warning = 0.25", "over_tension_warning = 0.5"))
    assert main(["monitor", str(p), "--source", "replay:x.csv"]) == 2
    assert "expected less than monitor.over_tension_alarm" in capsys.readouterr().err


def test_replay_settings_are_validated(small):
    _, _, data = small
    with pytest.raises(DataError, match="replay speed"):
        ReplaySource(data, speed=0)
    with pytest.raises(DataError, match="replay block"):
        ReplaySource(data, block=-1.0)
    with pytest.raises(DataError, match="unknown scheme"):
        open_source("nope:x", n_contacts=10)


def test_over_tension_alarm_on_a_replay(small):
    cfg, model, data = small
    share = float(np.nanmax(data.tension)) / cfg.chain.breaking_force
    mon_cfg = dataclasses.replace(cfg.monitor, over_tension_warning=share * 0.9,
                                  over_tension_alarm=share * 5)
    mon, _ = run_monitor(cfg.replace(monitor=mon_cfg), model, data)
    warn = mon.alarms.states["over_tension_warning"]
    assert warn.state in ("UNACK", "RTNUN") and warn.value > warn.limit
    assert warn.position in set(mon.snapshot().position)
    assert mon.alarms.states["over_tension"].state == "NORMAL"
    # a healthy replay raises nothing else
    others = {n: s.state for n, s in mon.alarms.states.items()
              if n not in ("over_tension_warning",)}
    assert set(others.values()) == {"NORMAL"}, others


def test_monitor_cli_replay(tmp_path, small, capsys):
    cfg, _, data = small
    conf = tmp_path / "conv.toml"
    conf.write_text(config_to_toml(cfg))
    sensors = write_sensor_table(data, tmp_path / "s.parquet")
    rc = main(["monitor", str(conf), "--source", f"replay:{sensors}", "--speed", "1000",
               "--history", str(tmp_path / "h"), "--status-every", "0"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert f"monitor: {data.time.size} samples" in out
    assert len(history_files(tmp_path / "h")) == 1
    assert Path(out.split("wrote ")[-1].strip()).exists()
