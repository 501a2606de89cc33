"""Result files are compressed losslessly and chunked for both ways of reading them
(``chaintension.io.ncappend.nc_encoding``), whichever writer made them."""

from __future__ import annotations

import netCDF4
import numpy as np
import pytest
import xarray as xr

from chaintension.errors import DataError
from chaintension.io.ncappend import (
    BLOSC_MIN_BYTES,
    CHUNK_POINTS,
    COMPRESSIONS,
    nc_encoding,
    write_netcdf,
)
from chaintension.simulation.blocks import ResultWriter, SimulationBlock
from chaintension.simulation.plants import PlantOutputs
from chaintension.simulation.run import simulate


@pytest.fixture(scope="module")
def result(full):
    return simulate(full, duration=0.3, plant="linear", solver="exact")


def _filters(path, name="tension"):
    with netCDF4.Dataset(path) as nc:
        v = nc.variables[name]
        return v.filters(), v.chunking(), v.shape


def test_in_memory_result_is_zlib_shuffled_chunked_and_lossless(result, tmp_path):
    p = result.write(tmp_path / "r.nc")
    f, chunks, shape = _filters(p)
    assert f["zlib"] and f["shuffle"] and f["complevel"] == 1
    assert chunks[1] == min(shape[1], CHUNK_POINTS) and 1 <= chunks[0] <= shape[0]
    with xr.open_dataset(p) as ds:
        np.testing.assert_array_equal(ds["tension"].values, result.outputs.tension)
        np.testing.assert_array_equal(ds["velocity"].values, result.outputs.velocity)


@pytest.mark.parametrize("compression", list(COMPRESSIONS))
def test_streamed_result_uses_the_asked_compression_and_reads_back_exactly(
        full, result, tmp_path, compression):
    p = tmp_path / f"{compression}.nc"
    o = result.outputs
    with ResultWriter(p, full, plant="linear", solver="exact",
                      compression=compression) as w:
        for a in range(0, result.time.size, 64):
            s = slice(a, a + 64)
            w.append(SimulationBlock(
                start=a, time=result.time[s], states=result.states[s],
                outputs=PlantOutputs(tension=o.tension[s], velocity=o.velocity[s],
                                     speed=o.speed[s], torque=o.torque[s])))
    f, chunks, _ = _filters(p)
    assert bool(f.get("zlib")) == (compression == "zlib")
    assert (f.get("blosc") not in (None, False)) == (compression == "lz4")
    assert chunks[1] == min(full.n, CHUNK_POINTS)
    with xr.open_dataset(p) as ds:
        np.testing.assert_array_equal(ds["tension"].values, o.tension)
        np.testing.assert_array_equal(ds["torque"].values, o.torque)


def test_compression_shrinks_a_real_run(result, tmp_path):
    ds = result.to_xarray()
    small = write_netcdf(ds, tmp_path / "z.nc")
    big = write_netcdf(ds, tmp_path / "n.nc", compression="none")
    assert small.stat().st_size < 0.8 * big.stat().st_size


def test_unknown_compression_is_refused(result):
    with pytest.raises(DataError, match=r"compression = 'gzip9': expected one of zlib, lz4, "
                                        "none"):
        nc_encoding(result.to_xarray(), compression="gzip9")


def test_lz4_writes_small_and_uncompressible_variables(tmp_path):
    """The HDF5 Blosc filter fails a write whose chunk it cannot shrink (found on face-300:
    every estimate written with ``lz4``, on its 18-byte ``sensor_fault``).
    Chunks under :data:`BLOSC_MIN_BYTES` are stored without it and every value reads back;
    a large time series is still Blosc-compressed."""
    rng = np.random.default_rng(0)
    ds = xr.Dataset({
        "sensor_fault": (("sensor",), np.array([0, 1, 0, 1, 1, 0, 0, 1, 0], np.int8)),
        "fault_time": (("sensor",), rng.random(9)),
        "tension": (("time", "contact_point"), rng.random((600, 40))),
        "measured": (("time", "sensor"), rng.integers(0, 2, (600, 9)).astype(np.int8)),
    }, coords={"time": np.arange(600) / 1000.0})
    enc = nc_encoding(ds, compression="lz4")
    assert "compression" not in enc["sensor_fault"] and "compression" not in enc["fault_time"]
    assert enc["tension"]["compression"] == "blosc_lz4"
    p = write_netcdf(ds, tmp_path / "small.nc", compression="lz4")
    with xr.open_dataset(p) as back:
        for name in ds.data_vars:
            np.testing.assert_array_equal(back[name].values, ds[name].values)
    f, _, _ = _filters(p)
    assert f.get("blosc") not in (None, False)
    assert ds["sensor_fault"].nbytes < BLOSC_MIN_BYTES <= enc["tension"]["chunksizes"][0] * 8
