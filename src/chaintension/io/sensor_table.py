"""Sensor data tables (CSV or Parquet): :class:`SensorData` in memory, read and written.

A sensor file is wide, one row per sample:

=================  ==========================================================
column             meaning
=================  ==========================================================
``time``           s, strictly increasing, on a regular grid (rows may be absent)
``tension_<i>``    N, tension measured at contact point ``i`` (one per sensor)
``speed_head``     rad/s, head sprocket encoder
``speed_tail``     rad/s, tail sprocket encoder
``torque_head``    N m per strand, head drive torque (from motor current)
``torque_tail``    N m per strand, tail drive torque
``angle_head``     rad, head sprocket angle (optional; an encoder's angle)
``angle_tail``     rad, tail sprocket angle (optional)
=================  ==========================================================

The angle columns are optional, each on its own: where a record has none, what needs a
sprocket's angle (the calibrated estimator's pocket phase,
:mod:`chaintension.observe.phase`) integrates its speed.

An empty or NaN cell is a missing sample of that channel. Missing torque samples are
held at the last valid value (they are inputs); missing tension and speed samples are
skipped by the filter's update.
"""

from __future__ import annotations

import difflib
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import DataError, DataWarning

__all__ = ["SensorData", "read_sensor_table", "sensor_data_from_frame", "write_sensor_table",
           "SensorTableWriter", "SPEED_COLUMNS", "TORQUE_COLUMNS", "ANGLE_COLUMNS"]

SPEED_COLUMNS = ("speed_head", "speed_tail")
TORQUE_COLUMNS = ("torque_head", "torque_tail")
ANGLE_COLUMNS = ("angle_head", "angle_tail")
_TENSION = re.compile(r"^tension_(\d+)$")


@dataclass(frozen=True, eq=False)
class SensorData:
    """A sensor table in memory, time-major; NaN marks a missing sample.

    Attributes
    ----------
    time : ndarray, shape (T,), s
    points : ndarray of int, shape (q,)
        Contact point of each tension column.
    tension : ndarray, shape (T, q), N
    speed : ndarray, shape (T, 2), rad/s
    torque : ndarray, shape (T, 2), N m per strand
    angle : ndarray, shape (T, 2), rad, or None
        The sprockets' angles where the record has them (``angle_head``, ``angle_tail``;
        a column the table lacks is all NaN); ``None``: no angle column.
    """

    time: np.ndarray
    points: np.ndarray
    tension: np.ndarray
    speed: np.ndarray
    torque: np.ndarray
    angle: np.ndarray | None = None

    @property
    def measurements(self) -> np.ndarray:
        """``[tension..., speed_head, speed_tail]``, shape (T, q + 2)."""
        return np.hstack([self.tension, self.speed])

    @property
    def n_missing(self) -> int:
        return int(np.isnan(self.measurements).sum())

    def rows(self, start: int | None = None, stop: int | None = None) -> SensorData:
        """Rows ``start .. stop - 1`` (Python slice bounds; views, no copy)."""
        sl = slice(start, stop)
        return SensorData(time=self.time[sl], points=self.points, tension=self.tension[sl],
                          speed=self.speed[sl], torque=self.torque[sl],
                          angle=None if self.angle is None else self.angle[sl])

    @property
    def dt(self) -> float:
        """The sample interval (s): the smallest time step in the table."""
        return float(np.min(np.diff(self.time)))

    def to_frame(self) -> pd.DataFrame:
        cols = {"time": self.time}
        for j, p in enumerate(self.points):
            cols[f"tension_{p}"] = self.tension[:, j]
        for j, c in enumerate(SPEED_COLUMNS):
            cols[c] = self.speed[:, j]
        for j, c in enumerate(TORQUE_COLUMNS):
            cols[c] = self.torque[:, j]
        if self.angle is not None:
            for j, c in enumerate(ANGLE_COLUMNS):
                cols[c] = self.angle[:, j]
        return pd.DataFrame(cols)


def _known_columns(points) -> list[str]:
    return ["time", *[f"tension_{p}" for p in points], *SPEED_COLUMNS, *TORQUE_COLUMNS,
            *ANGLE_COLUMNS]


