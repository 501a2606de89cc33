"""The model-free baseline: the steady profile plus interpolation between sensors.

Every report of an observer should say whether the model adds information to what the
sensors give by themselves. The baseline here is what an engineer would do without a
dynamic model: take the observer model's own steady-state tension profile ``T^ss``
(:meth:`chaintension.model.chain.ChainModel.steady_state`, the slope of the resistance
along each strand and the jumps at the sprockets) and correct it by straight-line
interpolation, along the loop, of each sensor's reading minus that profile. At contact
point ``i`` between neighbouring sensors ``a`` and ``b`` (neighbours around the loop, so the
gap that contains a sprocket is interpolated across it) at loop positions ``x_a < x_i < x_b``:

.. math::

    \\hat T_i(t) = T^{ss}_i + (1 - f_i)\\, d_a(t) + f_i\\, d_b(t), \\qquad
    d_j(t) = y_j(t) - T^{ss}_{p_j}, \\qquad f_i = \\frac{x_i - x_a}{x_b - x_a}.

At a sensor (``f = 0``) the estimate is the reading; a profile that is linear between two
sensors is reproduced exactly.

The 1 sigma
-----------
Between two sensors the deviation ``d(x)`` is modelled as a random walk along the loop,
pinned by the two readings: given both ends it is a Brownian bridge, whose variance at
fraction ``f`` of the gap is ``f (1 - f) v_ab`` where ``v_ab = Var(d_b - d_a)`` over the gap.
``v_ab`` is fitted on the record itself, as the mean square of the neighbours' deviation
difference less the two readings' noise variances (clipped at 0), so a gap over which the
deviation changes much gets a wide band. The readings' own noise adds through the
interpolation weights, so that

.. math::

    \\sigma_i^2 = f (1 - f)\\, v_{ab} + (1 - f)^2 \\sigma_a^2 + f^2 \\sigma_b^2,

with ``sigma_a`` the configured relative noise times the steady tension at the sensor (the
observers' noise model, :mod:`chaintension.observe.system`). At a sensor it is the sensor's
noise. The band is exact for a deviation that is a random walk along the loop with a
constant intensity per gap; a deviation that bends the same way every time (a systematic
profile error) enters ``v_ab`` through the mean square, so the band is not too narrow for
it on average over a gap.

Missing readings are interpolated over: a sample uses the sensors it has, and ``v`` of a
gap between two non-adjacent sensors is fitted from the samples where both are present.
"""

from __future__ import annotations

import dataclasses
import time as _time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import xarray as xr

from ..config import config_to_toml
from ..errors import DataError
from ..io.layout import SensorLayout
from ..io.sensor_table import SensorData
from ..model.chain import ChainModel
from ..model.drives import DRIVES
from ..model.elements import element_table

__all__ = ["BASELINES", "BaselineResult", "GapSpread", "interpolate_estimate",
           "loop_interpolation"]


