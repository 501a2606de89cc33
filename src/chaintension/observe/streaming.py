"""Estimation block by block: records longer than memory.

An estimate holds two numbers per contact point and sample (tension and its 1-sigma): for
a 300 m face (3950 points) at 1 kHz, 63 MB per second of record, 3.8 GB per minute. Here
one :class:`chaintension.observe.estimator.Estimator` runs over the record a block of rows at a
time (:func:`estimate_blocks`; its state carries over, so the numbers are those of one
pass) and :func:`estimate_to_file` appends each block to the estimate file
(:class:`chaintension.io.ncappend.TimeAppender`), in the layout of
:meth:`chaintension.observe.estimator.EstimateResult.to_xarray`. Memory is that of one block.

Every row goes through the sample-by-sample estimator (the vectorised path of
:func:`chaintension.observe.estimator.estimate` needs the whole record), so it is slower than the
in-memory estimate of a complete record: on face-300 (modal observer, q = 16), 3.1-4.6x
real time written to a file against 8-17x in memory
(``benchmarks/face_tuning_and_gaps.py``).
"""

from __future__ import annotations

import time as _time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError, plain
from ..io.ncappend import TimeAppender
from ..io.sensor_table import SensorData
from ..model.chain import ChainModel
from .band_regimes import BAND_REGIME_ATTRS
from .design import ObserverDesign
from .estimator import EstimateResult, Estimator, FaultSettings, _check_data, run_rows

__all__ = ["estimate_blocks", "estimate_to_file", "EstimateSummary", "block_rows",
           "STREAM_ABOVE_BYTES", "in_memory_bytes"]

#: Estimates larger than this in memory (tension and 1-sigma) are made block by block by
#: the command line.
STREAM_ABOVE_BYTES = 1_000_000_000


def in_memory_bytes(design: ObserverDesign, samples: int, n_out: int) -> int:
    """Peak memory (bytes) of estimating ``samples`` samples in memory and writing them as
    netCDF (:func:`~chaintension.observe.estimator.estimate`, ``to_xarray``, the full
    resolution at ``n_out`` contact points, ``to_netcdf``), what the command line compares
    with :data:`STREAM_ABOVE_BYTES` to go block by block instead.

    Per sample, in float64: three state vectors (priors, posteriors and the filter's input
    term, ``3 N``), the tension and its 1-sigma at the observer's points (``2 n_obs``) and
    at every contact point (``2 n_out``, the dataset written), and about six numbers per
    measurement (residuals, used flags, innovations). Measured with ``tracemalloc`` on the
    paper preset (``tests/unit/test_memory_switch.py``): 12.06 kB per sample at I0 = 1
    (this counts 12.21 kB), 3.9 kB at I0 = 4 (counted 5.3 kB), 8.6 kB with 10 % of the
    samples missing (the time-varying filter, I0 = 1; counted 12.21 kB); the count it replaces,
    16 bytes per contact point, said 2.3 kB.
    """
    s = design.system
    n_obs = s.tension_rows.shape[0]
    per_sample = 8 * (3 * s.n_states + 2 * n_obs + 2 * n_out + 6 * s.n_outputs)
    return int(per_sample) * int(samples)


