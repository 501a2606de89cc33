"""The service's history: rolling netCDF files in the estimate layout.

Each file is an estimate as :meth:`chaintension.observe.estimator.EstimateResult.to_xarray`
lays it out, appended block by block (:class:`chaintension.io.ncappend.TimeAppender`), so
``evaluate``, ``plot``, xarray and any netCDF reader take it as it is. A new file starts
every ``roll`` s of stream or once a file reaches ``max_bytes``; files are named by the
wall-clock time (UTC) of their first sample, ``estimate-YYYYmmddTHHMMSSZ-NNNN.nc``.

While a file is written it is ``<name>.nc.partial``, flushed to disk at least every
``flush`` s of wall time; it is renamed to ``<name>.nc`` when closed (a roll, the end of
the stream, SIGTERM). After a crash the ``.partial`` file holds everything up to the last
flush and :func:`recover` makes it a normal file. Closed files older than ``retention`` s
are deleted when a new file starts.

Resolution: with ``every = N > 1`` (``[monitor] history_rate``) each group of ``N``
consecutive samples is stored as one row, the group's mean (its time the group's mean
time; a reading counts as measured only where it was in every sample of the group; the
residual's mean over the samples that have one). The service's alarms still run on every
sample; the history is for review, and the estimate's band (20 Hz, see
:mod:`chaintension.simulation.band`) survives a 100 Hz history, which is a tenth of a
1 kHz one: on face-300 22.6 MB of compressed file a second of stream at 1 kHz (81 GB an
hour), where a full resolution history on a disk that holds the retention is seldom what
a mine wants. A group still open when the file closes (roll, end, SIGTERM) is written as
a shorter group: nothing is lost.
"""

from __future__ import annotations

import dataclasses
import os
import time as _time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import xarray as xr

from ..errors import DataError
from ..io.ncappend import TimeAppender
from ..observe.estimator import EstimateResult

__all__ = ["RollingHistory", "history_every", "recover", "history_files", "row_bytes"]

PATTERN = "estimate-*.nc"


def _values(res: EstimateResult) -> dict:
    """The time-dependent variables of an estimate block, as the file stores them."""
    return {"time": res.time, "tension": res.tension, "tension_std": res.tension_std,
            "residual": res.residual, "measured": res.measured.astype(np.int8),
            "speed": res.speed, "pretension": res.pretension,
            "resistance_factor": res.resistance}


def row_bytes(n_points: int, n_outputs: int) -> int:
    """Bytes of one history row before compression (pure): time, tension and 1 sigma at
    ``n_points`` contact points, the residual (float) and the measured flag (int8) of
    ``n_outputs`` sensors, two speeds, the pretension and two resistances, as
    :func:`_values` stores them."""
    return 8 * (1 + 2 * n_points + n_outputs + 2 + 1 + 2) + n_outputs


def history_every(cfg) -> int:
    """Samples per history row of a configuration (``[monitor] history_rate``; pure)."""
    rate = cfg.monitor.history_rate
    return 1 if rate <= 0 else max(1, round(cfg.sensors.rate / rate))