@dataclass(frozen=True, eq=False)
class BaselineResult:
    """A baseline's estimate over a record, in the observers' result layout.

    Attributes
    ----------
    name : str
        The baseline's name (a key of :data:`BASELINES`).
    model : ChainModel
        The model whose contact points are estimated and whose steady profile is used.
    layout : SensorLayout
    time : ndarray, (T,), s
    tension, tension_std : ndarray, (T, n_obs), N
    residual : ndarray, (T, p)
        Reading minus the steady profile (N) at each tension sensor, 0 for the two
        encoders (``p = q + 2`` as for the observers); 0 where missing.
    measured : ndarray of bool, (T, p)
    speed : ndarray, (T, 2), rad/s
        The encoders' readings (NaN where missing).
    run_s : float
        Wall time, s.
    description : str
        What the tension is (the netCDF ``long_name``).
    attrs : dict
        More global attributes of :meth:`to_xarray` (e.g. what a calibration was fitted
        on); plain numbers and strings.
    fault, fault_at : ndarray, (p,), optional
        The channels a check flagged and when (s, -1 where not); ``None``: no check (the
        interpolation baseline has none; the calibrated estimator's sensor check,
        :mod:`.sensor_check`, sets them).
    """

    name: str
    model: ChainModel
    layout: SensorLayout
    time: np.ndarray
    tension: np.ndarray
    tension_std: np.ndarray
    residual: np.ndarray
    measured: np.ndarray
    speed: np.ndarray
    run_s: float
    description: str = ("estimated link tension (steady profile plus interpolation between "
                        "sensors)")
    attrs: dict = dataclasses.field(default_factory=dict)
    fault: np.ndarray | None = None
    fault_at: np.ndarray | None = None

    @property
    def sensor_fault(self) -> np.ndarray:
        """The channels flagged, ``(p,)`` bool (all ``False`` without a check)."""
        if self.fault is None:
            return np.zeros(self.measured.shape[1], bool)
        return np.asarray(self.fault, dtype=bool)

    @property
    def fault_time(self) -> np.ndarray:
        """When each channel was flagged, ``(p,)`` s (-1 where not)."""
        if self.fault_at is None:
            return np.full(self.measured.shape[1], -1.0)
        return np.asarray(self.fault_at, dtype=float)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple([f"tension_{p}" for p in self.layout.points] + ["speed_head", "speed_tail"])

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        span = float(self.time[-1] - self.time[0]) + 1.0 / self.layout.rate
        return span / max(self.run_s, 1e-12)

    def to_xarray(self) -> xr.Dataset:
        """The estimate in the layout of :meth:`EstimateResult.to_xarray
        <chaintension.observe.estimator.EstimateResult.to_xarray>` (no observer states)."""
        from .._version import __version__

        t = self.model.table
        names = list(self.names)
        coords = {
            "time": ("time", self.time, {"units": "s"}),
            "contact_point": ("contact_point", t.contact_origin.astype(int)),
            "position": ("contact_point", t.contact_position, {"units": "m"}),
            "strand": ("contact_point", t.contact_strand.astype(str)),
            "sensor": ("sensor", names),
            "sensor_point": ("sensor", np.array([*self.layout.points, -1, -1], dtype=int)),
            "drive": ("drive", list(DRIVES)),
        }
        data = {
            "tension": (("time", "contact_point"), self.tension,
                        {"units": "N", "long_name": self.description}),
            "tension_std": (("time", "contact_point"), self.tension_std,
                            {"units": "N", "long_name": "1-sigma of the estimated tension"}),
            "residual": (("time", "sensor"), self.residual,
                         {"long_name": "reading minus the steady profile (0 where not "
                                       "measured; 0 for the encoders)", "units": "N, rad/s"}),
            "measured": (("time", "sensor"), self.measured.astype(np.int8),
                         {"long_name": "1 where the sample was used"}),
            "sensor_fault": (("sensor",), self.sensor_fault.astype(np.int8),
                             {"long_name": "1 where the channel was flagged faulty"}),
            "fault_time": (("sensor",), self.fault_time,
                           {"units": "s", "long_name": "time of the fault flag, -1 if none"}),
            "speed": (("time", "drive"), self.speed, {"units": "rad/s"}),
        }
        attrs = {
            "title": "chaintension estimate",
            "observer": self.name,
            "I0": int(t.I0),
            "n_states": 0,
            "design_s": 0.0,
            "run_s": float(self.run_s),
            "realtime_factor": float(self.realtime_factor),
            "chaintension_version": __version__,
        }
        if self.model.config is not None:
            attrs["config"] = config_to_toml(self.model.config)
        attrs.update(self.attrs)
        return xr.Dataset(data, coords=coords, attrs=attrs)

    def write(self, path) -> None:
        from pathlib import Path

        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        self.to_xarray().to_netcdf(p, engine="netcdf4")


