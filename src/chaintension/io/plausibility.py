"""Readings checked against the configured conveyor, before (and block by block while)
estimating.

A sensor table can be well formed and still wrong for the conveyor it is estimated on:
tensions in kN, a file from another conveyor, torques 1000x off, one corrupt cell of
1e300, time in milliseconds or as a sample number, another sample rate. The estimate then
runs without a word and is wrong (41 % off for one kN column; up to 4.8e304 N for one
corrupt cell). The references here are the configuration's own:

- **bounds of physics**, per cell: a tension beyond :data:`BREAK_FACTOR` times the
  breaking force (the chain would have broken), a torque beyond :data:`CELL_FACTOR` times
  the larger of the rated and the steady torque, a sprocket speed beyond
  :data:`CELL_FACTOR` times the steady one. Such cells are treated as missing (named in a
  warning); a channel mostly made of them is refused. :func:`screen_readings` does this
  for any block of rows (a live source calls it per block);
- **the steady state** (:meth:`chaintension.model.chain.ChainModel.steady_state`) and the
  pretension, per channel: the median of a tension channel lies within
  :data:`BAND_FACTOR` of the band between the pretension and the steady tension at its
  contact point, a driven shaft's torque median within :data:`BAND_FACTOR` of the steady
  and rated torques, a sprocket speed's median within it of the steady speed. A channel
  outside is refused with the likely cause (a unit 1000x or rpm off, a reversed sign, a
  file from another conveyor); speeds only warn (a stopped conveyor is a record too);
- **the sample rate**: the record's step against ``sensors.rate``; 1000x off is time in
  milliseconds (or a sample number) and refused, any other difference is said, since the
  observer is designed for the record's own rate;
- **the length**: fewer than :data:`MIN_ROWS` samples is refused, less than a second
  warned (the filter has not settled).

``strict=False`` turns the channel refusals into warnings (the command line's
``--no-reading-check``); cells beyond physics are always treated as missing.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np

from ..config import ConveyorConfig
from ..errors import DataError, DataWarning
from .sensor_table import SPEED_COLUMNS, TORQUE_COLUMNS, SensorData

__all__ = ["ReadingLimits", "reading_limits", "screen_readings", "check_readings",
           "BREAK_FACTOR", "CELL_FACTOR", "BAND_FACTOR", "MIN_ROWS"]

#: A tension reading beyond this many breaking forces is impossible.
BREAK_FACTOR = 1.5
#: A torque or speed reading beyond this many times its reference is impossible.
CELL_FACTOR = 10.0
#: A channel's median may lie this factor outside its reference band.
BAND_FACTOR = 2.5
#: Fewest samples a record must have.
MIN_ROWS = 10
#: A channel with more than this fraction of impossible readings is refused.
BAD_FRACTION = 0.5


@dataclass(frozen=True)
class ReadingLimits:
    """What one conveyor's readings can be.

    Attributes
    ----------
    points : ndarray of int, shape (q,)
        The tension channels' contact points (full-model numbering).
    tension_band : ndarray, shape (q, 2), N
        ``[min, max]`` of the pretension and the steady tension at each point.
    tension_max : float, N
        :data:`BREAK_FACTOR` times the breaking force.
    torque_ref : ndarray, shape (2,), N m per strand
        Steady torque of each drive (0 where undriven).
    torque_rated : float, N m per strand
    torque_max : float, N m per strand
    speed_ref : ndarray, shape (2,), rad/s
        Steady sprocket speeds.
    speed_max : float, rad/s
    rate : float, Hz
        The configured sample rate.
    strands : int
    torque_sign : ndarray, shape (2,), optional
        Sign of each drive's steady torque (+1 driving, -1 braking, 0 undriven).
    """

    points: np.ndarray
    tension_band: np.ndarray
    tension_max: float
    torque_ref: np.ndarray
    torque_rated: float
    torque_max: float
    speed_ref: np.ndarray
    speed_max: float
    rate: float
    strands: int
    torque_sign: np.ndarray | None = None


def reading_limits(cfg: ConveyorConfig, points) -> ReadingLimits:
    """The limits of :class:`ReadingLimits` for tension channels at ``points``.

    Parameters
    ----------
    cfg : ConveyorConfig
    points : sequence of int
        Contact points of the full model (``0..cfg.n_elements - 1``).
    """
    from ..model.chain import build_model

    model = build_model(cfg)
    ss = model.steady_state()
    pts = np.asarray(points, dtype=int)
    pre = float(model.table.pretension)
    band = np.column_stack([np.minimum(pre, ss.tension[pts]), np.maximum(pre, ss.tension[pts])])
    torque_ref = np.abs(np.asarray(ss.torque, dtype=float))
    rated = float(cfg.drive.rated_torque) / cfg.chain.strands
    speed_ref = np.abs(np.asarray(ss.sprocket_speed, dtype=float))
    return ReadingLimits(
        points=pts, tension_band=band,
        tension_max=BREAK_FACTOR * float(cfg.chain.breaking_force),
        torque_ref=torque_ref, torque_rated=rated,
        torque_max=CELL_FACTOR * max(rated, float(torque_ref.max())),
        speed_ref=speed_ref, speed_max=CELL_FACTOR * max(float(speed_ref.max()), 1e-9),
        rate=float(cfg.sensors.rate), strands=int(cfg.chain.strands),
        torque_sign=np.sign(np.asarray(ss.torque, dtype=float)))


def _names(data: SensorData) -> list[str]:
    return [f"tension_{int(p)}" for p in data.points]


def screen_readings(data: SensorData, limits: ReadingLimits, *, first_row: int = 0,
                    strict: bool = True) -> tuple[SensorData, list[str]]:
    """Treat readings beyond physics as missing.

    Parameters
    ----------
    data : SensorData
        A record or a block of one.
    limits : ReadingLimits
    first_row : int
        Data row number of ``data``'s first row (for messages of a block).
    strict : bool
        Refuse a channel most of whose readings are impossible.

    Returns
    -------
    (SensorData, list of str)
        The data with impossible cells set to NaN (the input is not modified), and one
        message per channel that had any.

    Raises
    ------
    DataError
        With ``strict``, a channel with more than :data:`BAD_FRACTION` of its readings
        impossible (units, a wrong column).
    """
    notes: list[str] = []
    out = {}
    groups = (("tension", _names(data), limits.tension_max, "N", "the chain breaks at"),
              ("speed", list(SPEED_COLUMNS), limits.speed_max, "rad/s",
               "10x the steady sprocket speed is"),
              ("torque", list(TORQUE_COLUMNS), limits.torque_max, "N m",
               "10x the rated torque per strand is"))
    for field, names, bound, unit, why in groups:
        a = getattr(data, field)
        bad = np.abs(a) > bound  # NaN compares False
        if not bad.any():
            out[field] = a
            continue
        a = a.copy()
        for j in np.flatnonzero(bad.any(axis=0)):
            col = bad[:, j]
            valid = np.isfinite(getattr(data, field)[:, j]).sum()
            row = int(np.flatnonzero(col)[0])
            value = float(getattr(data, field)[row, j])
            msg = (f"{names[j]}: {int(col.sum())} of {int(valid)} readings beyond physics "
                   f"(first {value:.4g} {unit} at data row {first_row + row + 1}; {why} "
                   f"{bound:.4g} {unit})")
            if strict and col.sum() > BAD_FRACTION * max(valid, 1):
                raise DataError(f"{msg}: the channel is not usable; check its units and "
                                "that it belongs to this conveyor")
            notes.append(msg + ": treated as missing")
        a[bad] = np.nan
        out[field] = a
    if len(out) and any(out[f] is not getattr(data, f) for f in out):
        data = replace(data, **out)
    return data, notes


def _ratio_hint(med: float, lo: float, hi: float, *, unit: str, factors) -> str:
    """The likely cause of a median outside ``[lo, hi]``."""
    for f, why in factors:
        if lo <= med * f <= hi:
            return why
    if lo <= -med <= hi:
        return "the sign is reversed"
    return ""


def _check_rate(data: SensorData, limits: ReadingLimits) -> list[str]:
    dt = data.dt
    rate = 1.0 / dt
    want = limits.rate
    ratio = want / rate
    t = data.time
    if abs(ratio / 1000 - 1) < 0.01 or (dt == 1.0 and np.all(t == np.round(t))):
        raise DataError(f"time step {dt:g} s is {ratio:.4g}x the configured {1 / want:g} s "
                        f"(sensors.rate = {want:g} Hz): is the time column in milliseconds, "
                        "or a sample number? It must be in seconds")
    if ratio > 100 or ratio < 0.01:
        raise DataError(f"time step {dt:g} s ({rate:.4g} Hz) is far from the configured "
                        f"sensors.rate = {want:g} Hz: check the time column's unit (seconds) "
                        "or the configuration")
    if abs(ratio - 1) > 1e-3:
        return [f"the record is sampled at {rate:.6g} Hz, the configuration says "
                f"{want:g} Hz (sensors.rate): the observer is designed for the record's "
                f"{rate:.6g} Hz"]
    return []


def check_readings(data: SensorData, cfg: ConveyorConfig, *,
                   strict: bool = True) -> tuple[SensorData, list[str]]:
    """Check a whole record against the configured conveyor (see the module docstring).

    Parameters
    ----------
    data : SensorData
    cfg : ConveyorConfig
        The conveyor the record is estimated on.
    strict : bool
        Refuse channels that do not fit the conveyor (else: warn).

    Returns
    -------
    (SensorData, list of str)
        The record with impossible readings treated as missing, and the warnings to show
        (also issued as :class:`~chaintension.errors.DataWarning`).

    Raises
    ------
    DataError
        Too few samples; a time step 1000x off (milliseconds), a sample number as time, or
        a rate 100x off; with ``strict``, a tension or torque channel whose median does not
        fit the conveyor or that is mostly impossible readings, naming the channel and the
        likely cause.
    """
    n = data.time.size
    if n < MIN_ROWS:
        raise DataError(f"the record has {n} samples: too few to estimate (at least "
                        f"{MIN_ROWS}; the filter needs about a second to settle)")
    limits = reading_limits(cfg, data.points)
    notes = _check_rate(data, limits)
    span = float(data.time[-1] - data.time[0])
    if span < 1.0:
        notes.append(f"the record is {span:.3g} s long: the estimate's first part is the "
                     "filter settling, not the chain")
    data, screened = screen_readings(data, limits, strict=strict)
    notes += screened
    if np.isnan(data.torque).all(axis=0).any():
        raise DataError("a torque column has no valid reading; the drive torques are "
                        "required inputs")
    problems: list[str] = []
    f = BAND_FACTOR
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN channels: checked below
        med_t = np.nanmedian(data.tension, axis=0)
        med_s = np.nanmedian(data.speed, axis=0)
        med_q = np.nanmedian(data.torque, axis=0)
    for j, name in enumerate(_names(data)):
        lo, hi = (float(x) for x in limits.tension_band[j])
        m = float(med_t[j])
        if not np.isfinite(m):
            notes.append(f"{name}: no valid reading (the channel is unused)")
            continue
        low, high = lo / f if lo > 0 else -np.inf, hi * f if hi > 0 else np.inf
        if low <= m <= high:
            continue
        hint = _ratio_hint(m, low, high, unit="N",
                           factors=((1e3, "the column is in kN, not N"),
                                    (1e-3, "the column is in mN, not N")))
        hint = hint or ("the file is from another conveyor, or this configuration is not "
                        "the conveyor's")
        problems.append(f"{name}: median reading {m:.4g} N, expected about {lo / 1e3:.4g} "
                        f"to {hi / 1e3:.4g} kN at contact point {int(data.points[j])} "
                        f"(pretension and steady state of {cfg.name!r}): {hint}")
    for d, name in enumerate(TORQUE_COLUMNS):
        m = float(med_q[d])
        ref = float(limits.torque_ref[d])
        low = ref / f if ref > 0 else -limits.torque_rated * f
        high = max(ref, limits.torque_rated) * f
        sign = 0.0 if limits.torque_sign is None else float(limits.torque_sign[d])
        flipped = ref > 0 and sign * m < 0 and abs(m) >= ref / f
        if flipped:
            problems.append(f"{name}: median reading {m:.4g} N m per strand, the steady "
                            f"torque is {sign * ref:.4g} N m: the sign is reversed (the "
                            "drive would be braking the loaded conveyor)")
            continue
        if low <= abs(m) <= high or (ref == 0 and abs(m) <= high):
            continue
        hint = _ratio_hint(abs(m), low, high, unit="N m",
                           factors=((1e3, "the column is in kN m, not N m"),
                                    (1e-3, "the column is in N mm, not N m"),
                                    (1 / limits.strands, "it is the shaft's torque; the "
                                     "table wants the torque per strand")))
        hint = hint or "the file is from another conveyor, or the drive is configured wrong"
        problems.append(f"{name}: median reading {m:.4g} N m per strand, expected about "
                        f"{ref:.4g} N m (steady state; rated {limits.torque_rated:.4g}): "
                        f"{hint}")
    for d, name in enumerate(SPEED_COLUMNS):
        m = float(med_s[d])
        ref = float(limits.speed_ref[d])
        if not np.isfinite(m) or ref <= 0 or ref / f <= abs(m) <= ref * f:
            continue
        hint = _ratio_hint(abs(m), ref / f, ref * f, unit="rad/s",
                           factors=((2 * np.pi / 60, "the column is in rpm, not rad/s"),))
        hint = hint or "the conveyor was not running at its configured speed"
        notes.append(f"{name}: median reading {m:.4g} rad/s, the steady state is {ref:.4g} "
                     f"rad/s: {hint}")
    if problems:
        more = f" (and {len(problems) - 1} more channels)" if len(problems) > 1 else ""
        if strict:
            raise DataError(f"{problems[0]}{more} (to estimate anyway: "
                            "--no-reading-check, or reading_check='warn' from Python)")
        notes += problems
    for note in notes:
        warnings.warn(note, DataWarning, stacklevel=2)
    return data, notes
