"""The calibrated estimator's sensor check: each tension sensor against its prediction from
the others, and a sensor that leaves it flagged and dropped.

Why a check of its own: the Kalman observers' fault monitor (:mod:`.faults`) judges each
reading against the observer model's prediction, whose error against a chain with
sprockets is several kN; a 2 kN bias hides in it (on the paper conveyor, 8 sensors, the
`prototype` and `multibody` truths: a 2 kN step on any one sensor was flagged at none of
I0 = 1, 4, 8). The calibration predicts a sensor it is not given to a few hundred newtons
(its held-out-sensor maps, :class:`.calibration.Calibration`, ``check_weights``), so the
same test against that prediction sees a 2 kN bias.

The test, per sensor ``i`` over a record (causal, sample by sample):

- the residual ``e_i(t)``: the reading minus its prediction from the other sensors (their
  interpolation plus the held-out map);
- its moving mean over :data:`FLAG_WINDOW` (0.1 s), ``m_i(t)``, and over
  :data:`LONG_WINDOW` (0.3 s), ``M_i(t)``: the sensor noise averages out, a bias does not;
- ``m_i`` against ``sigma_i``, the RMS of the same moving mean on the calibration's
  virtual runs, each run predicted by the maps fitted on the other runs
  (``Calibration.check_mean_rms``), and ``M_i`` against ``Sigma_i``, the same over the
  long window and over the runs' samples the check would judge (below;
  ``Calibration.check_long_rms``; a calibration without it, a file written before it,
  judges the short window alone);
- judged only where the chain runs (:func:`judged_samples`): from the configured drive
  ramp's end after the record's first sample, at half the nominal speed or more, and
  after one window. In the start-up the held-out prediction is poor (on the multibody
  plant's paper conveyor a truth with 30 % less coal than configured put the tail
  sprocket's sensor past 5 sigma in the first milliseconds of the ramp, and, dropped,
  its loss cost the estimate 1.6 % RMS); a record that starts while the chain runs
  loses the check for its first ramp time only;
- which sensor: a bias ``b`` on sensor ``j`` moves every residual, ``m = S[:, j] b``:
  its own by ``b`` (``S[j, j] = 1``: a sensor's prediction does not use its own reading),
  the others' by their predictions' sensitivity to reading ``j`` (the interpolation
  weight and the held-out map's weight on ``j``'s deviation; the lagged differences of a
  constant bias vanish). The test is the generalized likelihood ratio of one biased
  sensor, with the residuals independent of scale ``sigma``: for each ``j``,
  ``g_j = (s_j^T m)^2 / (s_j^T s_j)``, ``s_j = S[:, j] / sigma``, ``m`` scaled by
  ``sigma`` likewise, in each window with its own scale; a sensor is flagged at the first
  sample where the largest ``g_j`` over the sensors and the two windows exceeds
  ``FLAG_SIGMA^2`` (5 sigma), and it is the ``j`` of that largest ``g_j``. Once ``j`` is
  flagged, the sensors whose residual it moves by more than a fifth of itself
  (``|S[i, j]| > 0.2``: its neighbours) are no longer judged (blind); their readings stay
  in use. Its bias stays in the others' residuals, so the later tests take it as an
  unknown: each ``s_k`` is projected off the flagged sensors' (blinded) signatures
  before ``g_k``. Without that a 2 kN bias on one sensor of the paper conveyor
  (multibody, 15 % under the configured speed) flagged a far one 0.8 s later
  (``|S| = 0.13`` of 2 kN is 2.6 of the long window's sigmas there, on top of the
  model-form error).

Why two windows: at the sprockets (points 0 and 73 of the paper conveyor, 8 sensors) the
held-out prediction's moving mean over 0.1 s is good only to 760-870 N on the virtual
runs (multibody plant), so that a 2 kN bias there is under 5 sigma even with its
neighbours' residuals: the short window alone missed it on every truth. The error there is
mostly faster than a few tenths of a second (the pocket frequency's polygon action, the
waves off the wheels) and, on the runs, largest in the start-up: over 0.3 s and over the
samples the check judges its RMS is 240-320 N at those sensors (over all samples 510-620
N), against which a 2 kN bias is 6-8 sigma. The slow model-form error that no window
averages away is in ``Sigma`` too, since it is measured on runs held out by run. The
window's length was chosen on the paper conveyor's multibody truths alone (``paper``,
``coal-30%-off``, ``pretension-20%-off``, ``speed-15%-off``), among 0.2, 0.3, 0.35, 0.4 and
0.45 s: over 0.2 s a bias at point 73 took 0.47 s (the bar is 0.5 s); the worst delay
over 0.3, 0.35, 0.4 and 0.45 s was 0.27, 0.27, 0.29 and 0.33 s, and the healthy records'
largest statistic (below) at most 2.7, 3.0, 3.2 and 2.7 sigma: 0.3 s has the shortest
delay with the smallest healthy statistic. The short window stays for the sensors between
the sprockets, which it finds in 0.04-0.08 s.

What a flag does (:meth:`.calibration.Calibration.apply`): the sensor's readings from the
flag on are taken as missing: the baseline interpolates over its neighbours, the features
take the baseline's value there, and those samples get the wider band of a missing reading.

Thresholds: :data:`FLAG_SIGMA` and :data:`FLAG_WINDOW` were set on the calibration's own
virtual runs' statistics (a normal moving mean passes 5 sigma about once in 3.5 million
windows), then judged on truths the calibration has not seen
(``benchmarks/prototype_variants.py``: false flags on healthy records, and the delay of a
2 kN bias). The long window's scale is its runs' statistic likewise; no threshold is set
on a truth.

Measured (``python benchmarks/sensor_check_bias.py``: multibody truths of 5 s on multibody
calibrations, 8 sensors, a 2 kN bias on each sensor in turn from 2 s and from 3 s; the
largest statistic of the healthy record in sigmas, the threshold 5):

- tuned on (the paper conveyor): ``paper``, ``coal-30%-off``, ``pretension-20%-off``,
  ``speed-15%-off``: no flag on the healthy records (largest statistic 1.9-2.7); the bias
  found on 8 of 8 sensors from either start, always the right one and no other, worst
  delay 0.16-0.27 s (at the sprockets' points 0 and 73 0.13-0.27 s, elsewhere
  0.04-0.13 s). The short window alone: 6 of 8, points 0 and 73 missed on every one.
- held out (not looked at while choosing): ``pockets-9-coal+30%-off`` no flag (2.3), 8 of
  8, worst 0.20 s (the short window alone: 8 of 8 but point 73 after 0.73 and 1.40 s);
  ``centre-15.2m-pretension-15%-off`` no flag (1.9), 8 of 8, worst 0.17 s (alone: 6 of 8,
  points 0 and 101 missed); ``all-off`` no flag (2.5), 8 of 8, worst 0.27 s (alone: 6 of
  8); ``pockets-6`` no flag (1.2), **6 of 8: points 0 and 73 missed**, the others within
  0.26 s (alone: 5 of 8, 91 missed too, 109 after 0.60 s). On the 6-pocket conveyor the
  sprocket sensors' held-out error is slow: its judged moving-mean RMS is 970 and 800 N
  over 0.3 s and stays 730-820 N over 0.41 s (one pocket period) and 0.82 s, so that
  2 kN there is 2.5 sigma over any window; it needs a better prediction there, not a
  longer window.
- the ``prototype`` plant (``--plant prototype``): ``paper`` and ``pockets-9`` no flag
  (2.3, 2.7), 8 of 8, worst 0.21 and 0.14 s (alone: 6 of 8, points 0 and 73 missed).
- the truths of their configuration, run after the rule was fixed: ``pockets-9``,
  ``centre-15.2m``, ``pretension-35kN`` no flag (2.0-2.5), 8 of 8 within 0.20 s;
  ``pockets-8`` no flag (3.4), but from 3 s point 54's bias flagged point 36, **the wrong
  sensor** (36's long-window scale is 46 N, 54's 114 N: 54's bias moves 36's residual
  more, in sigmas, than its own, and the healthy error decided; the short window alone
  found it in 0.04 s); ``speed-0.75`` no flag (2.2), 8 of 8 but point 73 from 3 s **after
  0.65 s** (its pocket period, 0.47 s, is longer than the window); ``pretension-60kN``:
  its calibration's ``pretension x1.25`` multibody run has zero tension throughout (let
  through by :func:`.calibration_runs.check_run`), its scales 9-68 kN (0.1 s) and
  1.8-14 kN (0.3 s): nothing found.
"""