def loop_interpolation(positions: np.ndarray, sensor_positions: np.ndarray,
                       loop_length: float
                       ) -> tuple[sp.csr_array, np.ndarray, np.ndarray, np.ndarray]:
    """Weights of straight-line interpolation around a closed loop between sensors.

    Parameters
    ----------
    positions : ndarray, (n,), m
        Where to interpolate, along the loop in ``[0, loop_length)``.
    sensor_positions : ndarray, (q,), m
        The sensors' positions along the loop (any order, distinct, ``q >= 1``).
    loop_length : float, m

    Returns
    -------
    weights : scipy.sparse.csr_array, (n, q)
        Two non-zeros per row, ``1 - f`` on the sensor behind and ``f`` on the one ahead
        (one sensor: a single weight 1).
    behind, ahead : ndarray of int, (n,)
        The columns of the two neighbouring sensors of each point.
    fraction : ndarray, (n,)
        ``f``: how far along the gap from ``behind`` to ``ahead`` each point lies, in
        ``[0, 1)`` (0 with one sensor).
    """
    xs = np.asarray(sensor_positions, dtype=float)
    x = np.asarray(positions, dtype=float)
    q = xs.size
    order = np.argsort(xs)
    sx = xs[order]
    k = np.searchsorted(sx, x, side="right") - 1  # -1: behind is the last sensor (wraps)
    behind = order[k % q]
    ahead = order[(k + 1) % q]
    gap = np.mod(xs[ahead] - xs[behind], loop_length)
    gap = np.where(gap == 0, loop_length, gap)  # one sensor: the whole loop
    f = np.mod(x - xs[behind], loop_length) / gap
    f = np.where(behind == ahead, 0.0, f)
    rows = np.arange(x.size)
    w = sp.coo_array((np.concatenate([1 - f, f]),
                      (np.concatenate([rows, rows]), np.concatenate([behind, ahead]))),
                     shape=(x.size, q)).tocsr()
    w.sum_duplicates()
    return w, behind, ahead, f


def _full_table(model: ChainModel):
    if model.table.I0 == 1:
        return model.table
    if model.config is None:
        raise DataError("the interpolation baseline of a lumped model needs the model's "
                        "configuration (build_model(cfg, I0=...)) for the sensors' positions")
    return element_table(model.config)


