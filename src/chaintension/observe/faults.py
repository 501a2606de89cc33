"""The sensor fault monitor: outliers rejected, faulty channels flagged and dropped.

Each sample of each channel is first screened (:meth:`FaultMonitor.screen`, before the
filter's update); a sample that fails is an **outlier**: it is not used, and the channel is
not dropped for it. A channel is **flagged** (and no longer used) by any of:

- **outliers that repeat:** ``outlier_count`` outliers within ``outlier_window_s``. A
  sample is an outlier when it is outside the channel's physical range
  (:func:`channel_limits`, from the configured conveyor: a tension below
  ``-range_low`` times the pretension or above ``range_high`` times the larger of the
  pretension and the steady peak, capped at the breaking force; a sprocket speed beyond
  ``speed_high`` times the nominal speed), or when it jumps from the channel's last
  accepted reading by more than ``jump_gate`` times the increment's noise
  (``sqrt(2)`` times the configured 1-sigma) while its innovation is beyond ``z_gate``
  predicted standard deviations. A chain's tension cannot jump by 20 noise levels in one
  sample and the model not see it coming, a sensor's spike or dropout can. A sign flip, a
  x10 gain, a sprocket speed read x2, spikes and a 1e300 cell are caught so; one odd sample
  (a 5 N or 0 reading, one 1e300) is rejected alone;
- **stuck:** the readings repeat exactly for ``flat_samples`` samples although the channel's
  noise is not zero;
- **saturated:** the channel's largest (or smallest) reading so far recurs exactly
  ``flat_samples`` times, not necessarily in a row (a rail value among noisy readings);
  neither rule judges a tension reading of zero or less: that is a slack chain (after a
  break the slack sensors read their zero, exactly where the noise scales with the
  reading), a state of the chain and not of the sensor; a sensor dead at zero on a running
  chain is far outside its prediction, which the residual test below sees;
- **wrong at rest:** while the record starts at standstill (both sprocket speeds below
  ``rest_speed`` times the nominal speed) every tension sensor reads the same tension up to
  the noise and the start-up wave; one that differs from the median of all by more than
  ``rest_tolerance`` times the pretension (and 6 noise levels) over those samples is
  flagged when the conveyor starts. This is what catches a bias present from the first
  sample, which the residual test below, comparing a channel with itself, cannot see;
- **residual change:** the channel's normalised squared residual, averaged over
  ``window_s`` (an exponential moving average; outliers excluded), exceeds ``threshold``
  times the channel's own level over a baseline period of ``baseline_s`` (the first starts
  ``warmup_s`` after the first sample; the level is the 25th percentile of the average
  over the period, so a fault that starts within the period's last three quarters is
  still seen). One channel is flagged at a time, the one furthest
  above its baseline; then every other channel collects a new baseline (the filter without
  the flagged channel has other residuals) before this test runs again.

The residual test compares each channel with itself, not with the filter's predicted
innovation variance: a truth plant that differs from the observer's model (the
multibody prototype's chordal ripple, strongest next to the sprockets) raises some
channels' residuals far above the prediction, steadily, and an absolute test then drops
healthy sensors; the filter's conservative process noise, on the other hand, makes the
predicted variance too large for an absolute test to see a bias of a few per cent. Measured
on the paper preset (8 sensors, 1 % noise): healthy channels stay below 1.6 times their
baseline against both the lumped and the prototype truth (I0 = 1 to 8); a 2 kN bias
(4 % of the tension) reaches 15 to 24 times; healthy increments stay below 7 times their
noise (tension) and 12 times (speed, prototype truth), against the jump gate of 20.

A change of the **plant** is not a sensor fault, and the monitor tells them apart by
what a sensor cannot do: a tension sensor's fault cannot move the drive torques, and it
corrupts one channel, not several at once. So a **plant event** is declared when

- a drive torque (an input of the filter, per strand) moves by more than ``load_step``
  times the rated torque per strand within ``window_s`` (a jam, a coal heap, a load step:
  the chain's resistance changed, and the drives took it up), and by more than 1.5 times
  the largest such move of the running torques over ``baseline_s`` after the start-up
  ramp (their own ripple: the multibody prototype's polygon action moves them by 3 to 4
  kN m within 0.25 s on the paper preset, whose rated torque is 5 kN m per strand), or
- jumps (as above) come from two or more tension channels within ``window_s`` (a step of
  the chain's tension runs along the loop at the wave speed and reaches the neighbouring
  sensors within milliseconds; a faulty sensor's spike stays on its channel), or
- the residual change of the test below is shared: at least half of the (three or more)
  tension channels are above half the threshold at once and none is above 4 times their
  median (a pretension loss raises every tension channel's residual alike; a biased
  sensor pulls its neighbours up too, but stays far above them: a 10 kN step on one of 8
  sensors, 501 times its baseline against a median of 17).

From a plant event until ``window_s`` after the last one, jumps are not outliers (the
filter follows the real step), repeated outliers are forgotten, and no channel is flagged
by the residual test; the baselines are then collected anew (the filter's residual levels
after a change of the plant are not those before). Without this the monitor took the
event's signature for the fault of the sensor nearest to it (measured on the paper
preset: a x5 coal heap over 2 m flagged the sensor 1.4 m before it by repeated jumps
within 6 ms, before the drives' torque had moved; a x200 jam flagged the sensor next to
it by the residual test). Range outliers, stuck and saturated readings are judged as
always: no plant event makes a reading outside the physics plausible.

The same rules over a complete record, vectorised (the estimator's fast path), are in
:mod:`.fault_record`.

Known limits: a bias present from the first sample of a record that starts in running
(not at standstill) is not caught; a sensor noisier than configured may see its larger
jumps rejected as outliers (the innovation gate keeps those the model predicts); a reading
quantised more coarsely than its noise may look saturated.
"""