from __future__ import annotations

import numpy as np

__all__ = ["FLAG_SIGMA", "FLAG_WINDOW", "LONG_WINDOW", "check_means", "flag_sensors",
           "judged_samples", "moving_mean", "moving_mean_rms", "window_samples"]

#: The residual's moving mean is taken over this window, s.
FLAG_WINDOW = 0.1

#: ... and over this longer one, s, judged against its own scale (see the module docstring).
LONG_WINDOW = 0.3

#: A sensor is flagged when its residual's moving mean exceeds this many of its sigmas.
FLAG_SIGMA = 5.0


def moving_mean(e: np.ndarray, k: int) -> np.ndarray:
    """The causal moving mean of ``e`` over ``k`` samples along time, NaN skipped (pure).

    Parameters
    ----------
    e : ndarray, (T,) or (T, q)
    k : int
        Window in samples (``>= 1``); the first ``k - 1`` samples average what there is.

    Returns
    -------
    ndarray, the shape of ``e``
        NaN where the window holds no finite sample.
    """
    x = np.asarray(e, dtype=float)
    ok = np.isfinite(x)
    s = np.cumsum(np.where(ok, x, 0.0), axis=0)
    c = np.cumsum(ok, axis=0).astype(float)
    s[k:] = s[k:] - s[:-k]
    c[k:] = c[k:] - c[:-k]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(c > 0, s / c, np.nan)


