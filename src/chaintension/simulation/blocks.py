"""Simulation block by block: memory bounded by the block, whatever the duration.

:func:`chaintension.simulation.run.simulate` keeps every sample in memory: ``3 n`` numbers per
sample (states and tensions), 0.38 GB per simulated second for a 16,000-element loop at
1 kHz, so a minute of a long face does not fit in this machine's memory at all. Here the
run is cut into blocks of samples (:func:`chaintension.simulation.integrate.integrate_blocks`); each
block's outputs go to a sink and are dropped:

- :func:`simulate_blocks` yields :class:`SimulationBlock` objects, for callers that reduce
  the run as it goes (peaks, spectra, a live display);
- :class:`ResultWriter` appends blocks to a netCDF result file of exactly the layout of
  :meth:`chaintension.simulation.run.SimulationResult.write`, the time dimension unlimited;
- :func:`simulate_to_file` does both, and is what ``chaintension simulate`` runs.

Blocks are small (:func:`block_samples`, about 8 MB of states each): buffers of that
size are recycled by the allocator instead of being mapped fresh from the system. Fresh
memory has a cost of its own: about 0.3 s per GB of page faults here, and up to 3 s per
GB where the kernel compacts memory for NumPy's huge-page advice
(:mod:`chaintension.memory`).
"""

from __future__ import annotations

import time as _time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..io.ncappend import TimeAppender
from ..model.chain import ChainModel
from .integrate import integrate_blocks
from .plants import PlantOutputs, TorqueSchedule, make_plant
from .run import result_dataset, sample_times

__all__ = ["PRECISIONS", "SimulationBlock", "simulate_blocks", "block_samples", "ResultWriter",
           "StreamSummary", "simulate_to_file"]

#: Storage of the time series in a streamed file: ``single`` halves the file (float32:
#: 24-bit mantissa, 0.13 N at 2 MN) where storage, not the simulation, sets the pace.
PRECISIONS = {"double": "float64", "single": "float32"}

#: Bytes of states per block aimed at by :func:`block_samples`.
BLOCK_BYTES = 8_000_000