def block_rows(n_points: int, *, budget: int = 8_000_000) -> int:
    """Rows per block so that a block's tensions take about ``budget`` bytes (>= 1)."""
    return max(1, int(budget // (8 * max(1, n_points))))


def estimate_blocks(design: ObserverDesign, data: SensorData, *,
                    faults: FaultSettings | None = None, block: int | None = None,
                    progress: bool = False) -> Iterator[EstimateResult]:
    """Estimate over ``data`` a block of rows at a time.

    Yields
    ------
    EstimateResult
        For consecutive blocks of rows, covering the record once, in order; their
        concatenation is the estimate of the whole record (``sensor_fault`` and
        ``fault_time`` as at the end of each block).

    Raises
    ------
    DataError
        If the data do not match the design or ``block < 1`` (at the call).
    """
    _check_data(design, data)
    n = data.time.size
    block = block_rows(design.system.model.n) if block is None else block
    if not (isinstance(block, (int, np.integer)) and block >= 1):
        raise DataError(f"block = {plain(block)}: expected a number of rows >= 1")
    est = Estimator(design, faults=faults)

    def blocks():
        from tqdm.auto import tqdm

        with tqdm(total=n, disable=not progress, delay=2.0, mininterval=1.0,
                  desc=f"estimate/{design.name}", unit="sample") as bar:
            for a in range(0, n, block):
                yield run_rows(est, data, a, min(n, a + block), bar=bar)

    return blocks()


@dataclass(frozen=True)
class EstimateSummary:
    """What :func:`estimate_to_file` did.

    Attributes
    ----------
    path : Path
    samples, n_contact_points : int
    run_s : float
        Wall time of the estimation and writing, s.
    realtime_factor : float
        Seconds of record per second of wall time.
    sensor_fault : ndarray of bool, (p,)
    names : tuple of str
        The observer's measurement names.
    """

    path: Path
    samples: int
    n_contact_points: int
    run_s: float
    realtime_factor: float
    sensor_fault: np.ndarray
    names: tuple[str, ...]


def estimate_to_file(design: ObserverDesign, data: SensorData, path: str | Path, *,
                     faults: FaultSettings | None = None, block: int | None = None,
                     full: ChainModel | None = None, progress: bool = False,
                     inputs=(), compression: str = "zlib", band=None) -> EstimateSummary:
    """Estimate block by block straight into a netCDF estimate file.

    Parameters
    ----------
    design, data, faults, block, progress
        As :func:`estimate_blocks`.
    path : str or Path
    full : ChainModel, optional
        Carry a lumped observer's estimate to every link of this model
        (:func:`chaintension.observe.resolution.to_full_resolution`) before writing.
    inputs : iterable of path-like
        Files the caller read (the sensor table), refused as ``path``.
    compression : str
        A key of :data:`chaintension.io.ncappend.COMPRESSIONS`.
    band : RegimeBand, optional
        Calibrate each block's 1 sigma with this band
        (:meth:`chaintension.observe.band_regimes.RegimeBand.stream`: the same numbers as
        the whole record at once); the file gets its ``band_*`` attributes and
        ``band_regime`` (1 in the break-away) per sample.

    Returns
    -------
    EstimateSummary

    Raises
    ------
    OutputError
        ``path`` cannot be written: at the call (before any estimation) or on a full disk.
    """
    from .resolution import to_full_resolution

    t0 = _time.perf_counter()
    blocks = estimate_blocks(design, data, faults=faults, block=block, progress=progress)
    out = TimeAppender(path, inputs=inputs, compression=compression)
    last = None
    stream = None if band is None else band.stream()
    try:
        for res in blocks:
            brk = None
            if stream is not None:
                res, brk = stream.apply(res)
            ds = res.to_xarray()
            if brk is not None:
                ds["band_regime"] = ("time", brk.astype(np.int8), BAND_REGIME_ATTRS)
            out.append(ds if full is None else to_full_resolution(ds, full))
            last = res
    except BaseException:
        out.abandon()
        raise
    run_s = _time.perf_counter() - t0
    span = float(data.time[-1] - data.time[0]) + design.system.dt
    rt = span / max(run_s, 1e-12)
    p = out.close(final={"sensor_fault": last.sensor_fault.astype(np.int8),
                         "fault_time": last.fault_time},
                  attrs={"run_s": float(run_s), "realtime_factor": float(rt),
                         **({} if band is None else band.attrs())})
    n_points = full.n if full is not None else design.system.model.n
    return EstimateSummary(path=p, samples=out.samples, n_contact_points=n_points,
                           run_s=run_s, realtime_factor=rt,
                           sensor_fault=last.sensor_fault.copy(),
                           names=tuple(design.system.names))
