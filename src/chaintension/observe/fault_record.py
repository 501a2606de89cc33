"""The fault monitor's rules over a complete record, vectorised.

:func:`record_screen` says which samples the outlier screen may reject from the readings
alone, and :func:`would_flag` whether :class:`~.faults.FaultMonitor` would flag a channel or
declare a plant event over the record; where it would not, the estimator's vectorised path
(:func:`chaintension.observe.estimator.estimate`) gives the monitor's numbers without
running it sample by sample. Each function makes the monitor's comparisons (tested against
it), so a change of a rule in :mod:`.faults` is made here too.
"""

from __future__ import annotations

import numpy as np

from .faults import FaultMonitor, FaultSettings, _baseline_level

__all__ = ["record_screen", "would_flag"]


def record_screen(settings: FaultSettings, raw: np.ndarray, noisy: np.ndarray, *,
                  limits: tuple[np.ndarray, np.ndarray] | None = None,
                  sigma: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """What :meth:`FaultMonitor.screen` can decide about a complete record from the
    readings alone, vectorised.

    Parameters
    ----------
    raw : ndarray, (T, p)
        The readings (complete: no NaN).
    noisy : ndarray of bool, (p,)
    limits, sigma
        As :class:`FaultMonitor`.

    Returns
    -------
    out_of_range : ndarray of bool, (T, p)
        Readings outside the channel's physical range: outliers whatever the filter says.
    gate : ndarray, (p,)
        The jump gate per channel (N or rad/s; ``inf`` where there is none). A reading is
        an outlier also when it differs from the channel's last accepted reading by more
        than ``gate`` while its innovation is beyond ``z_gate`` predicted standard
        deviations; only the filter knows the innovation, so the caller decides those, at
        the samples where ``|raw[k] - raw[k - 1]| > gate`` (and after an outlier, where the
        last accepted reading is older than the previous sample).
    """
    n_t, p = raw.shape
    with np.errstate(invalid="ignore", over="ignore"):
        if limits is None or not settings.enabled:
            out = np.zeros((n_t, p), bool)
        else:
            out = (raw < limits[0]) | (raw > limits[1])
    gate = (np.where(noisy, settings.jump_gate * np.sqrt(2) * np.asarray(sigma, dtype=float),
                     np.inf)
            if sigma is not None and settings.enabled else np.full(p, np.inf))
    return out, gate


def _held_ewma(e2: np.ndarray, skip: np.ndarray, alpha: float) -> np.ndarray:
    """The monitor's exponential moving average of ``e2`` (T, p), held (not updated) where
    ``skip``; those rows are NaN in the result (they are no sample of the channel)."""
    from scipy.signal import lfilter

    b, a = [alpha], [1.0, alpha - 1.0]
    ewma = lfilter(b, a, np.where(skip, 0.0, e2), axis=0)
    for j in np.flatnonzero(skip.any(axis=0)):  # the few channels with outliers: by segment
        col = np.empty(e2.shape[0])
        prev = 0.0
        start = 0
        for k in [*np.flatnonzero(skip[:, j]), e2.shape[0]]:
            if k > start:
                seg, _ = lfilter(b, a, e2[start:k, j], zi=[(1 - alpha) * prev])
                col[start:k] = seg
                prev = seg[-1]
            if k < e2.shape[0]:
                col[k] = np.nan
            start = k + 1
        ewma[:, j] = col
    return np.where(skip, np.nan, ewma)


def would_flag(settings: FaultSettings, time: np.ndarray, e2: np.ndarray, raw: np.ndarray,
               noisy: np.ndarray, dt: float, *, outliers: np.ndarray | None = None,
               sigma: np.ndarray | None = None,
               rest: tuple[float, float] | None = None,
               u: np.ndarray | None = None, load: tuple[float, float] | None = None) -> bool:
    """Whether :class:`FaultMonitor` would flag a channel or declare a plant event over a
    complete record (then the estimate must be run sample by sample).

    Parameters
    ----------
    time : ndarray, (T,), s
    e2 : ndarray, (T, p)
        Normalised squared innovations.
    raw : ndarray, (T, p)
        The readings.
    noisy : ndarray of bool, (p,)
    dt : float, s
    outliers : ndarray of bool, (T, p), optional
        The samples :meth:`FaultMonitor.screen` rejected (see :func:`record_screen`); they
        are left out of every rule, as the monitor leaves them out, and ``outlier_count``
        of them within ``outlier_window_s`` on one channel flag it. None: no outlier.
    sigma, rest
        As :class:`FaultMonitor` (for the at-rest test).
    u : ndarray, (T, 2), optional
        The drive torques (N m per strand), for the plant events of
        :meth:`FaultMonitor.drive`.
    load
        As :class:`FaultMonitor`.

    Vectorised (before the first flag nothing is dropped, reset or held off, so each rule
    can be evaluated over the whole record at once): the same answer as feeding the record
    to the monitor.
    """
    if not settings.enabled:
        return False
    n_t, p = raw.shape
    if u is not None and load is not None and _drive_event(settings, time, u, load):
        return True  # a plant event re-collects the baselines: the monitor must see it
    skip = np.zeros((n_t, p), bool) if outliers is None else np.asarray(outliers, bool)
    c = settings.outlier_count
    for j in np.flatnonzero(skip.sum(axis=0) >= c):  # repeated outliers flag the channel
        times = time[skip[:, j]]
        if (times[c - 1:] - times[:times.size - c + 1] < settings.outlier_window_s).any():
            return True
    alpha = min(1.0, dt / settings.window_s)
    ewma = _held_ewma(e2, skip, alpha)
    elapsed = time - time[0]
    in_base = settings.baseline_mask(elapsed)
    base = _baseline_level(ewma[in_base]) if in_base.any() else np.full(p, np.inf)
    late = settings.testing(elapsed)
    with np.errstate(invalid="ignore"):
        if ((ewma > settings.threshold * base) & late[:, None]).any():
            return True
    # stuck and saturated: a rejected sample neither extends nor breaks a run, so each
    # channel's rule is evaluated on its accepted readings only
    if not skip.any():
        columns = [raw]
    else:
        columns = [raw[~skip[:, j], j][:, None] for j in range(p)]
    for j0, col in enumerate(columns):
        nz = noisy if len(columns) == 1 else noisy[j0:j0 + 1]
        if _stuck_or_saturated(settings, col, nz):
            return True
    if rest is not None:
        probe = FaultMonitor(settings, noisy, dt, sigma=sigma, rest=rest)
        speeds = raw[:, -2:]
        moving = np.flatnonzero(~np.all(np.abs(speeds) < settings.rest_speed * rest[1], axis=1))
        if moving.size and moving[0] > 0:
            for k in range(moving[0] + 1):  # the standstill, then the first moving sample
                if probe._at_rest(raw[k], ~skip[k]).any():
                    return True
    return False


def _drive_event(settings: FaultSettings, time: np.ndarray, u: np.ndarray,
                 load: tuple[float, float]) -> bool:
    """Whether :meth:`FaultMonitor.drive` would declare a plant event over a complete
    record of drive torques ``u`` (T, 2), vectorised with the same comparisons: from
    ``ramp + window_s`` on, each sample's move against the torques of the last
    ``window_s``; the largest over ``baseline_s`` is the running ripple, and a later move
    beyond ``max(load_step * rated, 1.5 * ripple)`` is an event."""
    rated, ramp = load
    if not (np.isfinite(rated) and rated > 0) or time.size < 2:
        return False
    gate = settings.load_step * float(rated)
    start = float(ramp) + settings.window_s
    k0 = int(np.searchsorted(time, start, side="left"))  # first sample with t >= start
    if k0 >= time.size:
        return False
    t = time[k0:]
    v = np.asarray(u, dtype=float)[k0:]
    # the monitor keeps the samples with time >= t - window_s: each sample's window start.
    # A window that reaches back to the first sample is as long as the longest with the
    # padding (the monitor saw nothing before it), so one or two lengths cover the record
    first = np.searchsorted(t, t - settings.window_s, side="left")
    lengths = np.arange(t.size) - first + 1
    whole = first == 0
    longest = int(lengths.max())
    lengths = np.where(whole, longest, lengths)
    moved = np.zeros(t.size)
    pad_hi = np.vstack([np.full((longest - 1, 2), -np.inf), v])
    pad_lo = np.vstack([np.full((longest - 1, 2), np.inf), v])
    for length in np.unique(lengths):
        sel = lengths == length
        hi = pad_hi[longest - length:]
        lo = pad_lo[longest - length:]
        top = np.lib.stride_tricks.sliding_window_view(hi, length, axis=0).max(axis=-1)
        bottom = np.lib.stride_tricks.sliding_window_view(lo, length, axis=0).min(axis=-1)
        moved[sel] = np.maximum(top - v, v - bottom).max(axis=1)[sel]
    calib = t < start + settings.baseline_s
    spread = float(moved[calib].max()) if calib.any() else 0.0
    return bool((moved[~calib] > max(gate, 1.5 * spread)).any())


def _stuck_or_saturated(settings: FaultSettings, raw: np.ndarray, noisy: np.ndarray) -> bool:
    """The stuck and saturated rules over readings ``raw`` (T, p), vectorised."""
    n_t, p = raw.shape
    if n_t == 0:
        return False
    same = np.vstack([np.zeros((1, p), bool), raw[1:] == raw[:-1]])
    # run length of equal consecutive readings
    idx = np.where(~same, np.arange(n_t)[:, None], 0)
    run = np.arange(n_t)[:, None] - np.maximum.accumulate(idx, axis=0)
    if ((run >= settings.flat_samples) & noisy).any():
        return True
    for extreme in (np.maximum, np.minimum):  # saturation: the running extreme recurs
        ext = extreme.accumulate(raw, axis=0)
        hits = (raw == ext) & noisy
        new = np.vstack([np.ones((1, p), bool), ext[1:] != ext[:-1]])
        start = np.maximum.accumulate(np.where(new, np.arange(n_t)[:, None], 0), axis=0)
        csum = np.cumsum(hits, axis=0)
        before = np.take_along_axis(np.vstack([np.zeros((1, p), int), csum]), start, axis=0)
        if ((csum - before) >= settings.flat_samples).any():
            return True
    return False
