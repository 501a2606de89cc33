"""Sensor data synthesized from simulations: a result sampled at a layout's points and
rate, with the layout's noise (whole, :func:`synthesize`, or block by block,
:func:`synthesize_blocks`).

The layouts are in :mod:`.layout`, the tables (:class:`SensorData`, reading and writing) in
:mod:`.sensor_table`; their names stay importable from here as before.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from ..errors import DataError, plain
from .layout import SensorLayout, equal_interval_layout, equal_interval_points, layout_from_config
from .sensor_table import (
    ANGLE_COLUMNS,
    SPEED_COLUMNS,
    TORQUE_COLUMNS,
    SensorData,
    SensorTableWriter,
    read_sensor_table,
    sensor_data_from_frame,
    write_sensor_table,
)

__all__ = ["synthesize", "synthesize_blocks", "SYNTH_BLOCK_ROWS",
           # re-exported from .layout and .sensor_table
           "SensorLayout", "SensorData", "equal_interval_points", "equal_interval_layout",
           "layout_from_config", "read_sensor_table", "sensor_data_from_frame",
           "write_sensor_table", "SensorTableWriter", "SPEED_COLUMNS", "TORQUE_COLUMNS",
           "ANGLE_COLUMNS"]


#: Output rows per block of :func:`synthesize_blocks` (and of the ``sensors`` command).
SYNTH_BLOCK_ROWS = 65_536


def synthesize_blocks(ds, layout: SensorLayout, *, rng: np.random.Generator | None = None,
                      torque_noise: float = 0.0, drop: float = 0.0,
                      block: int = SYNTH_BLOCK_ROWS) -> Iterator[SensorData]:
    """Sensor data from a simulation result, a block of rows at a time.

    Memory is one block's whatever the run's length when ``ds`` is opened lazily
    (:func:`chaintension.simulation.run.open_result`): only the sensors' columns of the
    samples a block needs are read. The concatenated blocks do not depend on ``block``
    (each noise has its own stream, spawned from ``rng``) and equal :func:`synthesize`.

    Parameters
    ----------
    ds : xarray.Dataset
        A simulation result (``tension``, ``speed``, ``torque`` over ``time``).
    layout : SensorLayout
        Points in the simulation's contact-point numbering; sampled at ``layout.rate``
        (linear interpolation when the simulation's grid differs).
    rng : numpy.random.Generator, optional
        Source of the noise; default ``numpy.random.default_rng(0)`` (the same data on
        every call).
    torque_noise : float
        1-sigma noise of the torque readings as a fraction of the reading (>= 0).
    drop : float
        Fraction of tension and speed samples made missing (NaN) at random, in [0, 1).
    block : int
        Output rows per block (>= 1).

    Yields
    ------
    SensorData
        Consecutive blocks of rows.

    Raises
    ------
    DataError
        A negative noise, ``drop`` outside [0, 1), ``block < 1`` or a sensor outside the
        loop (at the call).
    """
    if rng is None:
        rng = np.random.default_rng(0)
    if not (np.isfinite(torque_noise) and torque_noise >= 0):
        raise DataError(f"torque noise = {float(torque_noise):g}: expected a fraction >= 0")
    if not (np.isfinite(drop) and 0 <= drop < 1):
        raise DataError(f"drop = {float(drop):g}: expected a fraction in [0, 1)")
    if isinstance(block, bool) or not isinstance(block, (int, np.integer)) or block < 1:
        raise DataError(f"block = {plain(block)}: expected a number of rows >= 1")
    n = ds.sizes["contact_point"]
    layout.check_loop(n)
    t_sim = np.asarray(ds["time"].values, dtype=float)
    if t_sim.size == 0:
        raise DataError("the simulation has no samples")
    duration = t_sim[-1] - t_sim[0]
    count = int(np.floor(duration * layout.rate + 1e-9)) + 1
    t = t_sim[0] + np.arange(count) / layout.rate
    same = t.size == t_sim.size and np.allclose(t, t_sim)
    pts = list(layout.points)
    g_tension, g_speed, g_torque, g_drop_t, g_drop_s = rng.spawn(5)

    def read(name, i0, i1, cols=None):
        v = ds[name].isel(time=slice(i0, i1))
        if cols is not None:
            v = v.isel(contact_point=cols)
        return np.asarray(v.values, dtype=float)

    def blocks():
        for a in range(0, count, block):
            b = min(count, a + block)
            tb = t[a:b]
            if same:
                i0, i1 = a, b
            else:
                i0 = max(int(np.searchsorted(t_sim, tb[0], side="right")) - 1, 0)
                i1 = min(int(np.searchsorted(t_sim, tb[-1], side="left")) + 1, t_sim.size)
            ts = t_sim[i0:i1]

            def resample(x: np.ndarray, tb=tb, ts=ts) -> np.ndarray:
                if same:
                    return x
                return np.column_stack([np.interp(tb, ts, x[:, j]) for j in range(x.shape[1])])

            tension = resample(read("tension", i0, i1, pts))
            speed = resample(read("speed", i0, i1))
            torque = resample(read("torque", i0, i1))
            tension = tension * (1 + layout.tension_noise
                                 * g_tension.standard_normal(tension.shape))
            speed = speed + layout.speed_noise * g_speed.standard_normal(speed.shape)
            torque = torque * (1 + torque_noise * g_torque.standard_normal(torque.shape))
            if drop > 0:
                tension[g_drop_t.random(tension.shape) < drop] = np.nan
                speed[g_drop_s.random(speed.shape) < drop] = np.nan
            yield SensorData(time=tb.copy(), points=np.array(pts), tension=tension,
                             speed=speed, torque=torque)

    return blocks()


def synthesize(ds, layout: SensorLayout, *, rng: np.random.Generator | None = None,
               torque_noise: float = 0.0, drop: float = 0.0) -> SensorData:
    """Sensor data from a simulation result, with the layout's noise: the whole record of
    :func:`synthesize_blocks` (same arguments) in one :class:`SensorData`.

    Examples
    --------
    >>> import numpy as np
    >>> import chaintension as ct
    >>> cfg = ct.load_preset("paper")
    >>> truth = ct.simulate(ct.build_model(cfg), duration=0.01).to_xarray()
    >>> data = ct.synthesize(truth, ct.layout_from_config(cfg), rng=np.random.default_rng(1))
    >>> data.tension.shape
    (11, 8)
    """
    parts = list(synthesize_blocks(ds, layout, rng=rng, torque_noise=torque_noise, drop=drop,
                                   block=max(1, 1 << 62)))
    return parts[0]
