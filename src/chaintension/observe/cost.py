"""What an observer costs before it starts: design, observability and filter seconds.

A design can be silent for minutes: the nodal Kalman filter's Riccati equation and the
estimation model's matrix exponential are dense ``O(N**3)`` in the ``N`` states, pole
placement (``luenberger``) grows much faster, the PBH test's dense eigenproblem is
``O(n**3)`` in the ``n`` elements, and the time-varying filter (``kalman-tv``) propagates an
``N x N`` covariance every sample. These functions say, from the sizes alone, about how long
each will take, so that the caller (the command line, on stderr) can say so before it
starts and suggest the cheaper choice.

The seconds come from timings on the development machine (2 shared cores, load average
about 5: the figures are pessimistic on an idle machine), interpolated in ``log N`` between
the measured sizes and extrapolated beyond them as ``N**3``. They are right to a factor of
about 3; rerun ``benchmarks/design_cost.py`` to see predicted against measured on yours.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["DESIGN_SECONDS", "SAY_ABOVE_S", "design_seconds", "describe_seconds",
           "observability_seconds", "tv_realtime_factor"]

#: Measured design seconds of a nodal observer (system and gain) at ``N`` states, per method:
#: ``((N, s), ...)`` (``benchmarks/design_cost.py`` on the paper preset, ``I0`` 8, 6, 4, 2,
#: 1; luenberger at 294 states from issue 16).
DESIGN_SECONDS: dict[str, tuple[tuple[int, float], ...]] = {
    "kalman": ((42, 0.45), (78, 1.9), (150, 8.3), (294, 23.2)),
    "luenberger": ((42, 0.44), (54, 2.5), (78, 102.0), (294, 624.0)),
}
#: The modal observer's sparse eigensolve (ARPACK shift-invert): seconds per element and
#: kept mode (2.3 s for 79 modes of face-300's 3,950 elements).
MODES_SECONDS_PER_ELEMENT_MODE = 7.4e-6
#: Measured seconds of the PBH test (its dense eigenproblem and the per-mode tests) at ``n``
#: elements: ``((n, s), ...)`` (the paper preset, face-300 at ``I0`` 4, 2 and 1).
OBSERVABILITY_SECONDS: tuple[tuple[int, float], ...] = (
    (146, 0.03), (990, 13.6), (1976, 20.1), (3950, 111.0))
#: One time-varying filter step: ``a + b N**3`` seconds (50 ms at 150 states, 53 ms at 294).
TV_STEP_SECONDS = (0.0496, 1.3e-10)
#: Steps estimated to take longer than this many seconds are said before they start.
SAY_ABOVE_S = 5.0


def _interpolate(table: tuple[tuple[int, float], ...], n: int) -> float:
    """Log-log interpolation in a measured table; ``N**3`` beyond its ends."""
    x = np.log([p[0] for p in table])
    y = np.log([p[1] for p in table])
    ln = math.log(max(n, 1))
    if ln <= x[0]:
        return float(math.exp(y[0] + 3 * (ln - x[0])))
    if ln >= x[-1]:
        return float(math.exp(y[-1] + 3 * (ln - x[-1])))
    return float(math.exp(np.interp(ln, x, y)))


def design_seconds(method: str, n_states: int, *, n: int | None = None,
                   modes: int | None = None) -> float:
    """Estimated wall time of :func:`chaintension.observe.design.design_observer`.

    Parameters
    ----------
    method : str
        An observer name (``kalman-tv`` designs as ``kalman``).
    n_states : int
        States of the estimation model (``2 n + 2`` nodal, ``2 r + 4`` modal).
    n : int, optional
        Elements of the model whose modes a modal observer keeps (with ``modes``).
    modes : int, optional
        Kept modes of a modal observer; ``None``: nodal.

    Returns
    -------
    float, s
    """
    table = DESIGN_SECONDS["luenberger" if method == "luenberger" else "kalman"]
    seconds = _interpolate(table, n_states)
    if modes is not None and n is not None:
        seconds += MODES_SECONDS_PER_ELEMENT_MODE * n * (modes + 1)
    return seconds


def observability_seconds(n: int) -> float:
    """Estimated wall time of :func:`chaintension.observe.pbh.observability` on ``n``
    elements (its dense eigenproblem), s."""
    return _interpolate(OBSERVABILITY_SECONDS, n)


def tv_realtime_factor(n_states: int, rate: float) -> float:
    """Estimated real-time factor (record seconds per wall second) of the time-varying
    Kalman filter at ``n_states`` states on a record sampled at ``rate`` Hz."""
    a, b = TV_STEP_SECONDS
    return 1.0 / (rate * (a + b * float(n_states) ** 3))


def describe_seconds(seconds: float) -> str:
    """``"about 12 s"``, ``"about 3.5 min"``, ``"about 2.1 h"``."""
    if not math.isfinite(seconds):
        return "forever"
    for unit, size in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if seconds >= 2 * size:
            return f"about {seconds / size:.2g} {unit}"
    return f"about {seconds:.2g} s"
