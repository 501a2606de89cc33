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

__all__ = ["TRUTH_BAND", "above_band", "band_limited"]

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
