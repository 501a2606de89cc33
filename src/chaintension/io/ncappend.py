"""Append datasets along ``time`` to one netCDF file: results longer than memory.

xarray writes a dataset at once and cannot append along a dimension of a netCDF file, so
this writes the first block with xarray (the layout, coordinates and attributes come from
the same code as an in-memory result) with ``time`` unlimited, then appends every later
block's time-dependent variables with netCDF4. Variables without ``time`` are written
with the first block and may be replaced by :meth:`TimeAppender.close` (state at the end:
fault flags, envelopes). The file is an :class:`chaintension.io.output.AtomicOutput`:
checked and locked when the appender is made, written to a unique ``<path>.<id>.partial``
and renamed to ``path`` when closed; a run that fails leaves what was written in the
partial file (removed after a full disk) and no file that looks complete.

:func:`nc_encoding` is the storage of every result file (this module's and the in-memory
writers'): lossless compression (:data:`COMPRESSIONS`; default zlib with byte shuffle,
which every netCDF-4 reader decodes), and chunks of about :data:`CHUNK_BYTES` that hold
:data:`CHUNK_POINTS` contact points by a few hundred samples, so that one link over the
whole run and the whole face at one time each read a small part of the file. Measured on
face-300 (``benchmarks/file_size.py``): zlib makes the file 0.58x the uncompressed size
and its writing about 4x slower; ``lz4`` (Blosc LZ4, byte shuffle) the same size at the
uncompressed write speed, for readers whose HDF5 has the Blosc filter (the netCDF4 and
h5py+hdf5plugin wheels do; not every tool does).
"""

from __future__ import annotations

from pathlib import Path

import netCDF4
import numpy as np
import xarray as xr

from ..errors import DataError
from .output import AtomicOutput, write_atomic

__all__ = ["TimeAppender", "nc_encoding", "write_netcdf", "CHUNK_BYTES", "CHUNK_POINTS",
           "COMPRESSIONS", "DEFAULT_COMPRESSION"]

#: Lossless storage filters of result files, by name. zlib level 1 is as small as level 4
#: on these series within 2 % (the byte shuffle does most of the work) and faster.
COMPRESSIONS = {
    "zlib": {"zlib": True, "complevel": 1, "shuffle": True},
    "lz4": {"compression": "blosc_lz4", "complevel": 5, "blosc_shuffle": 1},
    "none": {},
}
DEFAULT_COMPRESSION = "zlib"
#: Chunks smaller than this (bytes) are stored without the Blosc filter: the HDF5 Blosc
#: filter gives its output no room beyond the input, so a chunk it cannot shrink (a short
#: buffer: blosc leaves under 128 bytes as they are and adds a 16-byte header) fails the
#: whole write with "Buffer is uncompressible" (found on face-300: every estimate written
#: with ``lz4`` crashed on its 18-byte ``sensor_fault``, even all zeros); nothing is gained
#: by compressing them anyway.
BLOSC_MIN_BYTES = 4096
#: Aimed-at bytes of one chunk of a time series (uncompressed). A compressed chunk is read
#: whole: on 4 s of face-300, 256 KB chunks of 256 points read one link over the run in
#: 51 ms and the face at one time in 24 ms (p50), against 228 ms and 102 ms with 1 MB
#: chunks of 512 points, for the same size; 64 KB chunks are 3 % larger.
CHUNK_BYTES = 1 << 18
#: Contact points (or elements) per chunk across the face.
CHUNK_POINTS = 256


