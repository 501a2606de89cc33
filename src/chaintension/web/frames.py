"""What the page is sent: the face's layout once, then decimated frames of the estimate.

Pure functions, no server: :func:`face_layout` maps the loop's contact points onto the face
(distance from the head, m, for the carrying and the return strand) and
:func:`face_frame` turns one estimate sample into a JSON-ready frame, decimated on the
server to at most ``max_points`` per strand. Decimation keeps, in each bucket of
neighbouring links, the link with the highest tension (so the maximum is never lost), the
bucket's highest ``tension + 2 sigma`` and lowest ``tension - 2 sigma`` (so the band is never
narrowed), and every sensor's own link.

Units on the wire: tension in kN, positions in m, time in s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import DataError
from ..model.face import FACE_STRANDS, face_distance

__all__ = ["FaceLayout", "Sample", "decimation_buckets", "face_frame", "face_layout"]

#: Strands drawn on the face view, in the page's order.
STRANDS = FACE_STRANDS


@dataclass(frozen=True, eq=False)
class FaceLayout:
    """Where each contact point sits on the face, and the decimation buckets per strand.

    Attributes
    ----------
    contact_point : ndarray of int, (n,)
        Contact points (full-model numbering) in the order of the estimate's columns.
    face_m : ndarray, (n,), m
        Distance from the head along the face.
    strand : ndarray of str, (n,)
        ``"carrying"`` or ``"return"``.
    columns : dict of str to ndarray of int
        Per strand, the estimate's columns ordered from head to tail.
    buckets : dict of str to list of ndarray of int
        Per strand, groups of neighbouring columns (positions in ``columns[strand]``),
        at most ``max_points`` groups.
    sensors : list of dict
        ``name``, ``point``, ``strand``, ``face_m`` of each tension sensor.
    breaking_force : float, N
    levels : dict of str to float
        Alarm levels as shares of the breaking force (``warning``, ``alarm``).
    name : str
        The conveyor's name.
    sensor_columns : frozenset of int
        The estimate's columns that carry a tension sensor.
    """

    contact_point: np.ndarray
    face_m: np.ndarray
    strand: np.ndarray
    columns: dict
    buckets: dict
    sensors: list
    breaking_force: float
    levels: dict
    name: str
    sensor_columns: frozenset = frozenset()

    def column_of(self, point: int) -> int | None:
        """The estimate's column of a contact point, or None when it is not in the layout."""
        hit = np.flatnonzero(self.contact_point == int(point))
        return int(hit[0]) if hit.size else None

    def to_json(self) -> dict:
        """The layout message the page receives once, on connecting."""
        return {
            "type": "layout",
            "name": self.name,
            "breaking_force_kN": self.breaking_force / 1e3,
            "levels": dict(self.levels),
            "face_length_m": float(self.face_m.max()) if self.face_m.size else 0.0,
            "sensors": self.sensors,
            "points": {s: [int(self.contact_point[c]) for c in self.columns[s]]
                       for s in STRANDS},
        }


def decimation_buckets(count: int, max_points: int) -> list[np.ndarray]:
    """Split ``range(count)`` into at most ``max_points`` runs of neighbours.

    >>> [b.tolist() for b in decimation_buckets(5, 2)]
    [[0, 1, 2], [3, 4]]
    """
    if max_points < 1:
        raise DataError(f"max_points = {max_points}: expected at least 1")
    k = min(count, max_points)
    return [b for b in np.array_split(np.arange(count), k) if b.size] if k else []


def face_layout(position: np.ndarray, strand: np.ndarray, contact_point: np.ndarray, *,
                sensor_points=(), breaking_force: float, levels: dict | None = None,
                name: str = "", max_points: int = 800) -> FaceLayout:
    """Map an estimate's contact points onto the face.

    Parameters
    ----------
    position : ndarray, (n,), m
        Position of each contact point along the loop from the head (the result layout's
        ``position`` coordinate).
    strand : ndarray of str, (n,)
        ``"return"`` (head to tail) or ``"carrying"`` (tail to head) per contact point.
    contact_point : ndarray of int, (n,)
    sensor_points : sequence of int
        Contact points with a tension sensor.
    breaking_force : float, N
    levels : dict, optional
        Alarm levels as shares of the breaking force; default ``{}``.
    name : str
    max_points : int
        Points per strand sent to the page (decimation above it).

    Returns
    -------
    FaceLayout

    Raises
    ------
    DataError
        On arrays of different lengths, or a strand label other than the two.
    """
    position = np.asarray(position, dtype=float)
    strand = np.asarray(strand).astype(str)
    contact_point = np.asarray(contact_point, dtype=int)
    if not (position.shape == strand.shape == contact_point.shape) or position.ndim != 1:
        raise DataError(f"position, strand and contact_point must be 1-D of one length, got "
                        f"{position.shape}, {strand.shape}, {contact_point.shape}")
    face = face_distance(position, strand)
    columns = {s: np.flatnonzero(strand == s)[np.argsort(face[strand == s], kind="stable")]
               for s in STRANDS}
    buckets = {s: decimation_buckets(columns[s].size, max_points) for s in STRANDS}
    where = {int(p): j for j, p in enumerate(contact_point)}
    sensors = [{"name": f"tension_{int(p)}", "point": int(p), "strand": str(strand[where[p]]),
                "face_m": float(face[where[p]])}
               for p in sensor_points if int(p) in where]
    return FaceLayout(contact_point=contact_point, face_m=face, strand=strand, columns=columns,
                      buckets=buckets, sensors=sensors, breaking_force=float(breaking_force),
                      levels=dict(levels or {}), name=name,
                      sensor_columns=frozenset(where[int(p)] for p in sensor_points
                                               if int(p) in where))