def block_samples(n_states: int, *, budget: int = BLOCK_BYTES) -> int:
    """Samples per block so that a block's states take about ``budget`` bytes (>= 1)."""
    return max(1, int(budget // (8 * max(1, n_states))))


@dataclass(frozen=True, eq=False)
class SimulationBlock:
    """Consecutive samples of a run.

    Attributes
    ----------
    start : int
        Index of the block's first sample in the run.
    time : ndarray, shape (b,), s
    outputs : PlantOutputs
        As in :class:`chaintension.simulation.run.SimulationResult`, ``b`` samples.
    states : ndarray, shape (b, n_states)
    extras : dict
        Plant-specific ``(time, joint)`` outputs, ``name -> (array, units)``.

    The arrays may share memory with the next block's: copy what you keep.
    """

    start: int
    time: np.ndarray
    outputs: PlantOutputs
    states: np.ndarray
    extras: dict = field(default_factory=dict)


def simulate_blocks(model: ChainModel, *, duration: float, plant: str = "lumped",
                    solver: str | None = None, sample_rate: float = 1000.0,
                    step: float | None = None, torque: TorqueSchedule | None = None,
                    z0: np.ndarray | None = None, rtol: float = 1e-6,
                    progress: bool = False,
                    block: int | None = None) -> Iterator[SimulationBlock]:
    """Simulate as :func:`chaintension.simulation.run.simulate` does, a block at a time.

    Parameters
    ----------
    model, duration, plant, solver, sample_rate, step, torque, z0, rtol, progress
        As :func:`chaintension.simulation.run.simulate`.
    block : int, optional
        Samples per block (default :func:`block_samples`).

    Returns
    -------
    iterator of SimulationBlock
        Covering the sample times ``0, 1/rate, ..., duration`` once, in order; the
        concatenated blocks equal :func:`~chaintension.simulation.run.simulate`'s result (to
        rounding; the implicit solvers restart their step control at each block).

    Raises
    ------
    SimulationError
        On bad arguments, at the call (before the first block).
    """
    p = make_plant(plant, model, torque=torque)
    times = sample_times(duration, sample_rate)
    block = block_samples(p.n_states) if block is None else block
    parts = integrate_blocks(p, times, solver=solver or "rk4", z0=z0, step=step, rtol=rtol,
                             progress=progress, block=block)
    extra = getattr(p, "extra_outputs", None)

    def blocks():
        for a0, states in parts:
            tb = times[a0:a0 + states.shape[0]]
            yield SimulationBlock(start=a0, time=tb, outputs=p.outputs(tb, states),
                                  states=states,
                                  extras=extra(tb, states) if extra is not None else {})

    return blocks()


class ResultWriter:
    """Append :class:`SimulationBlock` objects to a netCDF result file.

    The file has the layout of :meth:`chaintension.simulation.run.SimulationResult.write` (the
    first block is written through the same :func:`~chaintension.simulation.run.result_dataset`,
    the time dimension unlimited; :class:`chaintension.io.ncappend.TimeAppender`) and reads
    back with :func:`~chaintension.simulation.run.read_result`. The path is checked and
    locked when the writer is made (:class:`chaintension.io.output.AtomicOutput`), before
    any work; data go to a unique ``<path>.<id>.partial`` (:attr:`partial`) and the file
    is renamed to ``path`` by :meth:`close`: a run that fails leaves the samples written
    so far in the partial file and no file that looks complete.

    Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, path: str | Path, model: ChainModel, *, plant: str, solver: str,
                 precision: str = "double", inputs=(), compression: str = "zlib"):
        if precision not in PRECISIONS:
            raise DataError(f"precision = {precision!r}: expected one of "
                            f"{', '.join(PRECISIONS)}")
        self.precision = precision
        self.model = model
        self.plant, self.solver = plant, solver
        self._out = TimeAppender(path, series_dtype=PRECISIONS[precision], inputs=inputs,
                                 compression=compression)
        self._path = self._out.path
        self._started = False
        self._tmax = self._tmin = None
        self._t0 = _time.perf_counter()

    @property
    def path(self) -> Path:
        return self._path

    @property
    def partial(self) -> Path:
        """Where the samples go until :meth:`close`."""
        return self._out.partial

    @property
    def samples(self) -> int:
        return self._out.samples

    def __enter__(self) -> ResultWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abandon()

    def abandon(self) -> None:
        """Stop writing after a failure: the samples so far stay in :attr:`partial`."""
        self._out.abandon()

    def append(self, blk: SimulationBlock) -> None:
        """Write one block's samples after those already written."""
        o = blk.outputs
        if not self._started:
            ds = result_dataset(self.model, blk.time, o, blk.extras, plant=self.plant,
                                solver=self.solver, wall_time=np.nan)
            self._out.append(ds)
            self._started = True
        else:
            values = {"time": blk.time, "tension": o.tension, "velocity": o.velocity,
                      "speed": o.speed, "torque": o.torque}
            values.update({name: v for name, (v, _units) in blk.extras.items()})
            self._out.append_values(values)
        if o.tension.shape[0]:
            hi, lo = o.tension.max(axis=0), o.tension.min(axis=0)
            self._tmax = hi if self._tmax is None else np.maximum(self._tmax, hi)
            self._tmin = lo if self._tmin is None else np.minimum(self._tmin, lo)

    @property
    def tension_max(self) -> np.ndarray | None:
        """Highest tension of each contact point so far, shape (n,), N (None before data)."""
        return self._tmax

    @property
    def tension_min(self) -> np.ndarray | None:
        """Lowest tension of each contact point so far, shape (n,), N (None before data)."""
        return self._tmin

    def close(self, wall_time: float | None = None) -> Path:
        """Finish the file (envelope, wall time) and move it to ``path``; returns ``path``.

        ``wall_time`` (s) goes to the ``wall_time_s`` attribute; default: the time since
        the writer was made.

        Raises
        ------
        DataError
            If no block was written.
        """
        if not self._started:
            self._out.abandon()
            raise DataError(f"{str(self._path)!r}: no samples were written")
        if wall_time is None:
            wall_time = _time.perf_counter() - self._t0
        return self._out.close(final={"tension_max": self._tmax, "tension_min": self._tmin},
                               attrs={"wall_time_s": float(wall_time)})


@dataclass(frozen=True)
class StreamSummary:
    """What :func:`simulate_to_file` did.

    Attributes
    ----------
    path : Path
    samples : int
    n_contact_points : int
    solver : str
    wall_time : float, s
        Simulation and writing together.
    tension_max, tension_min : ndarray, shape (n,), N
        The tension envelope of every contact point over the run.
    """

    path: Path
    samples: int
    n_contact_points: int
    solver: str
    wall_time: float
    tension_max: np.ndarray
    tension_min: np.ndarray


def simulate_to_file(model: ChainModel, path: str | Path, *, duration: float,
                     plant: str = "lumped", solver: str | None = None,
                     sample_rate: float = 1000.0, step: float | None = None,
                     torque: TorqueSchedule | None = None, z0: np.ndarray | None = None,
                     rtol: float = 1e-6, progress: bool = False,
                     block: int | None = None, precision: str = "double",
                     inputs=(), compression: str = "zlib") -> StreamSummary:
    """Simulate block by block straight into a netCDF result file.

    Arguments as :func:`simulate_blocks`, ``precision`` (a key of :data:`PRECISIONS`)
    for the stored time series, ``inputs`` (files the caller read, refused as ``path``)
    and ``compression`` (a key of :data:`chaintension.io.ncappend.COMPRESSIONS`). Memory
    stays about that of one block whatever the duration; the file holds every sample.

    Returns
    -------
    StreamSummary

    Raises
    ------
    SimulationError
        On bad arguments (no file is written) or a failed solve (the samples so far are
        left in the writer's partial file).
    OutputError
        When ``path`` cannot be written: before the run (a folder, read-only, being
        written by another run) or during it (a full disk).
    DataError
        On an unknown ``precision``.
    """
    solver = solver or "rk4"
    t0 = _time.perf_counter()
    if precision not in PRECISIONS:
        raise DataError(f"precision = {precision!r}: expected one of {', '.join(PRECISIONS)}")
    # the output first (a read-only folder is known in a millisecond; setting up the
    # integrator can take seconds); a bad argument then leaves no file
    writer = ResultWriter(path, model, plant=plant, solver=solver, precision=precision,
                          inputs=inputs, compression=compression)
    try:
        blocks = simulate_blocks(model, duration=duration, plant=plant, solver=solver,
                                 sample_rate=sample_rate, step=step, torque=torque, z0=z0,
                                 rtol=rtol, progress=progress, block=block)
        for blk in blocks:
            writer.append(blk)
    except BaseException:
        writer.abandon()
        raise
    wall = _time.perf_counter() - t0
    out = writer.close(wall_time=wall)
    return StreamSummary(path=out, samples=writer.samples, n_contact_points=model.n,
                         solver=solver, wall_time=wall, tension_max=writer.tension_max,
                         tension_min=writer.tension_min)