from __future__ import annotations

import math
import warnings
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..errors import DataError

__all__ = ["FaultSettings", "FaultMonitor", "channel_limits", "noisy_channels"]


@dataclass(frozen=True)
class FaultSettings:
    """Thresholds of the sensor fault monitor (see the module docstring)."""

    window_s: float = 0.25
    threshold: float = 8.0
    flat_samples: int = 25
    warmup_s: float = 0.5
    baseline_s: float = 1.0
    jump_gate: float = 20.0
    z_gate: float = 3.0
    outlier_count: int = 5
    outlier_window_s: float = 1.0
    range_low: float = 0.25
    range_high: float = 4.0
    speed_high: float = 1.5
    rest_speed: float = 0.01
    rest_tolerance: float = 0.1
    load_step: float = 0.05
    enabled: bool = True

    def __post_init__(self) -> None:
        if not (isinstance(self.outlier_count, (int, np.integer)) and self.outlier_count >= 1):
            raise DataError(f"FaultSettings.outlier_count = {self.outlier_count!r}: expected "
                            "an integer >= 1")
        for name in ("window_s", "threshold", "warmup_s", "baseline_s", "jump_gate", "z_gate",
                     "outlier_window_s", "range_low", "range_high", "speed_high",
                     "rest_speed", "rest_tolerance", "load_step"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise DataError(f"FaultSettings.{name} = {value!r}: expected a number > 0")
        if not (isinstance(self.flat_samples, (int, np.integer)) and self.flat_samples >= 2):
            raise DataError(f"FaultSettings.flat_samples = {self.flat_samples!r}: expected "
                            "an integer >= 2")

    def baseline_mask(self, elapsed: np.ndarray) -> np.ndarray:
        """Samples (by time since the first, s) in the baseline period."""
        return (elapsed >= self.warmup_s) & (elapsed < self.warmup_s + self.baseline_s)

    def testing(self, elapsed: np.ndarray) -> np.ndarray:
        """Samples (by time since the first, s) at which the residual test runs."""
        return elapsed >= self.warmup_s + self.baseline_s


#: Floor of a channel's baseline normalised residual power (a noiseless channel).
_BASELINE_FLOOR = 1e-6
#: The baseline level is this percentile of the windowed residual power over the baseline
#: period, not its mean: a fault that starts in the last three quarters of the period (a
#: step at 1 s) leaves it at the healthy level, where a mean would take half the fault in.
_BASELINE_PERCENTILE = 25.0


def _baseline_level(ewma: np.ndarray) -> np.ndarray:
    """Baseline level per channel from the windowed power over the period, (T, p) -> (p,)."""
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a channel missing all the period
        level = np.nanpercentile(ewma, _BASELINE_PERCENTILE, axis=0)
    return np.maximum(np.where(np.isnan(level), np.inf, level), _BASELINE_FLOOR)


def noisy_channels(system) -> np.ndarray:
    """Which outputs of an observer system have measurement noise, (p,) bool (a noiseless
    channel may repeat its reading without being stuck)."""
    p = system.n_outputs
    return np.concatenate([np.full(p - 2, system.layout.tension_noise),
                           np.full(2, system.layout.speed_noise)]) > 0


def channel_limits(system, settings: FaultSettings) -> tuple[np.ndarray, np.ndarray]:
    """Physical range of each channel's reading, from the configured conveyor.

    Parameters
    ----------
    system : ObserverSystem
    settings : FaultSettings

    Returns
    -------
    lo, hi : ndarray, (p,)
        Tension rows in N: ``-range_low P`` to ``min(range_high max(P, T_ss), breaking
        force)`` (``P`` the pretension, ``T_ss`` the steady peak tension); speed rows in
        rad/s: ``-speed_high`` to ``speed_high`` times the nominal sprocket speed. Each side
        is widened by 6 noise levels.
    """
    model = system.model
    p = system.n_outputs
    pre = float(model.table.pretension)
    peak = max(pre, float(model.steady_state().tension.max()))
    cfg = model.config
    high = settings.range_high * peak
    if cfg is not None:
        high = min(high, float(cfg.chain.breaking_force))
    omega = float(model.drive.speed)
    lo = np.concatenate([np.full(p - 2, -settings.range_low * pre),
                         np.full(2, -settings.speed_high * omega)])
    hi = np.concatenate([np.full(p - 2, high), np.full(2, settings.speed_high * omega)])
    margin = 6 * np.asarray(system.y_sigma, dtype=float)
    return lo - margin, hi + margin


class FaultMonitor:
    """The monitor's state over a stream of samples (see the module docstring).

    Parameters
    ----------
    settings : FaultSettings
    noisy : ndarray of bool, (p,)
        Channels with measurement noise (:func:`noisy_channels`).
    dt : float
        Sample interval, s.
    limits : tuple of ndarray, optional
        ``(lo, hi)`` physical range per channel (:func:`channel_limits`); none if omitted.
    sigma : ndarray, (p,), optional
        1-sigma noise per channel (N, rad/s), for the jump gate; no jump gate if omitted.
    rest : tuple, optional
        ``(pretension N, nominal sprocket speed rad/s)`` for the at-rest test; none if omitted.
    load : tuple, optional
        ``(rated drive torque per strand N m, start-up ramp time s)`` for the plant events
        of the drive torques (:meth:`drive`; judged from ``window_s`` after the ramp, whose
        acceleration torque is the drives' command, not a change of the plant); none if
        omitted.

    Attributes
    ----------
    flagged : ndarray of bool, (p,)
    fault_time : ndarray, (p,), s (-1 where no flag)
    outliers : ndarray of int, (p,)
        Samples rejected as outliers so far, per channel.
    plant_events : int
        Samples at which a plant event was declared (see the module docstring).
    plant_time : float, s
        Time of the last plant event (NaN before any).
    """

    def __init__(self, settings: FaultSettings, noisy: np.ndarray, dt: float, *,
                 limits: tuple[np.ndarray, np.ndarray] | None = None,
                 sigma: np.ndarray | None = None, rest: tuple[float, float] | None = None,
                 load: tuple[float, float] | None = None) -> None:
        self.settings = settings
        p = noisy.size
        rated, ramp = load if load is not None else (np.inf, 0.0)
        self._load_gate = (settings.load_step * float(rated) if np.isfinite(rated)
                           and rated > 0 else np.inf)
        self._load_from = float(ramp) + settings.window_s
        self._u_spread = 0.0
        self._u_max: list[deque] = [deque(), deque()]
        self._u_min: list[deque] = [deque(), deque()]
        self._plant_until = -np.inf
        self._last_jump = np.full(p, -np.inf)
        self.plant_events = 0
        self.plant_time = np.nan
        self._noisy = noisy
        self._alpha = min(1.0, dt / settings.window_s)
        self._t0: float | None = None
        self._ewma = np.zeros(p)
        self._base_values: list[np.ndarray] = []
        self._base = np.full(p, np.inf)
        self._base_count = np.zeros(p, dtype=int)
        self._base_from = settings.warmup_s  # s since the first sample
        self._holdoff = -np.inf
        self._run = np.zeros(p, dtype=int)
        self._last = np.full(p, np.nan)
        self._lo, self._hi = limits if limits is not None else (np.full(p, -np.inf),
                                                                 np.full(p, np.inf))
        # a noiseless channel (its sigma a floor, not a noise) has no jump gate
        self._jump = (np.where(noisy, settings.jump_gate * np.sqrt(2)
                               * np.asarray(sigma, dtype=float), np.inf)
                      if sigma is not None else np.full(p, np.inf))
        self._var: np.ndarray | None = None
        self._accepted = np.full(p, np.nan)
        self._outlier_times: list[list[float]] = [[] for _ in range(p)]
        self._max = np.full(p, -np.inf)
        self._min = np.full(p, np.inf)
        self._at_max = np.zeros(p, dtype=int)
        self._at_min = np.zeros(p, dtype=int)
        self._rest = rest
        self._rest_open = rest is not None
        self._rest_sum = np.zeros(p)
        self._rest_count = 0
        self.flagged = np.zeros(p, dtype=bool)
        self.fault_time = np.full(p, -1.0)
        self.outliers = np.zeros(p, dtype=int)

    # ------------------------------------------------------------------ plant events
    def drive(self, t: float, u: np.ndarray) -> None:
        """Take the drive torques of a sample (N m per strand, (2,), NaN held), before
        :meth:`screen`: a move of more than ``load_step`` of the rated torque within
        ``window_s`` is a plant event."""
        f = self.settings
        if not f.enabled or not np.isfinite(self._load_gate) or t < self._load_from:
            return
        # the largest and smallest torque within window_s, per drive: monotonic queues,
        # O(1) per sample (the estimator's loop runs this at the sensor rate)
        lo = t - f.window_s
        moved = 0.0
        for d, v in enumerate(np.asarray(u, dtype=float).tolist()):
            if not math.isfinite(v):
                continue
            top, bottom = self._u_max[d], self._u_min[d]
            while top and top[-1][1] <= v:
                top.pop()
            top.append((t, v))
            while bottom and bottom[-1][1] >= v:
                bottom.pop()
            bottom.append((t, v))
            while top[0][0] < lo:
                top.popleft()
            while bottom[0][0] < lo:
                bottom.popleft()
            moved = max(moved, top[0][1] - v, v - bottom[0][1])
        if t < self._load_from + f.baseline_s:
            # the running torques' own ripple (a multibody chain's polygon action moves
            # them by most of the rated torque): what a plant event must exceed
            self._u_spread = max(self._u_spread, moved)
            return
        if moved > max(self._load_gate, 1.5 * self._u_spread):
            self._plant_event(t)

    def _plant_event(self, t: float) -> None:
        """The plant changed at ``t``: hold the flags and re-collect the baselines."""
        f = self.settings
        self.plant_events += 1
        self.plant_time = t
        self._plant_until = t + f.window_s
        for times in self._outlier_times:
            times.clear()
        t0 = self._t0 if self._t0 is not None else t
        self._base_from = max(self._plant_until - t0, f.warmup_s)
        self._base_values = []
        self._base = np.full(self._base.size, np.inf)
        self._base_count[:] = 0

    # ------------------------------------------------------------------ before the update
    def screen(self, t: float, y: np.ndarray, nu: np.ndarray, available: np.ndarray
               ) -> np.ndarray:
        """Which available readings of this sample are outliers, (p,) bool, judged before
        the filter's update: ``y`` the raw readings, ``nu`` the innovations (noise units)
        against the prediction. Outliers are counted; repeated ones flag the channel."""
        f = self.settings
        if self._t0 is None:
            self._t0 = t
        out = np.zeros(y.size, dtype=bool)
        if not f.enabled:
            return out
        with np.errstate(invalid="ignore", over="ignore"):
            out = available & ((y < self._lo) | (y > self._hi))
            if self._var is not None:
                jump = np.abs(y - self._accepted) > self._jump
                big = np.abs(nu) > f.z_gate * np.sqrt(self._var)
                jumps = available & jump & big & ~out & ~self.flagged
                if jumps.any():
                    self._last_jump[jumps] = t
                    recent = self._last_jump[:-2] >= t - f.window_s
                    if recent.sum() >= 2:  # a step of the chain's tension, not a spike
                        self._plant_event(t)
                    if t > self._plant_until:
                        out |= jumps
        out &= ~self.flagged
        self._accepted = np.where(available & ~out, y, self._accepted)
        if out.any():
            self.outliers += out
            new = np.zeros_like(out)
            for j in np.flatnonzero(out):
                times = self._outlier_times[j]
                times.append(t)
                while times and times[0] <= t - f.outlier_window_s:
                    times.pop(0)
                new[j] = len(times) >= f.outlier_count
            self._flag(new, t)
        return out

    # ------------------------------------------------------------------ after the update
    def observe(self, t: float, y: np.ndarray, nu: np.ndarray, available: np.ndarray,
                var: np.ndarray) -> None:
        """Take one sample after the update: raw readings ``y`` (p,), innovations ``nu`` and
        their predicted variances ``var`` (noise units), and which channels were
        ``available`` (outliers excluded); flag what the rules say."""
        f = self.settings
        if self._t0 is None:
            self._t0 = t
        self._var = np.asarray(var, dtype=float)
        if not f.enabled:
            return
        alpha = self._alpha
        with np.errstate(over="ignore"):
            e2 = np.where(available, nu**2 / var, 0.0)
        self._ewma = np.where(available, (1 - alpha) * self._ewma + alpha * e2, self._ewma)
        same = available & (y == self._last)
        # a missing sample is no evidence that the reading changed: it keeps the run
        self._run = np.where(same, self._run + 1, np.where(available, 0, self._run))
        self._last = np.where(available, y, self._last)
        slack = np.zeros(y.size, dtype=bool)
        with np.errstate(invalid="ignore"):
            slack[:-2] = available[:-2] & (y[:-2] <= 0.0)  # a slack chain, not a stuck sensor
        new = self._noisy & (self._run >= f.flat_samples) & ~self.flagged & ~slack
        new |= self._saturated(y, available)
        elapsed = t - self._t0
        new |= self._at_rest(y, available)
        if self._base_from <= elapsed < self._base_from + f.baseline_s:
            self._base_values.append(np.where(available, self._ewma, np.nan))
            self._base_count += available
        elif self._base_values:  # the baseline period is over: its level, once
            self._base = _baseline_level(np.array(self._base_values))
            self._base_values = []
        if elapsed >= self._base_from + f.baseline_s and t >= self._holdoff \
                and t > self._plant_until:
            base = self._base
            ratio = np.where(available & ~self.flagged & ~new & (self._base_count > 0),
                             self._ewma / base, 0.0)
            tension = self._noisy[:-2] & ~self.flagged[:-2]
            shared = (ratio[:-2] > f.threshold / 2) & tension
            common = tension.sum() >= 3 and 2 * shared.sum() >= tension.sum() and \
                ratio.max() < 4 * np.median(ratio[:-2][tension])
            if ratio.max() > f.threshold and common:
                self._plant_event(t)  # a change common to the chain, not one sensor's
            elif ratio.max() > f.threshold:
                # the faulty channel pulls its neighbours' residuals up too, by less: of the
                # channels well above their own baselines, the one whose residual rose most
                # (a drift that began in the baseline period inflates its own baseline, so
                # the ratio alone can point at a neighbour)
                rise = np.where(ratio > f.threshold / 2, self._ewma - base, -np.inf)
                j = int(np.argmax(rise))
                new = new.copy()
                new[j] = True
                self._holdoff = t + f.window_s
        self._flag(new, t)

    def _saturated(self, y: np.ndarray, available: np.ndarray) -> np.ndarray:
        with np.errstate(invalid="ignore"):
            up = available & (y > self._max)
            down = available & (y < self._min)
            self._at_max = np.where(up, 1, self._at_max + (available & (y == self._max)))
            self._at_min = np.where(down, 1, self._at_min + (available & (y == self._min)))
        self._max = np.where(up, y, self._max)
        self._min = np.where(down, y, self._min)
        n = self.settings.flat_samples
        low = self._at_min >= n
        low[:-2] &= ~(self._min[:-2] <= 0.0)  # a recurring zero tension: a slack chain
        return self._noisy & ~self.flagged & ((self._at_max >= n) | low)

    def _at_rest(self, y: np.ndarray, available: np.ndarray) -> np.ndarray:
        new = np.zeros(y.size, dtype=bool)
        if not self._rest_open:
            return new
        pre, omega = self._rest
        speeds = y[-2:]
        still = bool(available[-2:].any() and np.all(
            np.abs(speeds[available[-2:]]) < self.settings.rest_speed * omega))
        tension = available[:-2]
        if still and tension.all():
            self._rest_sum[:-2] += y[:-2]
            self._rest_count += 1
            return new
        if still:  # a missing tension at rest: not counted, the test waits
            return new
        self._rest_open = False  # the conveyor has started: judge the standstill once
        if self._rest_count >= 5 and y.size - 2 >= 3:
            mean = self._rest_sum[:-2] / self._rest_count
            dev = np.abs(mean - np.median(mean))
            tol = max(self.settings.rest_tolerance * pre, 0.0)
            sig = 6 * self._jump[:-2] / (self.settings.jump_gate * np.sqrt(2))
            bad = dev > np.maximum(tol, np.where(np.isfinite(sig), sig, 0.0))
            if bad.sum() == 1:  # one sensor off the others: that one (several: no verdict)
                new[:-2] = bad
        return new & ~self.flagged

    def _flag(self, new: np.ndarray, t: float) -> None:
        if not new.any():
            return
        self.flagged |= new
        self.fault_time[new] = t
        # the filter without the flagged channel has other residuals: collect new baselines
        elapsed = t - (self._t0 if self._t0 is not None else t)
        # not before the warm-up: the start-up transient is no baseline
        self._base_from = max(elapsed, self.settings.warmup_s)
        self._base_values = []
        self._base = np.full(self._base.size, np.inf)
        self._base_count[:] = 0
