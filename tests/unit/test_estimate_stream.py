"""Block-wise estimation (``chaintension.observe.streaming``) against the in-memory estimate."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
import xarray as xr

from chaintension.cli import main
from chaintension.errors import DataError
from chaintension.io.sensors import (
    SensorData,
    equal_interval_layout,
    synthesize,
    write_sensor_table,
)
from chaintension.observe import design_observer
from chaintension.observe.estimator import estimate
from chaintension.observe.resolution import to_full_resolution
from chaintension.observe.streaming import block_rows, estimate_blocks, estimate_to_file
from chaintension.simulation.run import simulate


@pytest.fixture(scope="module")
def truth(full):
    return simulate(full, duration=2.0, plant="lumped", solver="bdf").to_xarray()


@pytest.fixture(scope="module")
def layout(full, cfg):
    return equal_interval_layout(full.lumped(4), 8, cfg.sensors)


@pytest.fixture(scope="module")
def design(full, layout):
    return design_observer(full.lumped(4), layout)


def _data(truth, layout, *, holes=False):
    d = synthesize(truth, layout, rng=np.random.default_rng(0))
    if holes:
        d.tension[np.random.default_rng(1).random(d.tension.shape) < 0.05] = np.nan
        d.tension[1200:, 5] = d.tension[1200, 5]  # stuck: flagged, then dropped
    return d


def _concat(blocks):
    parts = list(blocks)
    cat = {name: np.concatenate([getattr(p, name) for p in parts])
           for name in ("time", "tension", "tension_std", "residual", "measured", "speed",
                        "pretension", "resistance")}
    return parts, cat


@pytest.mark.parametrize("holes", [False, True])
@pytest.mark.parametrize("block", [1, 97, 5000])
def test_blocks_equal_the_whole_record(design, truth, layout, holes, block):
    """Complete records: the in-memory estimate takes the vectorised path (same numbers
    to rounding); with holes and a stuck sensor, the sample-by-sample path (the same
    arithmetic)."""
    data = _data(truth, layout, holes=holes)
    whole = estimate(design, data)
    parts, cat = _concat(estimate_blocks(design, data, block=block))
    assert len(parts) == -(-data.time.size // block)
    np.testing.assert_array_equal(cat["time"], whole.time)
    np.testing.assert_array_equal(cat["measured"], whole.measured)
    for name in ("tension", "tension_std", "speed", "pretension"):
        np.testing.assert_allclose(cat[name], getattr(whole, name), rtol=1e-9, atol=1e-6,
                                   err_msg=name)
    np.testing.assert_array_equal(parts[-1].sensor_fault, whole.sensor_fault)
    np.testing.assert_array_equal(parts[-1].fault_time, whole.fault_time)
    assert whole.sensor_fault.sum() == (1 if holes else 0)


def test_file_equals_the_in_memory_estimate_at_full_resolution(design, truth, layout, full,
                                                               tmp_path):
    data = _data(truth, layout, holes=True)
    whole = to_full_resolution(estimate(design, data).to_xarray(), full)
    out = estimate_to_file(design, data, tmp_path / "e.nc", full=full, block=300)
    assert out.samples == data.time.size and out.n_contact_points == full.n
    assert not list(tmp_path.glob("e.nc.*"))
    with xr.open_dataset(out.path) as ds:
        assert set(ds.variables) == set(whole.variables)
        assert set(ds.attrs) == set(whole.attrs)
        for name in whole.variables:
            a, b = ds[name].values, whole[name].values
            if a.dtype.kind in "US":
                np.testing.assert_array_equal(a, b, err_msg=name)
            else:
                np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-6, err_msg=name)
        assert ds.attrs["realtime_factor"] == pytest.approx(out.realtime_factor)


def test_memory_is_bounded_by_the_block(full, cfg):
    """8 s at 1 kHz of the full paper loop: 19 MB of estimate (tension and 1-sigma at 146
    points) if it were held whole; block by block (250 samples, 0.58 MB of it each) the
    estimator's allocations peak at a few blocks (3.6 MB measured; 13.3 MB for 30 s with
    blocks of 1000: the peak follows the block, not the record)."""
    model = full
    layout = equal_interval_layout(model, 8, cfg.sensors)
    run = simulate(model, duration=8.0, plant="linear", solver="modal").to_xarray()
    data = synthesize(run, layout, rng=np.random.default_rng(0))
    design = design_observer(model, layout)
    block = 250
    tracemalloc.start()
    try:
        peak_std = 0.0
        for part in estimate_blocks(design, data, block=block):
            peak_std = max(peak_std, float(part.tension_std.max()))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    whole = data.time.size * model.n * 8 * 2
    block_bytes = block * model.n * 8 * 2
    assert peak < whole / 4, (peak, whole)
    assert peak < 8 * block_bytes, (peak, block_bytes)
    assert np.isfinite(peak_std)


def test_block_rows_follows_the_budget():
    assert block_rows(3950) == 253
    assert block_rows(10**8) == 1


@pytest.mark.parametrize("block", [0, -1, 2.5])
def test_bad_block_is_refused_at_the_call(design, truth, layout, block):
    with pytest.raises(DataError, match="block"):
        estimate_blocks(design, _data(truth, layout), block=block)


def test_data_for_another_layout_is_refused_at_the_call(design, truth, layout):
    d = _data(truth, layout)
    other = SensorData(time=d.time, points=d.points[::-1].copy(), tension=d.tension,
                       speed=d.speed, torque=d.torque)
    with pytest.raises(DataError, match="designed for"):
        estimate_blocks(design, other)


def test_failure_leaves_only_a_partial_file(design, truth, layout, tmp_path, monkeypatch):
    import chaintension.observe.streaming as es

    calls = []
    real = es.run_rows

    def failing(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise DataError("Estimator.step: time 0.5 s is not a number")
        return real(*args, **kwargs)

    monkeypatch.setattr(es, "run_rows", failing)
    with pytest.raises(DataError, match="not a number"):
        estimate_to_file(design, _data(truth, layout), tmp_path / "e.nc", block=200)
    assert not (tmp_path / "e.nc").exists()
    import netCDF4
    (partial,) = tmp_path.glob("e.nc.*.partial")
    with netCDF4.Dataset(partial) as nc:
        assert nc.dimensions["time"].size == 400


def test_cli_goes_block_by_block_for_large_estimates(tmp_path, capsys, truth, layout,
                                                     monkeypatch):
    csv = write_sensor_table(_data(truth, layout, holes=True), tmp_path / "s.csv")
    base = ["estimate", "--preset", "paper", "--I0", "4", "--data", str(csv), "--quiet"]
    assert main(base + ["--out", str(tmp_path / "memory.nc")]) == 0
    assert "block by block" not in capsys.readouterr().out
    monkeypatch.setattr("chaintension.observe.streaming.STREAM_ABOVE_BYTES", 1)
    assert main(base + ["--out", str(tmp_path / "blocks.nc")]) == 0
    out = capsys.readouterr().out
    assert "block by block" in out and "146 contact points" in out
    with xr.open_dataset(tmp_path / "memory.nc") as a, \
            xr.open_dataset(tmp_path / "blocks.nc") as b:
        for name in ("tension", "tension_std", "sensor_fault", "fault_time", "measured"):
            np.testing.assert_allclose(a[name].values, b[name].values, rtol=1e-9,
                                       atol=1e-6, err_msg=name)
