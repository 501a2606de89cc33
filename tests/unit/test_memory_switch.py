"""The in-memory estimate's memory, counted before it runs (``observe.streaming.in_memory_bytes``)
against what it really uses (``tracemalloc``): the command line goes block by block beyond
1 GB of it, so the count must not fall short of the use."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from chaintension.io.sensors import SensorData, equal_interval_layout
from chaintension.observe import design_observer
from chaintension.observe.estimator import estimate
from chaintension.observe.resolution import to_full_resolution
from chaintension.observe.streaming import in_memory_bytes


def _data(model, layout, samples: int, drop: float) -> SensorData:
    ss = model.steady_state()
    rng = np.random.default_rng(0)
    t = np.arange(samples) / layout.rate
    ten = ss.tension[list(layout.points)] * (1 + 0.01 * rng.standard_normal((samples, layout.q)))
    if drop:
        ten[rng.random(ten.shape) < drop] = np.nan
    spd = ss.sprocket_speed + 0.001 * rng.standard_normal((samples, 2))
    return SensorData(time=t, points=np.array(layout.points), tension=ten, speed=spd,
                      torque=np.tile(ss.torque, (samples, 1)))


def _peak(design, data, full, path) -> int:
    tracemalloc.start()
    try:
        ds = estimate(design, data).to_xarray()
        if design.system.model.table.I0 != 1:
            ds = to_full_resolution(ds, full)
        ds.to_netcdf(path, engine="netcdf4")
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize(("i0", "drop"), [(1, 0.0), (4, 0.0), (4, 0.1)])
def test_count_covers_what_is_used(full, tmp_path, i0: int, drop: float) -> None:
    model = full.lumped(i0)
    layout = equal_interval_layout(model, 8, full.config.sensors)
    design = design_observer(model, layout, method="kalman-tv" if drop else "kalman")
    a, b = 1000, 3000
    used = (_peak(design, _data(full, layout, b, drop), full, tmp_path / "b.nc")
            - _peak(design, _data(full, layout, a, drop), full, tmp_path / "a.nc")) / (b - a)
    counted = in_memory_bytes(design, 1, full.n)
    assert used <= counted <= 2.0 * used, (used, counted)
    assert counted > 16 * full.n  # the old count
