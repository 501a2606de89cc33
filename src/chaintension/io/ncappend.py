"""Append datasets along ``time`` to one netCDF file: results longer than memory.

xarray writes a dataset at once and cannot append along a dimension of a netCDF file, so
this writes the first block with xarray (the layout, coordinates and attributes come from
the same code as an in-memory result) with ``time`` unlimited, then appends every later
block's time-dependent variables with netCDF4. Variables without ``time`` are written
with the first block and may be replaced by :meth:`TimeAppender.close` (state at the end:
fault flags, envelopes). Data go to ``<path>.partial`` and the file is renamed to ``path``
when closed: a run that fails leaves what was written in the ``.partial`` file and no file
that looks complete.
"""

from __future__ import annotations

import os
from pathlib import Path

import netCDF4
import numpy as np
import xarray as xr

from ..errors import DataError

__all__ = ["TimeAppender"]


class TimeAppender:
    """Write ``xarray`` datasets, block after block along ``time``, into one netCDF file.

    Parameters
    ----------
    path : str or Path
    dtypes : dict, optional
        Storage dtype by variable name (e.g. ``float32`` for the large time series).
    """

    def __init__(self, path: str | Path, *, dtypes: dict | None = None) -> None:
        self.path = Path(path)
        self.partial = self.path.with_name(self.path.name + ".partial")
        self.samples = 0
        self._dtypes = dtypes or {}
        self._nc = None
        self._timed: list[str] = []

    def _create(self, ds: xr.Dataset) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.partial.exists():
            self.partial.unlink()
        rows = max(1, ds.sizes.get("time", 1))
        encoding = {"time": {"chunksizes": (max(rows, 512),)}}
        for name, var in ds.variables.items():
            if var.dims and var.dims[0] == "time" and name != "time":
                enc = {"chunksizes": (rows, *(min(s, 2048) for s in var.shape[1:]))}
                if name in self._dtypes:
                    enc["dtype"] = self._dtypes[name]
                encoding[name] = enc
        ds.to_netcdf(self.partial, engine="netcdf4", unlimited_dims=["time"],
                     encoding=encoding)
        self._timed = [n for n, v in ds.variables.items() if v.dims and v.dims[0] == "time"]
        self._nc = netCDF4.Dataset(self.partial, "a")
        self._nc.set_auto_mask(False)

    def append(self, ds: xr.Dataset) -> None:
        """Write ``ds``'s samples after those already written (the first call creates the
        file from ``ds``)."""
        if self._nc is None:
            self._create(ds)
            self.samples += ds.sizes["time"]
        else:
            self.append_values({name: ds[name].values for name in self._timed})

    def append_values(self, values: dict) -> None:
        """Append raw arrays, ``name -> (b, ...)``, one for every time-dependent variable
        of the file (the fast path for many small blocks; the file must exist)."""
        if self._nc is None:
            raise DataError(f"{str(self.path)!r}: append a dataset first")
        missing = set(self._timed) - set(values)
        if missing:
            raise DataError(f"{str(self.path)!r}: block lacks {sorted(missing)}")
        count = len(values["time"])
        a, b = self.samples, self.samples + count
        for name in self._timed:
            self._nc.variables[name][a:b] = np.asarray(values[name])
        self.samples = b

    def flush(self) -> None:
        """Write what was appended so far to disk (``netCDF4.Dataset.sync``): a crash after
        this loses nothing before it, and the ``.partial`` file reads as it is."""
        if self._nc is not None:
            self._nc.sync()

    def abandon(self) -> None:
        """Stop after a failure: what was written stays in ``<path>.partial``."""
        if self._nc is not None:
            self._nc.close()
            self._nc = None

    def close(self, final: dict | None = None, attrs: dict | None = None) -> Path:
        """Replace the time-independent variables in ``final`` (name -> values), set
        ``attrs``, and move the file to ``path``; returns ``path``.

        Raises
        ------
        DataError
            If nothing was written.
        """
        if self._nc is None:
            raise DataError(f"{str(self.path)!r}: no samples were written")
        for name, values in (final or {}).items():
            self._nc.variables[name][:] = np.asarray(values)
        for key, value in (attrs or {}).items():
            self._nc.setncattr(key, value)
        self._nc.close()
        self._nc = None
        os.replace(self.partial, self.path)
        return self.path
