"""Play back history files (the estimate layout) in the page's views.

The monitor's history is a folder of netCDF files in the estimate layout
(:meth:`chaintension.observe.EstimateResult.to_xarray`); so is any ``chaintension estimate``
output. :func:`history_files` lists the files of a folder with their time spans, and
:func:`window_samples` yields the samples of a time window at a given frame interval,
reading one file at a time (lazily, through xarray), so memory is one frame's.
"""

from __future__ import annotations

import math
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
            with xr.open_dataset(p, engine="netcdf4") as ds:
                if "tension" not in ds or ds.sizes.get("time", 0) == 0:
                    continue
                t = ds["time"].values
                out.append(HistoryFile(path=p, start=float(t[0]), end=float(t[-1])))
        except (OSError, ValueError):
            continue  # a file being written or damaged: not offered for playback
    return sorted(out, key=lambda f: f.start)


def _sample(ds: xr.Dataset, i: int) -> Sample:
    row = ds.isel(time=i)
    faults = {}
    if "sensor_fault" in ds and "sensor" in ds.coords:
        faults = {str(n): bool(v) for n, v in zip(ds["sensor"].values,
                                                   ds["sensor_fault"].values)}

    def get(name: str) -> tuple | None:
        return tuple(float(v) for v in row[name].values) if name in ds else None

    return Sample(time=float(row["time"]), tension=row["tension"].values,
                  tension_std=(row["tension_std"].values if "tension_std" in ds
                               else np.zeros(ds.sizes["contact_point"])),
                  sensor_fault=faults, speed=get("speed"), torque=get("torque"),
                  pretension=float(row["pretension"]) if "pretension" in ds else None,
                  resistance=get("resistance_factor"))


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
        with xr.open_dataset(f.path, engine="netcdf4") as ds:
            t = ds["time"].values
            while due <= min(end, f.end):
                i = int(np.searchsorted(t, due))
                if i >= t.size:
                    break
                yield _sample(ds, i)
                due = max(due + interval, float(t[i]) + 1e-12)
