"""Play back history files (the estimate layout) in the page's views.

The monitor's history is a folder of netCDF files in the estimate layout
(:meth:`chaintension.observe.EstimateResult.to_xarray`); so is any ``chaintension estimate``
output. :func:`history_files` lists the files of a folder with their time spans, and
:func:`window_samples` yields the samples of a time window at a given frame interval,
reading one file at a time (lazily, through xarray), so memory is one frame's.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from ..errors import DataError
from .frames import Sample

__all__ = ["HistoryFile", "history_files", "window_samples"]


@dataclass(frozen=True)
class HistoryFile:
    """One history file and the time span it covers (s)."""

    path: Path
    start: float
    end: float

    def to_json(self) -> dict:
        return {"name": self.path.name, "start": self.start, "end": self.end}


def history_files(folder: str | Path) -> list[HistoryFile]:
    """The estimate files of ``folder`` (``*.nc``, not ``*.partial``), by start time.

    Raises
    ------
    DataError
        When the folder does not exist.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(f"history folder {str(folder)!r} does not exist")
    out = []
    for p in sorted(folder.glob("*.nc")):
        try:
            with NC_LOCK, xr.open_dataset(p, engine="netcdf4") as ds:
                if "tension" not in ds or ds.sizes.get("time", 0) == 0:
                    continue
                t = ds["time"].values
                out.append(HistoryFile(path=p, start=float(t[0]), end=float(t[-1])))
        except (OSError, ValueError):
            continue  # a file being written or damaged: not offered for playback
    return sorted(out, key=lambda f: f.start)


#: Samples read from a file at once during playback (memory: this many rows of the face).
READ_ROWS = 64

#: netCDF/HDF5 is not thread-safe: every read of a history file here holds this lock, and
#: no file is held open between batches (a playback may stop at any await).
NC_LOCK = threading.Lock()


def _read_rows(path: Path, rows: np.ndarray) -> list[Sample]:
    """The samples at ``rows`` of one file, read and closed at once."""
    with NC_LOCK, xr.open_dataset(path, engine="netcdf4") as ds:
        faults = {}
        if "sensor_fault" in ds and "sensor" in ds.coords:
            faults = {str(n): bool(v) for n, v in zip(ds["sensor"].values,
                                                       ds["sensor_fault"].values)}
        part = ds.isel(time=rows)
        n = ds.sizes["contact_point"]
        t = np.array(part["time"].values)
        ten = np.array(part["tension"].values)
        std = (np.array(part["tension_std"].values) if "tension_std" in ds
               else np.zeros((rows.size, n)))
        extra = {name: np.array(part[name].values)
                 for name in ("speed", "torque", "resistance_factor", "pretension")
                 if name in ds}

    def pair(name: str, j: int) -> tuple | None:
        return tuple(float(v) for v in extra[name][j]) if name in extra else None

    return [Sample(time=float(t[j]), tension=ten[j], tension_std=std[j], sensor_fault=faults,
                   speed=pair("speed", j), torque=pair("torque", j),
                   pretension=(float(extra["pretension"][j]) if "pretension" in extra
                               else None),
                   resistance=pair("resistance_factor", j))
            for j in range(rows.size)]


def window_samples(files: list[HistoryFile], start: float, end: float, *,
                   interval: float) -> Iterator[Sample]:
    """Samples from ``start`` to ``end`` (s), one every ``interval`` s of stream time.

    Raises
    ------
    DataError
        On an empty or inverted window, a non-positive interval, or no file in the window.
    """
    if not (math.isfinite(start) and math.isfinite(end) and end > start):
        raise DataError(f"history window {start}..{end}: expected START < END")
    if not interval > 0:
        raise DataError(f"playback interval {interval}: expected > 0")
    chosen = [f for f in files if f.end >= start and f.start <= end]
    if not chosen:
        raise DataError(f"no history between {start:g} s and {end:g} s")
    return _samples(chosen, start, end, interval)


def _samples(chosen: list[HistoryFile], start: float, end: float,
             interval: float) -> Iterator[Sample]:
    due = start
    for f in chosen:
        stop = min(end, f.end)
        if due > stop:
            continue
        with NC_LOCK, xr.open_dataset(f.path, engine="netcdf4") as ds:
            t = np.array(ds["time"].values)
        wanted = np.arange(due, stop + 1e-9, interval)
        idx = np.unique(np.minimum(np.searchsorted(t, wanted - 1e-9), t.size - 1))
        for k in range(0, idx.size, READ_ROWS):
            yield from _read_rows(f.path, idx[k:k + READ_ROWS])
        due = float(wanted[-1]) + interval if wanted.size else due
