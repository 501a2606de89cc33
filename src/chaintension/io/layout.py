"""Sensor layouts: where the tension sensors sit on the loop and how noisy every channel
is (:class:`SensorLayout`), at equal intervals or as the configuration says.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import ConveyorConfig
from ..errors import DataError, plain

__all__ = ["SensorLayout", "equal_interval_points", "equal_interval_layout",
           "layout_from_config"]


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

