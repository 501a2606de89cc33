"""The truth's band: what an observer of the chain at the sensor rate is asked to carry.

A truth plant with sprockets and pockets (``prototype``, ``multibody``) puts content into
the link tension that no estimator fed at the sensor rate can follow: the meshing impacts
of the links seating in the pockets, the contact chatter on the wheels, the links'
longitudinal waves between two samples. Judged against the raw truth, an estimate is
charged for that content as if it were an error of the estimate's model. The project
therefore judges estimates against the truth **low-pass filtered at** :data:`TRUTH_BAND`
**(20 Hz), zero-phase** (a 4th-order Butterworth run forward and backward,
:func:`scipy.signal.sosfiltfilt`: no delay, flat below about 15 Hz, -3 dB at 20 Hz for
the forward-backward pair's ``|H|^2``), and reports what lies above it apart
(:func:`above_band`): its peak envelope at each contact point, to be set against the
estimate's band or an alarm's margin.

20 Hz: the pocket frequency of the paper's conveyor is 2.8 Hz (7 pockets at 2.5 rad/s)
and of a face-300 drive about 3.5 Hz; 20 Hz keeps the pocket frequency's first five
harmonics and the strands' first longitudinal modes (the paper conveyor's lowest mode is
near 4 Hz), which is where the tension an operator acts on lives, and drops the meshing
impacts (the multibody plant's contact content is above 50 Hz, most of it above 100 Hz:
measured on the paper conveyor, ``benchmarks/prototype_variants.py``).

Why scipy's filter and not a hand-written one: ``sosfiltfilt`` is the field's zero-phase
filter, with its edge padding handled; nothing here needs more.
"""

from __future__ import annotations

import numpy as np

from ..errors import DataError

__all__ = ["TRUTH_BAND", "above_band", "band_limited", "truth_in_band"]

#: The band an estimate is judged in, Hz (see the module docstring).
TRUTH_BAND = 20.0

#: The filter's order (of the forward pass; the zero-phase pair doubles it).
_ORDER = 4


def band_limited(values: np.ndarray, rate: float, band: float | None = TRUTH_BAND
                 ) -> np.ndarray:
    """``values`` low-pass filtered at ``band`` Hz along time, zero-phase (pure).

    Parameters
    ----------
    values : ndarray, (T,) or (T, m)
        Samples on a regular grid, time first (tension in N, say).
    rate : float, Hz
        The sample rate.
    band : float or None, Hz
        The cut-off; ``None``, or a band at or above the Nyquist frequency ``rate / 2``:
        ``values`` returned as they are (a copy).

    Returns
    -------
    ndarray, the shape of ``values``

    Raises
    ------
    DataError
        If ``band`` or ``rate`` is not a positive number, or the record is too short for
        the filter's edge padding (fewer than 16 samples per cycle of ``band`` or 30
        samples).
    """
    x = np.array(values, dtype=float)
    if not (np.isfinite(rate) and rate > 0):
        raise DataError(f"band limit: sample rate = {rate!r}: expected a number of Hz > 0")
    if band is None or band >= 0.5 * rate:
        return x
    if not (np.isfinite(band) and band > 0):
        raise DataError(f"band limit: band = {band!r}: expected a number of Hz > 0 (or None)")
    from scipy.signal import butter, sosfiltfilt  # on use: scipy.signal costs ~0.3 s to import

    sos = butter(_ORDER, band, fs=rate, output="sos")
    pad = 3 * (2 * sos.shape[0] + 1)  # sosfiltfilt's default edge padding
    if x.shape[0] <= pad:
        raise DataError(f"band limit: {x.shape[0]} samples are too few to filter at "
                        f"{band:g} Hz (more than {pad} needed)")
    return sosfiltfilt(sos, x, axis=0)


def above_band(values: np.ndarray, rate: float, band: float | None = TRUTH_BAND
               ) -> np.ndarray:
    """What lies above ``band``: ``values - band_limited(values)`` (pure).

    Parameters
    ----------
    values : ndarray, (T,) or (T, m)
    rate, band : float
        As :func:`band_limited`.

    Returns
    -------
    ndarray, the shape of ``values``
        Zero where ``band`` is ``None`` or at or above the Nyquist frequency.
    """
    x = np.asarray(values, dtype=float)
    return x - band_limited(x, rate, band)


def truth_in_band(truth, points, times: np.ndarray, band: float | None = TRUTH_BAND, *,
                  margin: float | None = None
                  ) -> tuple[np.ndarray, np.ndarray, float | None]:
    """A truth's tension at ``points``, low-pass filtered at ``band`` and interpolated
    (linearly) to ``times``: what estimates are judged against and fitted to.

    Parameters
    ----------
    truth : xarray.Dataset
        A simulation in the result layout (``tension(time, contact_point)``).
    points : array of int
        Contact points (the truth's numbering).
    times : ndarray, (T,), s
    band : float or None, Hz
    margin : float or None, s
        Filter only the truth from ``times[0] - margin`` to ``times[-1] + margin`` (a long
        record is not filtered whole); ``None``: the whole record.

    Returns
    -------
    banded, raw : ndarray, (T, m), N
        The truth in its band and as it is, at ``times`` (NaN outside the truth).
    band : float or None
        The band applied: ``None`` where asked for none, or where the record is too
        short to filter (30 samples or fewer) or sampled at less than twice ``band``.
    """
    tt = truth["time"].values
    part = np.ones(tt.size, bool)
    if margin is not None:
        part = (tt >= times[0] - margin) & (tt <= times[-1] + margin)
    raw = truth["tension"].isel(time=np.flatnonzero(part)).sel(contact_point=points).values
    at = tt[part]
    raw_at = _interp_rows(at, raw, times)
    if band is None or at.size <= 30:
        return raw_at, raw_at, None
    rate = 1.0 / float(np.median(np.diff(at)))
    if band >= 0.5 * rate:
        return raw_at, raw_at, None
    return _interp_rows(at, band_limited(raw, rate, band), times), raw_at, band


def _interp_rows(t: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """``values (T, m)`` sampled at ``t`` interpolated linearly to ``at`` (NaN outside)."""
    if t.size == at.size and np.array_equal(t, at):
        return values
    if t.size < 2:  # one sample (or none): the truth at that instant only
        out = np.full((at.size, values.shape[1]), np.nan)
        if t.size:
            out[at == t[0]] = values[0]
        return out
    j = np.clip(np.searchsorted(t, at) - 1, 0, t.size - 2)
    w = ((at - t[j]) / (t[j + 1] - t[j]))[:, None]
    out = (1 - w) * values[j] + w * values[j + 1]
    out[(at < t[0]) | (at > t[-1])] = np.nan
    return out
