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
=================  ==========================================================

An empty or NaN cell is a missing sample of that channel. Missing torque samples are
held at the last valid value (they are inputs); missing tension and speed samples are
skipped by the filter's update.
"""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..config import ConveyorConfig
from ..errors import DataError

__all__ = ["SensorLayout", "SensorData", "equal_interval_points", "equal_interval_layout",
           "layout_from_config",
           "read_sensor_table", "write_sensor_table", "synthesize", "SPEED_COLUMNS",
           "TORQUE_COLUMNS"]

SPEED_COLUMNS = ("speed_head", "speed_tail")
TORQUE_COLUMNS = ("torque_head", "torque_tail")
_TENSION = re.compile(r"^tension_(\d+)$")


def equal_interval_points(n: int, q: int) -> np.ndarray:
    """``q`` contact points at equal intervals round a loop of ``n``: ``floor(j n / q)``.

    Raises
    ------
    DataError
        If ``q`` is not in ``1..n``.
    """
    if isinstance(q, bool) or not isinstance(q, (int, np.integer)) or not 1 <= q <= n:
        raise DataError(f"q = {q!r}: expected an integer number of sensors in 1..{n}")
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
            raise DataError(f"sensor layout: rate = {self.rate!r}: expected a number of Hz > 0")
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
    """

    time: np.ndarray
    points: np.ndarray
    tension: np.ndarray
    speed: np.ndarray
    torque: np.ndarray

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
        return pd.DataFrame(cols)


def _known_columns(points) -> list[str]:
    return ["time", *[f"tension_{p}" for p in points], *SPEED_COLUMNS, *TORQUE_COLUMNS]


def read_sensor_table(path: str | Path, *, n_contacts: int | None = None) -> SensorData:
    """Read and validate a sensor table (``.csv`` or ``.parquet``).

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
        Missing file, unknown format or column, no tension column, a non-numeric cell,
        a time that is missing, not increasing or duplicated (with the row number), a time
        step off the regular grid, or a contact point outside the loop.
    """
    p = Path(path)
    if not p.exists():
        raise DataError(f"sensor file not found: {str(p)!r}")
    suffix = p.suffix.lower()
    try:
        if suffix == ".csv":
            frame = pd.read_csv(p)
        elif suffix in (".parquet", ".pq"):
            frame = pd.read_parquet(p)
        else:
            raise DataError(f"{str(p)!r}: unknown sensor file format {suffix!r}; expected .csv "
                            "or .parquet")
    except (pd.errors.ParserError, pd.errors.EmptyDataError, OSError, ValueError) as exc:
        if isinstance(exc, DataError):
            raise
        raise DataError(f"cannot read sensor file {str(p)!r}: {exc}".splitlines()[0]) from None
    return sensor_data_from_frame(frame, n_contacts=n_contacts, source=str(p))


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
    for c in cols:
        if c not in known:
            close = difflib.get_close_matches(c, [*known, "tension_<i>"], n=1, cutoff=0.6)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise DataError(f"{source}: unknown column {c!r}{hint}; expected time, "
                            "tension_<contact point>, speed_head, speed_tail, torque_head, "
                            "torque_tail")
    if len(set(cols)) != len(cols):
        raise DataError(f"{source}: a column appears twice")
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
        v = pd.to_numeric(frame[c], errors="coerce")
        bad = v.isna() & frame[c].notna() & (frame[c].astype(str).str.strip() != "")
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            raise DataError(f"{source}: column {c!r}, data row {row + 1}: "
                            f"{frame[c].iloc[row]!r} is not a number")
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
        raise DataError(f"{source}: data row {row + 1}: time {t[row]!r} s is {what} "
                        f"(previous row {t[row - 1]!r} s)")
    dt = float(np.min(dtime))
    steps = dtime / dt
    off = np.abs(steps - np.round(steps)) > 1e-3
    if off.any():
        row = int(np.flatnonzero(off)[0]) + 1
        raise DataError(f"{source}: data row {row + 1}: time {t[row]!r} s is off the regular "
                        f"grid of step {dt:g} s")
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
    return SensorData(time=t, points=points, tension=tension, speed=speed, torque=torque)


def write_sensor_table(data: SensorData, path: str | Path) -> Path:
    """Write a sensor table as CSV or Parquet (by suffix); NaN is written as an empty cell."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    frame = data.to_frame()
    if p.suffix.lower() == ".csv":
        frame.to_csv(p, index=False, float_format="%.10g")
    elif p.suffix.lower() in (".parquet", ".pq"):
        frame.to_parquet(p, index=False)
    else:
        raise DataError(f"{str(p)!r}: unknown sensor file format; expected .csv or .parquet")
    return p


def synthesize(ds, layout: SensorLayout, *, rng: np.random.Generator | None = None,
               torque_noise: float = 0.0) -> SensorData:
    """Sensor data from a simulation result, with the layout's noise.

    Parameters
    ----------
    ds : xarray.Dataset
        A simulation result (``tension``, ``speed``, ``torque`` over ``time``).
    layout : SensorLayout
        Points in the simulation's contact-point numbering; sampled at ``layout.rate``
        (linear interpolation when the simulation's grid differs).
    rng : numpy.random.Generator, optional
        The noise's generator; default ``numpy.random.default_rng(0)`` (the same data on
        every call).
    torque_noise : float
        1-sigma noise of the torque readings as a fraction of the reading.

    Returns
    -------
    SensorData
    """
    if rng is None:
        rng = np.random.default_rng(0)
    n = ds.sizes["contact_point"]
    layout.check_loop(n)
    t_sim = ds["time"].values
    duration = t_sim[-1] - t_sim[0]
    count = int(np.floor(duration * layout.rate + 1e-9)) + 1
    t = t_sim[0] + np.arange(count) / layout.rate

    def resample(a: np.ndarray) -> np.ndarray:
        if t.size == t_sim.size and np.allclose(t, t_sim):
            return np.array(a, dtype=float)
        return np.column_stack([np.interp(t, t_sim, a[:, j]) for j in range(a.shape[1])])

    pts = list(layout.points)
    tension = resample(ds["tension"].values[:, pts])
    speed = resample(ds["speed"].values)
    torque = resample(ds["torque"].values)
    tension = tension * (1 + layout.tension_noise * rng.standard_normal(tension.shape))
    speed = speed + layout.speed_noise * rng.standard_normal(speed.shape)
    torque = torque * (1 + torque_noise * rng.standard_normal(torque.shape))
    return SensorData(time=t, points=np.array(pts), tension=tension, speed=speed, torque=torque)