def read_sensor_table(path: str | Path, *, n_contacts: int | None = None) -> SensorData:
    """Read and validate a sensor table (``.csv`` or ``.parquet``).

    A CSV file may be separated by commas, semicolons or tabs (with a decimal comma after
    a semicolon or a tab); every line is checked to have the header's number of fields
    (:func:`chaintension.io.csvscan.scan_csv`). A last line without a line end (a write
    cut off) is dropped with a :class:`~chaintension.errors.DataWarning`. A Parquet time
    column of datetimes or durations is read as seconds from the first row.

    Parameters
    ----------
    path : path-like
    n_contacts : int, optional
        Number of contact points of the loop; tension columns outside it are rejected.

    Returns
    -------
    SensorData

    Raises
    ------
    DataError
        Missing file, unknown format or column (with the likely one), no tension column, a
        line with a wrong number of fields, a non-numeric or true/false cell, a time that
        is missing, not increasing or duplicated (with the row number), a time step off the
        regular grid, or a contact point outside the loop.
    """
    from .csvscan import scan_csv

    p = Path(path)
    if not p.exists():
        raise DataError(f"sensor file not found: {str(p)!r}")
    if p.is_dir():
        raise DataError(f"sensor file {str(p)!r} is a directory")
    suffix = p.suffix.lower()
    try:
        if suffix == ".csv":
            lay = scan_csv(p, source=repr(str(p)))
            frame = pd.read_csv(p, sep=lay.sep, decimal=lay.decimal, skip_blank_lines=True)
            if lay.unterminated and frame.shape[0]:
                frame = frame.iloc[:-1]
                warnings.warn(f"{str(p)!r}: the last line has no line end (a write was cut "
                              "off): dropped", DataWarning, stacklevel=2)
        elif suffix in (".parquet", ".pq"):
            frame = _read_parquet(p)
        else:
            raise DataError(f"{str(p)!r}: unknown sensor file format {suffix!r}; expected .csv "
                            "or .parquet")
    except (pd.errors.ParserError, pd.errors.EmptyDataError, OSError, ValueError,
            ImportError) as exc:
        if isinstance(exc, DataError):
            raise
        raise DataError(f"cannot read sensor file {str(p)!r}: {exc}".splitlines()[0]) from None
    return sensor_data_from_frame(frame, n_contacts=n_contacts, source=repr(str(p)))


def _read_parquet(p: Path) -> pd.DataFrame:
    """``pd.read_parquet`` with every failure of a corrupt file as a :class:`DataError`.

    pandas rebuilds the frame from JSON metadata stored in the file, and a corrupt byte
    there fails outside Arrow's own exceptions (measured by flipping bytes of a written
    table: ``KeyError: 'numpy_type'``, ``TypeError: data type 'flout64' not understood``),
    so this one read catches any exception, not a list.
    """
    try:
        return pd.read_parquet(p)
    except (OSError, ImportError, MemoryError):
        raise
    except Exception as exc:  # noqa: BLE001  (see the docstring)
        text = f"{type(exc).__name__}: {exc}".splitlines()[0]
        raise DataError(f"cannot read sensor file {str(p)!r}: not a readable Parquet "
                        f"table ({text})") from None


_INDEX = re.compile(r"^(unnamed: ?\d+|index|level_\d+|)$", re.IGNORECASE)
_NUMBERED = re.compile(r"^(.*?)_?(\d+)$")


def _unknown_column(c: str, known: list[str], source: str) -> DataError:
    expected = ("expected time, tension_<contact point>, speed_head, speed_tail, "
                "torque_head, torque_tail (and optionally angle_head, angle_tail)")
    if _INDEX.match(c):
        return DataError(f"{source}: column {c!r} looks like a row index (pandas writes one "
                         "unless to_csv(index=False)): remove it; " + expected)
    m = _NUMBERED.match(c)
    if m and difflib.SequenceMatcher(None, m.group(1).lower(), "tension").ratio() >= 0.6:
        return DataError(f"{source}: unknown column {c!r} (did you mean "
                         f"'tension_{int(m.group(2))}'?); " + expected)
    fixed = [k for k in known if not _TENSION.match(k)] + ["tension_<i>"]
    close = difflib.get_close_matches(c.lower(), fixed, n=1, cutoff=0.6)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return DataError(f"{source}: unknown column {c!r}{hint}; " + expected)


def _time_seconds(col: pd.Series, source: str) -> pd.Series:
    """A datetime or duration time column as seconds from its first row."""
    kind = col.dtype.kind
    if isinstance(col.dtype, pd.DatetimeTZDtype) or kind in "mM":
        if col.isna().any():
            raise DataError(f"{source}: the time column has missing "
                            f"{'durations' if kind == 'm' else 'datetimes'}")
        if kind == "m":
            return col.dt.total_seconds()
        return (col - col.iloc[0]).dt.total_seconds()
    return col