def nc_encoding(ds: xr.Dataset, *, dtypes: dict | None = None, unlimited: bool = False,
                compression: str = DEFAULT_COMPRESSION) -> dict:
    """The netCDF encoding of a result dataset: compression, chunks, storage dtypes.

    Parameters
    ----------
    ds : xarray.Dataset
    dtypes : dict, optional
        Storage dtype by variable name (``float32`` for single precision).
    unlimited : bool
        ``time`` will be unlimited (appended to): chunks may be longer than ``ds``.
    compression : str
        A key of :data:`COMPRESSIONS`.

    Returns
    -------
    dict
        ``name -> encoding`` for :meth:`xarray.Dataset.to_netcdf` (``engine="netcdf4"``):
        every numeric variable compressed (with Blosc, not one whose chunk is under
        :data:`BLOSC_MIN_BYTES`); a time series
        ``(time, p)`` in chunks of ``min(p, CHUNK_POINTS)`` columns by as many samples as
        make about :data:`CHUNK_BYTES` (``time`` itself 4096 samples a chunk).

    Raises
    ------
    DataError
        An unknown ``compression``.
    """
    if compression not in COMPRESSIONS:
        raise DataError(f"compression = {compression!r}: expected one of "
                        f"{', '.join(COMPRESSIONS)}")
    dtypes = dtypes or {}
    enc: dict = {}
    n_t = ds.sizes.get("time", 0)
    for name, var in ds.variables.items():
        if var.dtype.kind not in "fiub" or var.size == 0:
            continue
        e: dict = dict(COMPRESSIONS[compression])
        if name in dtypes:
            e["dtype"] = dtypes[name]
        if var.dims and var.dims[0] == "time":
            cols = [min(s, CHUNK_POINTS) for s in var.shape[1:]]
            rows = 4096 if not cols else max(1, CHUNK_BYTES // (8 * int(np.prod(cols))))
            if not unlimited:
                rows = min(rows, max(n_t, 1))
            e["chunksizes"] = (rows, *cols)
        chunk = e.get("chunksizes", var.shape)
        item = np.dtype(e.get("dtype", var.dtype)).itemsize
        if ("compression" in e and str(e["compression"]).startswith("blosc")
                and item * int(np.prod(chunk)) < BLOSC_MIN_BYTES):
            e = {k: v for k, v in e.items() if k not in ("compression", "complevel",
                                                         "blosc_shuffle")}
        enc[name] = e
    return enc


def write_netcdf(ds: xr.Dataset, path: str | Path, *, inputs=(), dtypes: dict | None = None,
                 compression: str = DEFAULT_COMPRESSION) -> Path:
    """Write a whole dataset as one netCDF-4 file, compressed (:func:`nc_encoding`) and
    atomically (:func:`chaintension.io.output.write_atomic`); returns ``path``.

    Raises
    ------
    OutputError
        ``path`` cannot be written (checked before anything is written), or the disk
        fills up (nothing is left under ``path``).
    """
    enc = nc_encoding(ds, dtypes=dtypes, compression=compression)
    return write_atomic(path, lambda p: ds.to_netcdf(p, engine="netcdf4", encoding=enc),
                        inputs=inputs)


class TimeAppender:
    """Write ``xarray`` datasets, block after block along ``time``, into one netCDF file.

    Parameters
    ----------
    path : str, Path or AtomicOutput
        The file, or an output already opened (checked and locked) by the caller.
    series_dtype : str, optional
        Storage dtype of every time-dependent data variable (``float32`` halves the file);
        default: as given.
    inputs : iterable of path-like
        Files the caller reads, refused as ``path``.
    compression : str
        A key of :data:`COMPRESSIONS`.

    Raises
    ------
    OutputError
        At construction, before any work: ``path`` cannot be written (see
        :class:`chaintension.io.output.AtomicOutput`).
    """

    def __init__(self, path: str | Path | AtomicOutput, *, series_dtype: str | None = None,
                 inputs=(), compression: str = DEFAULT_COMPRESSION) -> None:
        if compression not in COMPRESSIONS:
            raise DataError(f"compression = {compression!r}: expected one of "
                            f"{', '.join(COMPRESSIONS)}")
        self._compression = compression
        self._out = path if isinstance(path, AtomicOutput) else AtomicOutput(
            path, inputs=inputs, keep_partial=True)
        self.path = self._out.path
        self.partial = self._out.partial
        self.samples = 0
        self._series_dtype = series_dtype
        self._nc = None
        self._timed: list[str] = []

    def _create(self, ds: xr.Dataset) -> None:
        dtypes = {} if self._series_dtype is None else {
            name: self._series_dtype for name, v in ds.data_vars.items()
            if v.dims[:1] == ("time",)}
        encoding = nc_encoding(ds, dtypes=dtypes, unlimited=True,
                               compression=self._compression)
        ds.to_netcdf(self.partial, engine="netcdf4", unlimited_dims=["time"],
                     encoding=encoding)
        self._timed = [n for n, v in ds.variables.items() if v.dims and v.dims[0] == "time"]
        self._nc = netCDF4.Dataset(self.partial, "a")
        self._nc.set_auto_mask(False)
        for name in self._timed:  # hold a whole row of chunks: appends fill them in place
            v = self._nc.variables[name]
            chunks = v.chunking()
            if isinstance(chunks, list):
                row = int(np.prod(chunks)) * v.dtype.itemsize
                across = int(np.prod([-(-s // c) for s, c in zip(v.shape[1:], chunks[1:],
                                                                   strict=True)]))
                v.set_var_chunk_cache(size=min(256 << 20, 2 * row * max(1, across)),
                                      nelems=max(521, 4 * across + 1))

    def append(self, ds: xr.Dataset) -> None:
        """Write ``ds``'s samples after those already written (the first call creates the
        file from ``ds``).

        Raises
        ------
        OutputError
            The disk is full or the file cannot be written (the appender is abandoned).
        """
        if self._nc is None:
            self._guarded(self._create, ds)
            self.samples += ds.sizes["time"]
        else:
            self.append_values({name: ds[name].values for name in self._timed})

    def _guarded(self, fn, *args):
        try:
            return fn(*args)
        except (OSError, RuntimeError) as exc:
            err = self._fail(exc)
            if err is not None:
                raise err from None
            raise

    def _fail(self, exc: BaseException | None):
        if self._nc is not None:
            try:
                self._nc.close()
            except (OSError, RuntimeError):
                pass
            self._nc = None
        return self._out.abort(exc)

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

        def write():
            for name in self._timed:
                self._nc.variables[name][a:b] = np.asarray(values[name])

        self._guarded(write)
        self.samples = b

    def flush(self) -> None:
        """Write what was appended so far to disk (``netCDF4.Dataset.sync``): a crash after
        this loses nothing before it, and the ``.partial`` file reads as it is."""
        if self._nc is not None:
            self._nc.sync()

    def abandon(self) -> None:
        """Stop after a failure: what was written stays in :attr:`partial` (an existing
        file at ``path`` is put back)."""
        self._fail(None)

    def close(self, final: dict | None = None, attrs: dict | None = None) -> Path:
        """Replace the time-independent variables in ``final`` (name -> values), set
        ``attrs``, and move the file to ``path``; returns ``path``.

        Raises
        ------
        DataError
            If nothing was written.
        """
        if self._nc is None:
            self._fail(None)
            raise DataError(f"{str(self.path)!r}: no samples were written")

        def finish():
            for name, values in (final or {}).items():
                self._nc.variables[name][:] = np.asarray(values)
            for key, value in (attrs or {}).items():
                self._nc.setncattr(key, value)
            self._nc.close()
            self._nc = None

        self._guarded(finish)
        return self._out.commit()