class GapSpread:
    """The readings' spread a stream's interpolation band needs, carried over its blocks.

    :func:`interpolate_estimate`'s band between two sensors uses ``Var(d_b - d_a)`` of the
    record's deviations, and with one sensor left their spread across sensors. A stream
    estimated block by block gives each block these over all the samples so far
    (:meth:`update`, then :meth:`gap_variance` and :meth:`spread`): the last block's are
    the whole record's (tested), and a 20 ms block does not see only its own 20 ms of a
    strand's slow ripple.

    Parameters
    ----------
    q : int
        The tension sensors.
    """

    def __init__(self, q: int) -> None:
        self._d2 = np.zeros((q, q))  # sum over samples of (d_j - d_i)^2 where both are
        self._n2 = np.zeros((q, q))
        self._s2 = 0.0  # sum of d^2 over finite deviations
        self._n = 0

    def update(self, dev: np.ndarray) -> None:
        """Add a block's deviations ``(T, q)`` N (NaN: missing)."""
        ok = ~np.isnan(dev)
        d = np.where(ok, dev, 0.0)
        both = ok[:, :, None] & ok[:, None, :]
        diff = d[:, None, :] - d[:, :, None]  # [t, a, b] = d_b - d_a
        self._d2 += np.einsum("tab,tab->ab", np.where(both, diff, 0.0), diff)
        self._n2 += both.sum(axis=0)
        self._s2 += float(np.sum(d**2))
        self._n += int(ok.sum())

    def gap_variance(self, sig: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``_gap_variance`` over the samples so far, (n,) N^2."""
        with np.errstate(invalid="ignore", divide="ignore"):
            m = np.where(self._n2[a, b] > 0, self._d2[a, b] / np.maximum(self._n2[a, b], 1),
                         np.nan)
        v = np.where(np.isnan(m), 0.0, m - sig[a] ** 2 - sig[b] ** 2)
        return np.where(a == b, 0.0, np.maximum(v, 0.0))

    def spread(self, sig: np.ndarray) -> float:
        """``_spread`` over the samples so far, N."""
        return float(np.sqrt(self._s2 / self._n)) if self._n else float(np.max(sig))


def interpolate_estimate(model: ChainModel, data: SensorData, layout: SensorLayout,
                         gaps: GapSpread | None = None, **_ignored) -> BaselineResult:
    """The interpolation baseline over a record (see the module docstring).

    Parameters
    ----------
    model : ChainModel
        Full or lumped: the estimate is at its contact points, with its steady profile
        (a lumped model's sensors may sit anywhere on the loop).
    data : SensorData
    layout : SensorLayout
        The record's sensors and noise levels (:func:`chaintension.observe.record_layout`).
    gaps : GapSpread, optional
        A stream's: the band's spreads over the samples so far (updated with this
        record's), instead of this record's alone.

    Returns
    -------
    BaselineResult

    Raises
    ------
    DataError
        If the record has no tension sensor, or a sensor is outside the loop.
    """
    t0 = _time.perf_counter()
    pts = np.asarray(data.points, dtype=int)
    if pts.size == 0:
        raise DataError("the interpolation baseline needs at least one tension sensor")
    full = _full_table(model)
    layout.check_loop(full.n)
    tab = model.table
    ss_model = model.steady_state().tension
    if tab.I0 == 1:
        ss_sensor = ss_model[pts]
    else:  # the lumped profile on the full model's contact positions, linear in between
        ss_sensor = _profile_at(model, full.contact_position[pts])
    sx = full.contact_position[pts]
    sig = np.maximum(layout.tension_noise * np.abs(ss_sensor), 1e-6 * tab.pretension)
    dev = data.tension - ss_sensor  # (T, q)
    avail = ~np.isnan(dev)
    if gaps is not None:
        gaps.update(dev)
    spread = _spread(dev, sig) if gaps is None else gaps.spread(sig)
    n_t, q = dev.shape
    tension = np.empty((n_t, tab.n))
    std = np.empty((n_t, tab.n))
    patterns, inverse = np.unique(avail, axis=0, return_inverse=True)
    inverse = np.ravel(inverse)
    for k, pat in enumerate(patterns):
        rows = np.flatnonzero(inverse == k)
        cols = np.flatnonzero(pat)
        if cols.size == 0:  # nothing measured: the profile, with the spread of the readings
            tension[rows] = ss_model
            std[rows] = spread
            continue
        w, behind, ahead, f = loop_interpolation(tab.contact_position, sx[cols],
                                                 full.loop_length)
        tension[rows] = ss_model + (w @ dev[np.ix_(rows, cols)].T).T
        a, b = cols[behind], cols[ahead]
        v = _gap_variance(dev, sig, a, b) if gaps is None else gaps.gap_variance(sig, a, b)
        var = f * (1 - f) * v + (1 - f) ** 2 * sig[a] ** 2 + f**2 * sig[b] ** 2
        if cols.size == 1:
            var = var + spread**2
        std[rows] = np.sqrt(var)
    residual = np.hstack([np.where(avail, dev, 0.0), np.zeros((n_t, 2))])
    measured = np.hstack([avail, ~np.isnan(data.speed)])
    return BaselineResult(name="interpolate", model=model, layout=layout,
                          time=data.time.copy(), tension=tension, tension_std=std,
                          residual=residual, measured=measured, speed=data.speed.copy(),
                          run_s=_time.perf_counter() - t0)


def _profile_at(model: ChainModel, x: np.ndarray) -> np.ndarray:
    """A lumped model's steady profile at loop positions ``x``: linear along each strand
    between its contact points (the strands' ends are contact points of every model)."""
    t = model.table
    ss = model.steady_state().tension
    order = np.argsort(t.contact_position)
    return np.interp(x, t.contact_position[order], ss[order])


def _gap_variance(dev: np.ndarray, sig: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``Var(d_b - d_a)`` of each gap net of the readings' noise, from the record, (n,) N^2."""
    out = np.zeros(a.size)
    for pa, pb in set(zip(a.tolist(), b.tolist(), strict=True)):
        if pa == pb:
            continue
        diff = dev[:, pb] - dev[:, pa]
        diff = diff[~np.isnan(diff)]
        v = float(np.mean(diff**2)) - sig[pa] ** 2 - sig[pb] ** 2 if diff.size else 0.0
        out[(a == pa) & (b == pb)] = max(v, 0.0)
    return out


def _spread(dev: np.ndarray, sig: np.ndarray) -> float:
    """Without a neighbour to interpolate with: the deviations' spread across sensors."""
    finite = dev[~np.isnan(dev)]
    return float(np.sqrt(np.mean(finite**2))) if finite.size else float(np.max(sig))


#: Estimators that are not a gain on the estimation model, by name (the CLI's ``--observer``
#: lists them after :data:`chaintension.observe.OBSERVERS`).
BASELINES: dict[str, Callable[..., BaselineResult]] = {"interpolate": interpolate_estimate}