def sensor_data_from_frame(frame: pd.DataFrame, *, n_contacts: int | None = None,
                           source: str = "sensor table") -> SensorData:
    """Validate a wide sensor :class:`pandas.DataFrame` (see :func:`read_sensor_table`)."""
    cols = [str(c).strip() for c in frame.columns]
    frame = frame.set_axis(cols, axis=1)
    points = []
    for c in cols:
        m = _TENSION.match(c)
        if m:
            points.append(int(m.group(1)))
    known = _known_columns(points)
    if len(cols) == 1 and any(s in cols[0] for s in (";", "\t")):
        raise DataError(f"{source}: one column {cols[0][:40]!r}: the separator is not a comma;"
                        " write the table with commas (or read it with its separator)")
    for c in cols:
        if c not in known:
            raise _unknown_column(c, known, source)
    if len(set(cols)) != len(cols):
        dup = next(c for c in cols if cols.count(c) > 1)
        raise DataError(f"{source}: column {dup!r} appears twice")
    if not points:
        raise DataError(f"{source}: no tension column (tension_<contact point>)")
    for c in ["time", *SPEED_COLUMNS, *TORQUE_COLUMNS]:
        if c not in cols:
            raise DataError(f"{source}: column {c!r} is missing")
    if n_contacts is not None:
        bad = [q for q in points if q >= n_contacts]
        if bad:
            raise DataError(f"{source}: column 'tension_{bad[0]}' names contact point {bad[0]}, "
                            f"outside the loop (0..{n_contacts - 1})")
    if frame.shape[0] < 2:
        raise DataError(f"{source}: expected at least 2 rows of samples, got {frame.shape[0]}")
    values = {}
    for c in cols:
        col = frame[c]
        if c == "time":
            col = _time_seconds(col, source)
        if col.dtype.kind == "b" or str(col.dtype) == "boolean":
            raise DataError(f"{source}: column {c!r} holds true/false values, not numbers "
                            f"({'N' if c.startswith('tension') else 'the channel units'})")
        if col.dtype.kind in "mM":
            raise DataError(f"{source}: column {c!r} holds dates or durations, not numbers")
        v = pd.to_numeric(col, errors="coerce")
        bad = v.isna() & col.notna() & (col.astype(str).str.strip() != "")
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            raise DataError(f"{source}: column {c!r}, data row {row + 1}: "
                            f"{str(col.iloc[row])!r} is not a number")
        values[c] = v.to_numpy(dtype=float)
    t = values["time"]
    if np.isnan(t).any():
        row = int(np.flatnonzero(np.isnan(t))[0])
        raise DataError(f"{source}: data row {row + 1}: time is missing")
    if not np.all(np.isfinite(t)):
        raise DataError(f"{source}: time must be finite")
    dtime = np.diff(t)
    if np.any(dtime <= 0):
        row = int(np.flatnonzero(dtime <= 0)[0]) + 1
        what = "duplicated" if dtime[row - 1] == 0 else "not increasing"
        raise DataError(f"{source}: data row {row + 1}: time {float(t[row]):.12g} s is {what} "
                        f"(previous row {float(t[row - 1]):.12g} s)")
    dt = float(np.min(dtime))
    steps = dtime / dt
    off = np.abs(steps - np.round(steps)) > 1e-3
    if off.any():
        row = int(np.flatnonzero(off)[0]) + 1
        raise DataError(f"{source}: data row {row + 1}: time {float(t[row]):.12g} s is off the "
                        f"regular grid of step {dt:g} s")
    for c in cols:
        if c != "time" and np.isinf(values[c]).any():
            row = int(np.flatnonzero(np.isinf(values[c]))[0])
            raise DataError(f"{source}: column {c!r}, data row {row + 1}: infinite value")
    order = np.argsort(points)
    points = np.array(points)[order]
    tension = np.column_stack([values[f"tension_{q}"] for q in points])
    speed = np.column_stack([values[c] for c in SPEED_COLUMNS])
    torque = np.column_stack([values[c] for c in TORQUE_COLUMNS])
    if np.isnan(torque).all(axis=0).any():
        raise DataError(f"{source}: a torque column has no value at all; the drive torques "
                        "are required inputs")
    angle = None
    if any(c in values for c in ANGLE_COLUMNS):
        angle = np.column_stack([values.get(c, np.full(t.shape, np.nan))
                                 for c in ANGLE_COLUMNS])
    return SensorData(time=t, points=points, tension=tension, speed=speed, torque=torque,
                      angle=angle)


