"""The sensor fault monitor: stuck, saturated and drifting channels.

Sensor faults are flagged from the residuals and the raw readings (:class:`FaultSettings`),
and a flagged channel is no longer used:

- **stuck or saturated:** the readings repeat exactly for ``flat_samples`` samples although
  the channel's noise is not zero;
- **residual change:** the channel's normalised squared residual, averaged over
  ``window_s`` (an exponential moving average), exceeds ``threshold`` times the channel's
  own mean over the baseline period ``[warmup_s, warmup_s + baseline_s)`` from the first
  sample. One channel is flagged at a time, the one furthest above its baseline; the other
  channels' averages restart from their baselines, and no channel is flagged by this test
  for ``window_s`` after (a faulty channel pulls its neighbours' estimates, and with them
  their residuals, until it is dropped).

The residual test compares each channel with itself, not with the filter's predicted
innovation variance: a truth plant that differs from the observer's model (the
multibody prototype's chordal ripple, strongest next to the sprockets) raises some
channels' residuals far above the prediction, steadily, and an absolute test then drops
healthy sensors; the filter's conservative process noise, on the other hand, makes the
predicted variance too large for an absolute test to see a bias of a few per cent. Measured
on the paper preset (8 sensors, 1 % noise): healthy channels stay below 1.6 times their
baseline against both the lumped and the prototype truth (I0 = 1 to 8); a 2 kN bias
(4 % of the tension) reaches 15 to 24 times. A channel already faulty during its baseline
period is caught only by the stuck and saturated test.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DataError

__all__ = ["FaultSettings", "FaultMonitor", "would_flag", "noisy_channels"]


@dataclass(frozen=True)
class FaultSettings:
    """Thresholds of the sensor fault monitor (see the module docstring)."""

    window_s: float = 0.25
    threshold: float = 8.0
    flat_samples: int = 25
    warmup_s: float = 0.5
    baseline_s: float = 1.0
    enabled: bool = True

    def __post_init__(self) -> None:
        for name in ("window_s", "threshold", "warmup_s", "baseline_s"):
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


def noisy_channels(system) -> np.ndarray:
    """Which outputs of an observer system have measurement noise, (p,) bool (a noiseless
    channel may repeat its reading without being stuck)."""
    p = system.n_outputs
    return np.concatenate([np.full(p - 2, system.layout.tension_noise),
                           np.full(2, system.layout.speed_noise)]) > 0


class FaultMonitor:
    """The monitor's state over a stream of samples (see the module docstring).

    Parameters
    ----------
    settings : FaultSettings
    noisy : ndarray of bool, (p,)
        Channels with measurement noise (:func:`noisy_channels`).
    dt : float
        Sample interval, s.

    Attributes
    ----------
    flagged : ndarray of bool, (p,)
    fault_time : ndarray, (p,), s (-1 where no flag)
    """

    def __init__(self, settings: FaultSettings, noisy: np.ndarray, dt: float) -> None:
        self.settings = settings
        p = noisy.size
        self._noisy = noisy
        self._alpha = min(1.0, dt / settings.window_s)
        self._t0: float | None = None
        self._ewma = np.zeros(p)
        self._base_sum = np.zeros(p)
        self._base_count = np.zeros(p, dtype=int)
        self._holdoff = -np.inf
        self._run = np.zeros(p, dtype=int)
        self._last = np.full(p, np.nan)
        self.flagged = np.zeros(p, dtype=bool)
        self.fault_time = np.full(p, -1.0)

    def observe(self, t: float, y: np.ndarray, nu: np.ndarray, available: np.ndarray,
                var: np.ndarray) -> None:
        """Take one sample: raw readings ``y`` (p,), innovations ``nu`` and their predicted
        variances ``var`` (noise units), and which channels were ``available``; flag what
        the rules say."""
        f = self.settings
        if self._t0 is None:
            self._t0 = t
        if not f.enabled:
            return
        alpha = self._alpha
        e2 = np.where(available, nu**2 / var, 0.0)
        self._ewma = np.where(available, (1 - alpha) * self._ewma + alpha * e2, self._ewma)
        same = available & (y == self._last)
        # a missing sample is no evidence that the reading changed: it keeps the run
        self._run = np.where(same, self._run + 1, np.where(available, 0, self._run))
        self._last = np.where(available, y, self._last)
        stuck = self._noisy & (self._run >= f.flat_samples) & ~self.flagged
        elapsed = np.array(t - self._t0)
        if f.baseline_mask(elapsed):
            self._base_sum += e2
            self._base_count += available
        new = stuck
        if f.testing(elapsed) and t >= self._holdoff:
            base = np.maximum(self._base_sum / np.maximum(self._base_count, 1), _BASELINE_FLOOR)
            ratio = np.where(available & ~self.flagged & (self._base_count > 0),
                             self._ewma / base, 0.0)
            j = int(np.argmax(ratio))
            if ratio[j] > f.threshold:
                new = new.copy()
                new[j] = True
                self._holdoff = t + f.window_s
                self._ewma = np.where(new, self._ewma, base)
        if new.any():
            self.flagged |= new
            self.fault_time[new] = t


def would_flag(settings: FaultSettings, time: np.ndarray, e2: np.ndarray, raw: np.ndarray,
               noisy: np.ndarray, dt: float) -> bool:
    """Whether :class:`FaultMonitor` would flag any channel over a complete record.

    Parameters
    ----------
    time : ndarray, (T,), s
    e2 : ndarray, (T, p)
        Normalised squared innovations.
    raw : ndarray, (T, p)
        The readings.
    noisy : ndarray of bool, (p,)
    dt : float, s

    Vectorised (the first flag needs no sample-by-sample state: before it nothing is
    dropped, reset or held off), so the same answer as feeding the record to the monitor.
    """
    from scipy.signal import lfilter

    alpha = min(1.0, dt / settings.window_s)
    ewma = lfilter([alpha], [1.0, alpha - 1.0], e2, axis=0)
    elapsed = time - time[0]
    in_base = settings.baseline_mask(elapsed)
    base = np.maximum(e2[in_base].mean(axis=0) if in_base.any() else np.inf, _BASELINE_FLOOR)
    late = settings.testing(elapsed)
    n_t = time.size
    same = np.vstack([np.zeros((1, raw.shape[1]), bool), raw[1:] == raw[:-1]])
    # run length of equal consecutive readings
    idx = np.where(~same, np.arange(n_t)[:, None], 0)
    run = np.arange(n_t)[:, None] - np.maximum.accumulate(idx, axis=0)
    return bool(((ewma > settings.threshold * base) & late[:, None]).any()
                or ((run >= settings.flat_samples) & noisy).any())
