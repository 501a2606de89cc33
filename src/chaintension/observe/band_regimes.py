"""The Kalman observers' 1 sigma calibrated per regime: break-away and running.

The steady Kalman filter's ``tension_std`` is its steady posterior covariance read at every
contact point (:mod:`.contact_tension`), the same at every sample. Measured on face-300
(16 sensors, the lumped truth; MODEL.md section 8b), it is wrong in two ways:

* **break-away** (the first 1.14 s of a 5 s soft start): while part of the chain is still
  at rest, the truth's friction (regularised, ``tanh(v / v_reg)``) is not yet the full
  Coulomb friction the linear model carries from the first sample; the error is 3-5 times
  the band (the median of ``|error| / sigma`` over the loop is 2.5x that of steady running)
  and 2-sigma coverage is 68 % from 0.5 s to 1 s. It ends when the last link moves, not at
  the end of the ramp: from 1.15 s to 5 s (still start-up) the errors are those of steady
  running.
* **running** (the rest of the start-up and steady running): the band is 2-6 times the
  error between the sensors and about right at them (the half 95.45 % quantile of
  ``|error| / sigma`` runs from 0.18 to 1.04 along the loop), so one factor cannot make
  every point's coverage 90-99 %.

So the band is calibrated per regime with a profile along the loop, each fitted on a
*virtual run* of the configured conveyor (:func:`fit_regime_band`): the observer's own
cheap truth plant (``lumped``) from rest through the drive ramp and ``steady_s`` seconds
beyond, sampled with the record's sensor layout and estimated with the record's own
observer. At each contact point ``j`` and regime ``r`` the factor is

.. math::

    f_{r, j} = \\tfrac12 \\, Q_{c}\\left(|\\hat T_j(t) - T_j(t)| / \\sigma_j(t)
               : t \\in r\\right),

half the ``c = 95.45 %`` quantile (:func:`band_factor`; for a Gaussian error of standard
deviation ``k sigma`` it is ``k``), smoothed by a moving mean of ``smooth`` contact
points along each strand (:func:`loop_smooth`). The calibrated band is
``sigma'_j(t) = f_{r(t), j} sigma_j(t)``.

Which regime a sample is in is read from the record (:func:`.breakaway.breakaway_mask`): the
break-away lasts from a standstill (the estimated sprocket speed under ``rest`` times the
set speed) until the sprockets have turned through the break-away angle since it, the
angle they had turned in the virtual run when its last link reached ``moving`` times the
regularisation speed (:func:`.breakaway.breakaway_angle`; 0.30 rad on face-300). A
record that starts moving has no break-away until it stops.

A record off the configured conveyor has other errors than the virtual run; its
innovations show it. With ``widen`` (default) the band is also multiplied by
:func:`widening`: at each tension sensor ``sqrt(max(1, NIS / NIS_0))``, the record's
normalised innovation squared (a trailing 0.1 s mean, :func:`windowed_nis`) over the
virtual run's in the same regime, linear between neighbouring sensors round the loop; the
factors are fitted on top of the virtual run's own widening. Regime and widening are
causal, so :meth:`RegimeBand.stream` applies the band block by block with the whole
record's numbers (:func:`chaintension.observe.streaming.estimate_to_file`).

Measured (``benchmarks/band_regimes.py``; coverage overall [worst, best point]): face-300
start-up 94.0 [80.6, 100] % before, 95.5 [93.5, 97.5] % after; steady 99.9 [94.2, 100] %
before, 95.4 [93.2, 97.9] % after; the paper conveyor's 95.6 [93.3, 97.3] and 95.5
[94.1, 96.7] %. Held out (0.7 x coal, 0.8 x pretension) the bar of 90-99 % at every point
is met in some windows only: the table and why in MODEL.md section 8b.
"""

from __future__ import annotations

import dataclasses
import time as _time
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, DataError
from ..io.sensors import synthesize
from ..model.chain import build_model
from ..simulation.band import TRUTH_BAND, truth_in_band
from ..simulation.plants import PLANTS
from ..simulation.run import simulate
from .band_widening import nis_series, sensor_nis, trailing_mean, widening, windowed_nis
from .breakaway import breakaway_angle, breakaway_mask, regime_block
from .design import ObserverDesign
from .estimator import EstimateResult, estimate