def moving_mean_rms(residuals: list[np.ndarray], k: int,
                    judged: list[np.ndarray] | None = None) -> float:
    """RMS over runs of the moving mean (``k`` samples) of each run's residual (pure).

    Parameters
    ----------
    residuals : list of ndarray, each (T_r,)
        One residual series per run.
    k : int
    judged : list of ndarray, each (T_r,) bool, optional
        Only these samples of each run's moving mean count (all if none is judged
        anywhere); every sample by default.
    """
    means = [moving_mean(np.ravel(r), k) for r in residuals]
    if judged is not None and any(np.any(j) for j in judged):
        means = [m[np.asarray(j, dtype=bool)] for m, j in zip(means, judged, strict=True)]
    return float(np.sqrt(np.nanmean(np.concatenate(means) ** 2)))


def window_samples(window: float, rate: float) -> int:
    """A window of ``window`` s at ``rate`` Hz in samples, at least 1 (pure)."""
    return max(1, int(round(window * rate)))


def check_means(residuals: np.ndarray, data, cfg, windows) -> np.ndarray:
    """The residuals' moving means over each window, NaN where not judged,
    ``(w, T, q)`` N.

    Parameters
    ----------
    residuals : ndarray, (T, q), N
    data : SensorData
        A missing tension reading is not judged at its sample.
    cfg : ConveyorConfig or None
        For :func:`judged_samples`.
    windows : sequence of int
        In samples.
    """
    out = []
    for k in windows:
        m = moving_mean(residuals, k)
        m[np.isnan(np.asarray(data.tension, dtype=float))] = np.nan
        m[~judged_samples(data, cfg, k)] = np.nan
        out.append(m)
    return np.array(out)


def judged_samples(data, cfg, window: int, *, offset: int = 0,
                   first_time: float | None = None) -> np.ndarray:
    """Where the sensor check judges a record, ``(T,)`` bool (see the module docstring).

    Parameters
    ----------
    data : SensorData
    cfg : ConveyorConfig or None
        Its ``drive.ramp_time`` (s) and ``drive.speed`` (rad/s); ``None``: every sample
        after the first window.
    window : int
        The moving mean's window, samples.
    offset : int
        The samples before ``data`` (a stream's earlier blocks): the first window counts
        from the stream's first sample.
    first_time : float, s, optional
        The stream's first sample's time (default ``data``'s first).
    """
    t = np.asarray(data.time, dtype=float)
    ok = offset + np.arange(t.size) >= window
    if cfg is not None and t.size:
        t0 = float(t[0]) if first_time is None else float(first_time)
        ok &= t >= t0 + float(cfg.drive.ramp_time)
        with np.errstate(invalid="ignore"):
            speed = np.nanmean(np.abs(np.asarray(data.speed, dtype=float)), axis=1)
        ok &= np.nan_to_num(speed) >= 0.5 * float(cfg.drive.speed)
    return ok