class RollingHistory:
    """Estimate blocks into rolling netCDF files.

    Parameters
    ----------
    directory : str or Path
    roll : float, s of stream
    max_bytes : float
    retention : float, s
    flush : float, s of wall time
    every : int
        Samples per stored row (their mean; 1: every sample).
    clock : callable
        Wall clock (``time.time``), for tests.
    """

    def __init__(self, directory: str | Path, *, roll: float = 3600.0,
                 max_bytes: float = 1e9, retention: float = 7 * 86400.0, flush: float = 1.0,
                 every: int = 1, clock=_time.time) -> None:
        if int(every) != every or every < 1:
            raise DataError(f"history: every = {every!r}: expected a whole number of samples "
                            ">= 1")
        self.directory = Path(directory)
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise DataError(f"history directory {str(self.directory)!r}: "
                            f"{exc.strerror or exc}") from None
        self.roll, self.max_bytes = float(roll), float(max_bytes)
        self.retention, self.flush_every = float(retention), float(flush)
        self._clock = clock
        self._out: TimeAppender | None = None
        self._t_first = 0.0
        self._last_flush = 0.0
        self._seq = 0
        self._row_bytes = 0
        self.closed: list[Path] = []
        self._final: dict = {}
        self.every = int(every)
        #: attributes every new file carries beside the estimate's (the live service's
        #: calibrated estimator says so here)
        self.attrs: dict = {}
        self._pending: EstimateResult | None = None  # the samples of an open group

    @property
    def current(self) -> Path | None:
        """The file being written (its ``.partial`` path), if any."""
        return None if self._out is None else self._out.partial

    def append(self, res: EstimateResult) -> None:
        """Write an estimate block (its groups' means with ``every > 1``); roll, flush and
        prune as the settings say."""
        if res.time.size == 0:
            return
        if self.every > 1:
            res = self._group(res)
            if res is None:
                return
        self._write(res)

    def _group(self, res: EstimateResult) -> EstimateResult | None:
        """The means of the whole groups of the open samples and ``res``; the rest wait."""
        if self._pending is not None:
            res = _concat(self._pending, res)
        whole = res.time.size // self.every * self.every
        self._pending = _rows(res, slice(whole, None)) if whole < res.time.size else None
        return _means(_rows(res, slice(0, whole)), self.every) if whole else None

    def _write(self, res: EstimateResult) -> None:
        if self._out is not None and (
                res.time[-1] - self._t_first >= self.roll
                or self._out.samples * self._row_bytes >= self.max_bytes):
            self._close_file()  # an open group's samples are later than ``res``: they wait
        now = self._clock()
        if self._out is None:
            self._seq += 1
            stamp = datetime.fromtimestamp(now, UTC).strftime("%Y%m%dT%H%M%SZ")
            self._out = TimeAppender(self.directory / f"estimate-{stamp}-{self._seq:04d}.nc")
            ds = res.to_xarray()
            ds.attrs["history_samples_per_row"] = self.every
            ds.attrs.update(self.attrs)
            self._out.append(ds)
            self._t_first = float(res.time[0])
            self._row_bytes = sum(np.asarray(v[:1]).nbytes for v in _values(res).values())
            self._last_flush = -np.inf
            self._prune(now)
        else:
            self._out.append_values(_values(res))
        self._final = {"sensor_fault": res.sensor_fault.astype(np.int8),
                       "fault_time": res.fault_time}
        if now - self._last_flush >= self.flush_every:
            self._out.flush()
            self._last_flush = now

    def close(self) -> Path | None:
        """Close the current file (renamed from ``.partial``), with a group still open
        written as a shorter one; returns its path."""
        if self._pending is not None:
            pending, self._pending = self._pending, None
            self._write(_means(pending, pending.time.size))
        return self._close_file()

    def _close_file(self) -> Path | None:
        if self._out is None:
            return None
        path = self._out.close(final=self._final, attrs={"history_closed": 1})
        self._out = None
        self.closed.append(path)
        return path

    def _prune(self, now: float) -> None:
        for p in history_files(self.directory):
            try:
                if now - p.stat().st_mtime > self.retention:
                    p.unlink()
            except OSError:  # another process pruned it first
                pass


_SERIES = ("time", "tension", "tension_std", "residual", "measured", "speed", "pretension",
           "resistance")


def _rows(res: EstimateResult, rows: slice) -> EstimateResult:
    return dataclasses.replace(res, **{k: getattr(res, k)[rows] for k in _SERIES})


def _concat(a: EstimateResult, b: EstimateResult) -> EstimateResult:
    return dataclasses.replace(b, **{k: np.concatenate([getattr(a, k), getattr(b, k)])
                                     for k in _SERIES})


def _means(res: EstimateResult, n: int) -> EstimateResult:
    """Each group of ``n`` rows of ``res`` (a whole number of them) as its mean row."""
    def mean(x):
        return x.reshape(-1, n, *x.shape[1:]).mean(axis=1)

    groups = res.time.size // n
    resid = res.residual.reshape(groups, n, -1)
    count = np.isfinite(resid).sum(axis=1)
    with np.errstate(invalid="ignore"):
        resid = np.where(count > 0, np.nansum(resid, axis=1) / np.maximum(count, 1), np.nan)
    return dataclasses.replace(
        res, time=mean(res.time), tension=mean(res.tension),
        tension_std=mean(res.tension_std), residual=resid,
        measured=res.measured.reshape(groups, n, -1).all(axis=1), speed=mean(res.speed),
        pretension=mean(res.pretension), resistance=mean(res.resistance))


def history_files(directory: str | Path) -> list[Path]:
    """The closed history files of a directory, oldest first."""
    return sorted(Path(directory).glob(PATTERN))


def recover(partial: str | Path) -> Path:
    """Make a ``.partial`` history file left by a crash a normal file; returns its path.

    Everything flushed before the crash is kept (the file is read back to check it).

    Raises
    ------
    DataError
        If the file is not a ``.partial`` file or cannot be read.
    """
    p = Path(partial)
    if p.suffix != ".partial" or not p.exists():
        raise DataError(f"{str(p)!r}: expected an existing <name>.nc.partial history file")
    try:
        with xr.open_dataset(p, engine="netcdf4") as ds:
            n = int(ds.sizes["time"])
    except (OSError, ValueError, KeyError) as exc:
        raise DataError(f"{str(p)!r}: cannot be read ({exc})".splitlines()[0]) from None
    if n == 0:
        raise DataError(f"{str(p)!r}: no samples were flushed")
    out = p.with_suffix("")
    os.replace(p, out)
    return out