__all__ = ["BAND_REGIME_ATTRS", "BandSettings", "BandStream", "REGIMES", "RegimeBand",
           "TWO_SIGMA", "band_factor", "fit_regime_band", "loop_smooth",
           "regime_band_from_run"]

#: The share of a Gaussian within +-2 sigma: what a calibrated 2-sigma band holds.
TWO_SIGMA = 0.9545

#: The regimes a band is calibrated in, in the order of :attr:`RegimeBand.factor`'s rows.
REGIMES = ("break-away", "running")

#: The ``band_regime`` variable's attributes (an estimate with a calibrated band).
BAND_REGIME_ATTRS = {"long_name": "1 in the break-away, 0 running "
                                  "(chaintension.observe.band_regimes)"}


def _whole(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


@dataclass(frozen=True)
class BandSettings:
    """How a regime band is fitted (validated on construction).

    Attributes
    ----------
    coverage : float
        The share of errors the 2-sigma band is to hold at each contact point and regime
        (``0.5 <= coverage < 1``); 0.9545 (:data:`TWO_SIGMA`).
    smooth : int
        Contact points of the moving mean along each strand the factors are smoothed by
        (odd, >= 1). 1 by default, none: the profile's sharp part is real (the factor is
        about 1 at a sensor and 0.05-0.1 a few links from it on the paper conveyor, the
        same to 0.03 from three noise seeds), and smoothing it over 5 or more points left
        points under 90 % (MODEL.md section 8b).
    steady_s : float, s
        The virtual run goes on this long after the configured drive ramp (``> 0``); 2 s.
    plant : str
        The virtual run's truth plant, a key of
        :data:`chaintension.simulation.plants.PLANTS`; ``"lumped"``.
    seed : int
        Seed of the virtual run's sensor noise (``>= 0``).
    moving : float
        A link moves at ``moving`` times the regularisation speed of the friction
        (``> 0``): the break-away ends in the virtual run when the last link does. 3.
    rest : float
        The sprockets are at rest under ``rest`` times the set speed (``0 < rest < 1``);
        0.01.
    truth_band : float or None, Hz
        The virtual truth is judged in this band (:mod:`chaintension.simulation.band`), as
        ``evaluate`` judges estimates; ``None``: the raw truth.
    widen : bool
        :meth:`RegimeBand.apply` widens the band where and when the record's innovations
        say the model is worse than on the virtual run (:func:`widening`); default ``True``.
    window_s : float, s
        The trailing window of the innovations' moving mean (:func:`windowed_nis`,
        ``>= 0``: 0 is one sample); 0.1 s.
    """

    coverage: float = TWO_SIGMA
    smooth: int = 1
    steady_s: float = 2.0
    plant: str = "lumped"
    seed: int = 2000
    moving: float = 3.0
    rest: float = 0.01
    truth_band: float | None = TRUTH_BAND
    widen: bool = True
    window_s: float = 0.1

    def __post_init__(self):
        if not (np.isfinite(self.coverage) and 0.5 <= self.coverage < 1):
            raise ConfigError(f"band coverage = {self.coverage!r}: expected a share in "
                              "[0.5, 1)")
        if not _whole(self.smooth) or self.smooth < 1 or self.smooth % 2 == 0:
            raise ConfigError(f"band smooth = {self.smooth!r}: expected an odd whole number "
                              "of contact points >= 1")
        if not (np.isfinite(self.steady_s) and self.steady_s > 0):
            raise ConfigError(f"band steady_s = {self.steady_s!r}: expected seconds > 0")
        if self.plant not in PLANTS:
            raise ConfigError(f"band plant = {self.plant!r}: expected one of "
                              f"{', '.join(PLANTS)}")
        if not _whole(self.seed) or self.seed < 0:
            raise ConfigError(f"band seed = {self.seed!r}: expected a whole number >= 0")
        if not (np.isfinite(self.moving) and self.moving > 0):
            raise ConfigError(f"band moving = {self.moving!r}: expected a multiple of the "
                              "regularisation speed > 0")
        if not (np.isfinite(self.rest) and 0 < self.rest < 1):
            raise ConfigError(f"band rest = {self.rest!r}: expected a share of the set speed "
                              "in (0, 1)")
        if self.truth_band is not None and not (np.isfinite(self.truth_band)
                                                and self.truth_band > 0):
            raise ConfigError(f"band truth_band = {self.truth_band!r}: expected Hz > 0 (or "
                              "None: the raw truth)")
        if not isinstance(self.widen, (bool, np.bool_)):
            raise ConfigError(f"band widen = {self.widen!r}: expected True or False")
        if not (np.isfinite(self.window_s) and self.window_s >= 0):
            raise ConfigError(f"band window_s = {self.window_s!r}: expected seconds >= 0")


def band_factor(error: np.ndarray, sigma: np.ndarray, *, coverage: float = TWO_SIGMA,
                axis: int | None = 0) -> np.ndarray:
    """Half the ``coverage`` quantile of ``|error| / sigma`` (pure).

    The factor that makes ``factor * sigma`` a 2-sigma band holding ``coverage`` of the
    errors: for ``error ~ N(0, (k sigma)**2)`` and ``coverage = 0.9545`` it tends to ``k``.

    Parameters
    ----------
    error : ndarray, (T, m), N
    sigma : ndarray, broadcastable to ``error``, N
        The band's 1 sigma, > 0.
    coverage : float
    axis : int or None
        Over which axis the quantile is taken (0: one factor per column; ``None``: one).

    Returns
    -------
    ndarray, (m,) (``axis=0``), or float (``axis=None``)

    Raises
    ------
    DataError
        No sample, a sigma that is not positive, or a non-finite error.
    """
    error = np.asarray(error, dtype=float)
    sigma = np.broadcast_to(np.asarray(sigma, dtype=float), error.shape)
    if error.size == 0 or (axis is not None and error.shape[axis] == 0):
        raise DataError("band_factor: no sample to take the quantile of")
    if not (np.isfinite(sigma).all() and (sigma > 0).all()):
        raise DataError("band_factor: sigma must be finite and > 0 everywhere")
    if not np.isfinite(error).all():
        raise DataError("band_factor: the errors must be finite")
    return 0.5 * np.quantile(np.abs(error) / sigma, coverage, axis=axis)


def loop_smooth(values: np.ndarray, width: int, strand=None) -> np.ndarray:
    """Moving mean of ``width`` (odd) neighbours along each strand (pure), ``(m,)``.

    The window does not cross a sprocket (the tension and its band jump there: on face-300
    the factor goes from 0.56 to 1.04 between the last carrying point and the first return
    one): each run of equal ``strand`` labels is smoothed on its own, its ends padded with
    their own values. ``strand=None``: one strand. A constant comes back unchanged.

    Raises
    ------
    DataError
        A width that is not an odd whole number >= 1, or labels of another length.
    """
    values = np.asarray(values, dtype=float)
    if not _whole(width) or width < 1 or width % 2 == 0:
        raise DataError(f"loop_smooth: width = {width!r}: expected an odd whole number >= 1")
    strand = np.zeros(values.size, int) if strand is None else np.asarray(strand)
    if strand.shape != values.shape:
        raise DataError(f"loop_smooth: {strand.size} strand labels for {values.size} values")
    out = values.copy()
    if width == 1 or values.size == 0:
        return out
    half = width // 2
    cut = np.flatnonzero(strand[1:] != strand[:-1]) + 1
    for a, b in zip(np.r_[0, cut], np.r_[cut, values.size], strict=True):
        part = np.pad(values[a:b], half, mode="edge")
        out[a:b] = np.convolve(part, np.full(width, 1.0 / width), mode="valid")
    return out


@dataclass(frozen=True, eq=False)
class RegimeBand:
    """A band calibration per regime: factors on the observer's 1 sigma.

    Attributes
    ----------
    contact_point : ndarray of int, (m,)
        The observer model's contact points (full-model numbering).
    factor : ndarray, (2, m)
        The factor at each contact point in each regime of :data:`REGIMES` (break-away,
        running).
    angle : float, rad
        The break-away angle: the sprockets' turn from a standstill to the end of the
        break-away.
    rest_speed : float, rad/s
        Under this mean sprocket speed the conveyor is at rest.
    breakaway_s : float, s
        When the virtual run's break-away ended.
    samples : ndarray of int, (2,)
        The virtual run's samples in each regime (a regime without any keeps factor 1).
    nis : ndarray, (2, q)
        The virtual run's mean NIS of each tension sensor in each regime
        (:func:`sensor_nis`; NaN where a regime has no sample, or for a time-varying
        design): what :meth:`apply` compares the record's with.
    sensor_index : ndarray of int, (q,)
        The sensors' indices among ``contact_point``.
    fit_s : float, s
        What the virtual run and the fit cost (wall time).
    settings : BandSettings
    """

    contact_point: np.ndarray
    factor: np.ndarray
    angle: float
    rest_speed: float
    breakaway_s: float
    samples: np.ndarray
    nis: np.ndarray
    sensor_index: np.ndarray
    fit_s: float
    settings: BandSettings

    def regime(self, result: EstimateResult) -> np.ndarray:
        """The break-away samples of an estimate, ``(T,)`` bool
        (:func:`.breakaway.breakaway_mask`)."""
        return breakaway_mask(result.time, result.speed, angle=self.angle,
                              rest_speed=self.rest_speed)

    def widening(self, result: EstimateResult) -> np.ndarray:
        """The record's widening, ``(T, m)``: :func:`widening` of its :func:`windowed_nis`
        against the virtual run's NIS in each sample's regime (ones where
        ``settings.widen`` is off or the design is time-varying)."""
        return _widening(result, self.regime(result), self.nis, self.sensor_index,
                         self.settings)

    def stream(self) -> BandStream:
        """A :class:`BandStream`: this band applied to consecutive blocks of a record."""
        return BandStream(self)

    def apply(self, result: EstimateResult) -> EstimateResult:
        """The estimate with its band calibrated: ``tension_std`` times the factor of each
        sample's regime at each contact point, and times the record's :meth:`widening`
        (:meth:`stream` with the record as one block).

        Raises
        ------
        DataError
            An estimate at other contact points or sensors than the band's.
        """
        return self.stream().apply(result)[0]

    def calibrated_dataset(self, result: EstimateResult):
        """The estimate with its band calibrated (:meth:`apply`) as an
        :class:`xarray.Dataset` (``result.to_xarray()``'s layout), with the band's
        attributes (:meth:`attrs`), ``band_record_widening_max`` (``(2,)``: the record's
        largest widening in the break-away and running, 1 where it has no such sample) and
        ``band_regime`` (1 in the break-away) per sample.

        Raises
        ------
        DataError
            As :meth:`apply`.
        """
        brk = self.regime(result)
        wide = self.widening(result)
        peak = np.array([float(wide[m].max()) if m.any() else 1.0 for m in (brk, ~brk)])
        ds = self.apply(result).to_xarray()
        ds.attrs.update(self.attrs())
        ds.attrs["band_record_widening_max"] = peak
        ds["band_regime"] = ("time", brk.astype(np.int8), BAND_REGIME_ATTRS)
        return ds

    def _check(self, result: EstimateResult) -> None:
        s = result.design.system
        pts = s.model.table.contact_origin.astype(int)
        if not np.array_equal(pts, self.contact_point):
            raise DataError(f"the band was fitted at {self.contact_point.size} contact points, "
                            f"the estimate has {pts.size}: fit it for the estimate's observer")
        if s.n_outputs - 2 != self.sensor_index.size:
            raise DataError(f"the band was fitted with {self.sensor_index.size} tension "
                            f"sensors, the estimate has {s.n_outputs - 2}")

    def attrs(self) -> dict:
        """What an estimate file records of the band (netCDF attributes, ``band_*``)."""
        s = self.settings
        out = {"band_calibration": "regimes (chaintension.observe.band_regimes)",
               "band_regimes": ", ".join(REGIMES),
               "band_breakaway_angle_rad": float(self.angle),
               "band_rest_speed_rad_s": float(self.rest_speed),
               "band_virtual_breakaway_s": float(self.breakaway_s),
               "band_virtual_plant": s.plant, "band_coverage": float(s.coverage),
               "band_smooth_points": int(s.smooth), "band_widen": int(bool(s.widen)),
               "band_widen_window_s": float(s.window_s),
               "band_fit_s": float(self.fit_s)}
        for name, f, n in zip(("breakaway", "running"), self.factor, self.samples,
                              strict=True):
            out[f"band_factor_{name}"] = np.asarray(f, dtype=float)
            out[f"band_factor_{name}_range"] = np.array([f.min(), np.median(f), f.max()])
            out[f"band_samples_{name}"] = int(n)
        out["band_virtual_nis_breakaway"] = np.asarray(self.nis[0], dtype=float)
        out["band_virtual_nis_running"] = np.asarray(self.nis[1], dtype=float)
        return out


def _window(settings: BandSettings, dt: float) -> int:
    return max(1, int(round(settings.window_s / dt)))


def _widening(result, brk, nis, at, settings) -> np.ndarray:
    m = result.tension_std.shape[1]
    if not settings.widen or result.design.time_varying:
        return np.ones((result.time.size, m))
    ref = np.where(brk[:, None], nis[0], nis[1])
    return widening(windowed_nis(result, _window(settings, result.design.system.dt)), ref,
                    at, m)


class BandStream:
    """A :class:`RegimeBand` applied to an estimate block by block (a long record's
    :func:`chaintension.observe.streaming.estimate_to_file`, or a live stream): the regime
    and the widening are causal, so consecutive blocks get what the whole record would.

    Made by :meth:`RegimeBand.stream`; :meth:`apply` takes the blocks in order.
    """

    def __init__(self, band: RegimeBand) -> None:
        self.band = band
        self._regime = None
        self._tail = None

    def apply(self, result: EstimateResult) -> tuple[EstimateResult, np.ndarray]:
        """The next block with its band calibrated, and its break-away samples ``(T,)``.

        Raises
        ------
        DataError
            An estimate at other contact points or sensors than the band's.
        """
        b = self.band
        b._check(result)
        brk, self._regime = regime_block(result.time, result.speed, b.angle, b.rest_speed,
                                          self._regime)
        scale = np.where(brk[:, None], b.factor[0], b.factor[1])
        if b.settings.widen and not result.design.time_varying:
            nis, used = nis_series(result)
            window = _window(b.settings, result.design.system.dt)
            mean, self._tail = trailing_mean(nis, used, window, self._tail)
            ref = np.where(brk[:, None], b.nis[0], b.nis[1])
            scale *= widening(mean, ref, b.sensor_index, b.contact_point.size)
        return dataclasses.replace(result, tension_std=result.tension_std * scale), brk


def regime_band_from_run(result: EstimateResult, truth, *,
                         settings: BandSettings | None = None, fit_s: float = 0.0
                         ) -> RegimeBand:
    """Fit the band on one estimated run and its truth (the fit alone, no simulation).

    Parameters
    ----------
    result : EstimateResult
        The observer's estimate of the run (from rest).
    truth : xarray.Dataset
        The run's truth (``tension(time, contact_point)``, ``velocity(time, element)``, the
        layout of :func:`chaintension.simulation.run.simulate`), at the estimate's times.
    settings : BandSettings, optional
    fit_s : float, s
        What making the run cost, recorded in the band.

    Raises
    ------
    DataError
        A model without a configuration, a run that does not end moving, a truth that does
        not cover the estimate.
    """
    settings = settings or BandSettings()
    model = result.design.system.model
    cfg = model.config
    if cfg is None:
        raise DataError("the band needs the observer model's configuration (build_model(cfg))")
    t0 = _time.perf_counter()
    rest_speed = settings.rest * float(cfg.drive.speed)
    moving = settings.moving * float(cfg.friction.regularisation_speed)
    vel = truth["velocity"].interp(time=result.time).values
    t_b, angle = breakaway_angle(result.time, result.speed, vel, moving_speed=moving)
    pts = model.table.contact_origin.astype(int)
    band = settings.truth_band
    act, _, _ = truth_in_band(truth, pts, result.time, band,
                              margin=None if band is None else max(0.25, 5.0 / band))
    if np.isnan(act).any():
        raise DataError("the truth does not cover the estimate's time")
    err = result.tension - act
    brk = breakaway_mask(result.time, result.speed, angle=angle, rest_speed=rest_speed)
    q = result.design.system.n_outputs - 2
    factor = np.ones((2, pts.size))
    nis = np.full((2, q), np.nan)
    samples = np.array([brk.sum(), (~brk).sum()])
    at = np.minimum(np.searchsorted(pts, np.asarray(result.design.system.layout.points,
                                                     dtype=int)), pts.size - 1)
    if not result.design.time_varying:
        for i, sel in enumerate((brk, ~brk)):
            if sel.any():
                nis[i] = sensor_nis(result, sel)
    # the factors are fitted on top of the run's own widening, so that a record like the
    # run gets the band the run was fitted to
    sigma = result.tension_std * _widening(result, brk, nis, at, settings)
    for i, sel in enumerate((brk, ~brk)):
        if sel.any():
            f = band_factor(err[sel], sigma[sel], coverage=settings.coverage)
            factor[i] = loop_smooth(f, settings.smooth, model.table.contact_strand)
    return RegimeBand(contact_point=pts, factor=factor, angle=angle, rest_speed=rest_speed,
                      breakaway_s=t_b, samples=samples, nis=nis, sensor_index=at,
                      fit_s=fit_s + _time.perf_counter() - t0, settings=settings)


def fit_regime_band(design: ObserverDesign, *, settings: BandSettings | None = None,
                    say=None) -> RegimeBand:
    """Fit the band of an observer on a virtual run of its configured conveyor.

    The run: ``settings.plant`` simulated from rest for the configured drive ramp plus
    ``settings.steady_s`` at the observer's sample rate, sampled with the observer's sensor
    layout (noise seeded ``settings.seed``), estimated by ``design`` itself; then
    :func:`regime_band_from_run`.

    Parameters
    ----------
    design : ObserverDesign
        The record's observer (:func:`chaintension.observe.design_for_data`); its model's
        configuration is the conveyor of the virtual run.
    settings : BandSettings, optional
    say : callable, optional
        Told what the run will be and what it cost.

    Returns
    -------
    RegimeBand

    Raises
    ------
    DataError
        As :func:`regime_band_from_run`.
    """
    settings = settings or BandSettings()
    model = design.system.model
    cfg = model.config
    if cfg is None:
        raise DataError("the band needs the observer model's configuration (build_model(cfg))")
    layout = design.system.layout
    duration = float(cfg.drive.ramp_time) + settings.steady_s
    if say is not None:
        say(f"band calibration: a {duration:g} s virtual run ({settings.plant} plant, "
            f"{cfg.n_elements} links at {layout.rate:g} Hz), then the observer on it")
    t0 = _time.perf_counter()
    truth = simulate(build_model(cfg), duration=duration, plant=settings.plant,
                     sample_rate=layout.rate).to_xarray()
    t_sim = _time.perf_counter() - t0
    data = synthesize(truth, layout, rng=np.random.default_rng(settings.seed))
    result = estimate(design, data)
    band = regime_band_from_run(result, truth, settings=settings,
                                fit_s=_time.perf_counter() - t0)
    if say is not None:
        lo, hi = band.factor.min(axis=1), band.factor.max(axis=1)
        say(f"band calibration: {band.fit_s:.1f} s (simulation {t_sim:.1f} s); break-away "
            f"until {band.breakaway_s:.3g} s ({band.angle:.3g} rad turned), factor "
            f"{lo[0]:.2f}-{hi[0]:.2f}; running {lo[1]:.2f}-{hi[1]:.2f}")
    return band