@dataclass(frozen=True, eq=False)
class Sample:
    """One estimate sample, as the monitor or a history file gives it.

    Attributes
    ----------
    time : float, s
    tension, tension_std : ndarray, (n,), N
        In the layout's column order.
    sensor_fault : dict of str to bool, optional
        Per sensor name, whether it is flagged faulty.
    speed, torque : sequence of 2 floats, optional
        Head and tail, rad/s and N m per strand.
    pretension : float, optional, N
    resistance : sequence of 2 floats, optional
        Return and carrying strand resistance relative to the configured.
    """

    time: float
    tension: np.ndarray
    tension_std: np.ndarray
    sensor_fault: dict | None = None
    speed: tuple | None = None
    torque: tuple | None = None
    pretension: float | None = None
    resistance: tuple | None = None


def _finite(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _kn(a: np.ndarray) -> list:
    return [None if not math.isfinite(v) else round(v / 1e3, 3) for v in a.tolist()]


def face_frame(layout: FaceLayout, sample: Sample) -> dict:
    """One decimated frame of the face view and the trend values, ready for JSON.

    Returns
    -------
    dict
        ``type = "frame"``, ``time``; per strand ``face_m``, ``tension``, ``upper``,
        ``lower`` (kN, decimated); ``max`` and ``min`` (value kN, share of the breaking
        force, position, strand, contact point) over ALL links (not the decimated ones);
        ``sensors`` (name -> faulty); ``speed``, ``torque``, ``pretension_kN``,
        ``resistance`` when given.
    """
    t = np.asarray(sample.tension, dtype=float)
    s = np.asarray(sample.tension_std, dtype=float)
    if t.shape != layout.contact_point.shape or s.shape != t.shape:
        raise DataError(f"a sample of {t.shape[0] if t.ndim else 0} tensions for a layout of "
                        f"{layout.contact_point.size} contact points")
    out: dict = {"type": "frame", "time": float(sample.time)}
    up, lo = t + 2 * s, t - 2 * s
    sensor_cols = layout.sensor_columns
    for name in STRANDS:
        cols = layout.columns[name]
        keep, upper, lower = [], [], []
        for b in layout.buckets[name]:
            c = cols[b]
            j = int(c[np.argmax(t[c])]) if np.isfinite(t[c]).any() else int(c[0])
            keep.append(j)
            upper.append(float(np.nanmax(up[c])) if np.isfinite(up[c]).any() else math.nan)
            lower.append(float(np.nanmin(lo[c])) if np.isfinite(lo[c]).any() else math.nan)
            for k in sorted(sensor_cols.intersection(c.tolist()) - {j}):
                keep.append(int(k))  # a sensor's own link is always drawn
                upper.append(float(up[k]))
                lower.append(float(lo[k]))
        order = np.argsort(layout.face_m[keep], kind="stable")
        keep = np.asarray(keep)[order]
        out[name] = {"face_m": [round(float(x), 3) for x in layout.face_m[keep]],
                     "point": [int(x) for x in layout.contact_point[keep]],
                     "tension": _kn(t[keep]), "upper": _kn(np.asarray(upper)[order]),
                     "lower": _kn(np.asarray(lower)[order])}
    for key, fn in (("max", np.nanargmax), ("min", np.nanargmin)):
        if np.isfinite(t).any():
            j = int(fn(t))
            out[key] = {"kN": round(float(t[j]) / 1e3, 3),
                        "share": float(t[j]) / layout.breaking_force,
                        "face_m": round(float(layout.face_m[j]), 3),
                        "strand": str(layout.strand[j]),
                        "point": int(layout.contact_point[j])}
    out["sensors"] = {k: bool(v) for k, v in (sample.sensor_fault or {}).items()}
    if sample.speed is not None:
        out["speed"] = [_finite(v) for v in sample.speed]
    if sample.torque is not None:
        out["torque"] = [_finite(v) for v in sample.torque]
    if sample.pretension is not None:
        v = _finite(sample.pretension)
        out["pretension_kN"] = None if v is None else v / 1e3
    if sample.resistance is not None:
        out["resistance"] = [_finite(v) for v in sample.resistance]
    return out