def flag_sensors(mean: np.ndarray, sigma: np.ndarray, sensitivity: np.ndarray | None = None,
                 *, threshold: float = FLAG_SIGMA, already: np.ndarray | None = None
                 ) -> np.ndarray:
    """The first sample at which each sensor is flagged, by the rule of the module
    docstring (pure).

    Parameters
    ----------
    mean : ndarray, (T, q) or (w, T, q)
        Each sensor's residual moving mean (N; NaN: not judged there), over one window or
        over each of ``w`` windows.
    sigma : ndarray, (q,) or (w, q)
        Its reference RMS over each window (N, > 0).
    sensitivity : ndarray, (q, q), optional
        ``S[i, j]``: how much a bias on sensor ``j`` moves sensor ``i``'s residual
        (``S[j, j] = 1``); the identity (each sensor judged alone) by default.
    threshold : float
        In sigmas.
    already : ndarray of bool, (q,), optional
        Sensors flagged before these samples (a stream's earlier blocks): not candidates,
        not judged, their neighbours blind and their signatures projected out, as if
        flagged at the first sample. So a record in blocks, each given the sensors the
        blocks before it flagged, is flagged as the whole record is.

    Returns
    -------
    ndarray of int, (q,)
        The sample index of each sensor's flag, ``-1`` where not flagged (and for the
        ``already`` flagged): the first sample where the largest ``g_j`` over the
        candidates and the windows exceeds ``threshold**2``.

    Raises
    ------
    ValueError
        ``sigma`` not one row per window of ``mean``.
    """
    m = np.asarray(mean, dtype=float)
    sig = np.asarray(sigma, dtype=float)
    if m.ndim == 2:
        m = m[None]
    if sig.ndim == 1:
        sig = sig[None]
    if m.ndim != 3 or sig.shape != (m.shape[0], m.shape[2]):
        raise ValueError(f"sigma has shape {np.shape(sigma)}, the moving means "
                         f"{np.shape(mean)}: one (q,) row per window wanted")
    z = m / sig[:, None, :]
    _, n, q = z.shape
    sens = np.eye(q) if sensitivity is None else np.asarray(sensitivity, dtype=float)
    s = sens[None] / sig[:, :, None]  # a bias's signature in each window, scaled
    flag = np.full(q, -1)
    flagged = np.zeros(q, bool) if already is None else np.asarray(already, bool).copy()
    judged = ~flagged  # sensors whose residual is still judged
    for j in np.flatnonzero(flagged):
        judged &= ~((np.abs(sens[:, j]) > 0.2) & (np.arange(q) != j))
    start = 0
    while start < n and judged.any():
        zz = np.where(np.isfinite(z[:, start:]) & judged, z[:, start:], 0.0)
        sj = np.where(judged[None, :, None], s, 0.0)
        done = np.flatnonzero(flagged)
        if done.size:  # the flagged sensors' biases as unknowns: their signatures out
            f = sj[:, :, done]
            sj = sj - f @ (np.linalg.pinv(f) @ sj)
        norm = np.einsum("wij,wij->wj", sj, sj)
        cand = judged & ~flagged & (norm > 1e-12 * np.einsum("wij,wij->wj", s, s)).all(axis=0)
        if not cand.any():
            break
        g = np.einsum("wti,wij->wtj", zz, sj) ** 2 / np.where(norm > 0, norm, 1.0)[:, None]
        g = np.where(cand, g, 0.0).max(axis=0)
        over = np.flatnonzero(g.max(axis=1) > threshold**2)
        if over.size == 0:
            break
        t = start + int(over[0])
        j = int(np.argmax(g[over[0]]))
        flag[j] = t
        flagged[j] = True
        judged[j] = False
        judged &= ~((np.abs(sens[:, j]) > 0.2) & (np.arange(q) != j))
        start = t
    return flag