class SensorTableWriter:
    """Write a sensor table (CSV or Parquet, by suffix) block after block, atomically.

    The path is checked and locked when the writer is made, before any work
    (:class:`chaintension.io.output.AtomicOutput`); blocks are appended to a unique partial
    file, renamed to ``path`` by :meth:`close`. A run that fails or is killed leaves no
    table under ``path`` (a truncated CSV that reads as a shorter record is the danger).
    NaN is written as an empty cell; floats are written exactly (the shortest text that
    reads back to the same number), so a table round-trips unchanged.

    Parameters
    ----------
    path : path-like
        ``.csv``, ``.parquet`` or ``.pq``.
    inputs : iterable of path-like
        Files the caller read (refused as ``path``).
    metadata : dict of str, optional
        Stored in a Parquet file's schema metadata (key ``chaintension``, JSON); for CSV
        the caller should say it (there is no place for it that every reader skips).

    Raises
    ------
    DataError
        An unknown suffix.
    OutputError
        ``path`` cannot be written (at construction), or the disk fills up.
    """

    def __init__(self, path: str | Path, *, inputs=(), metadata: dict | None = None) -> None:
        from .output import AtomicOutput, check_output

        suffix = check_output(path, inputs=inputs).suffix.lower()
        if suffix not in (".csv", ".parquet", ".pq"):
            raise DataError(f"{str(path)!r}: unknown sensor file format {suffix or '(none)'!r}; "
                            "expected .csv or .parquet")
        self._csv = suffix == ".csv"
        self._meta = dict(metadata or {})
        self._out = AtomicOutput(path, inputs=inputs)
        self.path = self._out.path
        self.rows = 0
        self._fh = None
        self._pq = None
        self._columns: list[str] | None = None

    @property
    def partial(self) -> Path:
        return self._out.partial

    def append(self, data: SensorData) -> None:
        """Write ``data``'s rows after those already written (same columns each block)."""
        frame = data.to_frame()
        if self._columns is None:
            self._columns = list(frame.columns)
        elif list(frame.columns) != self._columns:
            raise DataError(f"{str(self.path)!r}: a block has columns {list(frame.columns)}, "
                            f"expected {self._columns}")
        try:
            if self._csv:
                if self._fh is None:
                    self._fh = open(self.partial, "w", newline="", encoding="utf-8")
                frame.to_csv(self._fh, index=False, header=self.rows == 0)
            else:
                import json

                import pyarrow as pa
                import pyarrow.parquet as pq

                table = pa.Table.from_pandas(frame, preserve_index=False)
                if self._pq is None:
                    schema = table.schema
                    if self._meta:
                        schema = schema.with_metadata({**(schema.metadata or {}),
                                                       b"chaintension":
                                                       json.dumps(self._meta).encode()})
                    self._pq = pq.ParquetWriter(self.partial, schema)
                self._pq.write_table(table.cast(self._pq.schema))
        except OSError as exc:
            raise self._fail(exc) from None
        self.rows += frame.shape[0]

    def _release(self) -> None:
        for h in (self._fh, self._pq):
            if h is not None:
                try:
                    h.close()
                except OSError:
                    pass
        self._fh = self._pq = None

    def _fail(self, exc: BaseException | None):
        self._release()
        return self._out.abort(exc) or exc

    def abandon(self) -> None:
        """Stop after a failure: nothing is left under ``path`` (an old file is put back)."""
        self._fail(None)

    def close(self) -> Path:
        """Finish the table and move it to ``path``; returns ``path``.

        Raises
        ------
        DataError
            If no row was written.
        """
        if self.rows == 0:
            self.abandon()
            raise DataError(f"{str(self.path)!r}: no samples were written")
        try:
            for h in (self._fh, self._pq):
                if h is not None:
                    h.close()
        except OSError as exc:
            raise self._fail(exc) from None
        self._fh = self._pq = None
        return self._out.commit()

    def __enter__(self) -> SensorTableWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abandon()


def write_sensor_table(data: SensorData, path: str | Path, *, inputs=()) -> Path:
    """Write a sensor table as CSV or Parquet (by suffix), atomically and exactly
    (:class:`SensorTableWriter`); NaN is written as an empty cell. Returns ``path``."""
    with SensorTableWriter(path, inputs=inputs) as w:
        w.append(data)
    return w.path
