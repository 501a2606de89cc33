"""Sensor layouts, sensor data tables (CSV or Parquet) and their synthesis from simulations.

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
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..config import ConveyorConfig
from ..errors import DataError, DataWarning, plain

__all__ = ["SensorLayout", "SensorData", "equal_interval_points", "equal_interval_layout",
           "layout_from_config",
           "read_sensor_table", "write_sensor_table", "synthesize", "synthesize_blocks",
           "SensorTableWriter", "SYNTH_BLOCK_ROWS", "SPEED_COLUMNS", "TORQUE_COLUMNS",
           "ANGLE_COLUMNS"]

SPEED_COLUMNS = ("speed_head", "speed_tail")
TORQUE_COLUMNS = ("torque_head", "torque_tail")
ANGLE_COLUMNS = ("angle_head", "angle_tail")
_TENSION = re.compile(r"^tension_(\d+)$")


def equal_interval_points(n: int, q: int) -> np.ndarray:
    """``q`` contact points at equal intervals round a loop of ``n``: ``floor(j n / q)``.

    Raises
    ------
    DataError
        If ``q`` is not in ``1..n``.
    """
    if isinstance(q, bool) or not isinstance(q, (int, np.integer)) or not 1 <= q <= n:
        raise DataError(f"q = {plain(q)}: expected an integer number of sensors in 1..{n}")
    return (np.arange(q) * n) // q


@dataclass(frozen=True)
class SensorLayout:
    """Where the tension sensors are and how noisy every channel is.

    Attributes
    ----------
    points : tuple of int
        Contact points (full-model indices) with a tension sensor, ascending.
    rate : float, Hz
    tension_noise : float
        1-sigma noise as a fraction of the reading.
    speed_noise : float, rad/s
        1-sigma noise of the sprocket encoders.
    """

    points: tuple[int, ...]
    rate: float = 1000.0
    tension_noise: float = 0.01
    speed_noise: float = 0.001

    def __post_init__(self) -> None:
        pts = tuple(int(p) for p in self.points)
        if not pts:
            raise DataError("sensor layout: expected at least one tension sensor")
        if len(set(pts)) != len(pts):
            raise DataError(f"sensor layout: points {list(pts)} repeat a contact point")
        if min(pts) < 0:
            raise DataError(f"sensor layout: contact point {min(pts)} is negative")
        if not self.rate > 0:
            raise DataError(f"sensor layout: rate = {plain(self.rate)}: expected a number of "
                            "Hz > 0")
        if self.tension_noise < 0 or self.speed_noise < 0:
            raise DataError("sensor layout: noise levels must be >= 0")
        object.__setattr__(self, "points", tuple(sorted(pts)))

    @property
    def q(self) -> int:
        return len(self.points)

    def check_loop(self, n: int) -> None:
        """Raise :class:`DataError` if a sensor lies outside a loop of ``n`` contact points."""
        bad = [p for p in self.points if p >= n]
        if bad:
            raise DataError(f"tension sensor at contact point {bad[0]} is outside the loop "
                            f"(0..{n - 1})")


def equal_interval_layout(model, q: int, noise) -> SensorLayout:
    """``q`` tension sensors at equal intervals of a (possibly lumped) model's contact
    points, in full-model numbering, so that they sit at points the model keeps.

    Parameters
    ----------
    model : ChainModel
    q : int
    noise : SensorSpec or SensorLayout
        Supplies ``rate``, ``tension_noise`` and ``speed_noise``.
    """
    pts = model.table.contact_origin[equal_interval_points(model.n, q)]
    return SensorLayout(points=tuple(int(p) for p in pts), rate=noise.rate,
                        tension_noise=noise.tension_noise, speed_noise=noise.speed_noise)


def layout_from_config(cfg: ConveyorConfig, *, q: int | None = None,
                       points=None, rate: float | None = None) -> SensorLayout:
    """The configured sensor layout, optionally overridden by ``q``, ``points`` or ``rate``."""
    s = cfg.sensors
    n = cfg.n_elements
    if q is not None and points is not None:
        raise DataError("give either q (equal intervals) or points, not both")
    if points is None:
        spec = s.tension_points if q is None else q
        points = equal_interval_points(n, spec) if isinstance(spec, (int, np.integer)) else spec
    layout = SensorLayout(points=tuple(int(p) for p in points), rate=rate or s.rate,
                          tension_noise=s.tension_noise, speed_noise=s.speed_noise)
    layout.check_loop(n)
    return layout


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


#: Output rows per block of :func:`synthesize_blocks` (and of the ``sensors`` command).
SYNTH_BLOCK_ROWS = 65_536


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
