"""The fault monitor's table: each sensor fault injected into a healthy record, and what the
monitor (:mod:`chaintension.observe.faults`) makes of it.

:data:`FAULTS` is the catalogue of issue 16 (each an injector ``(data, channel, start) ->
data``); :func:`fault_row` runs one through the estimator and reports whether the right
channel was flagged, how long after the fault, which innocent channels were flagged, and
how many samples were rejected as outliers. The parametrised test
(``tests/unit/test_fault_monitor.py``) and ``benchmarks/fault_monitor_table.py`` use it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..io.sensor_table import SensorData
from ..observe.design import ObserverDesign
from ..observe.estimator import Estimator

__all__ = ["FAULTS", "FaultRow", "fault_row", "inject"]


def _copy(d: SensorData) -> SensorData:
    return SensorData(time=d.time.copy(), points=d.points.copy(), tension=d.tension.copy(),
                      speed=d.speed.copy(), torque=d.torque.copy(),
                      angle=None if d.angle is None else d.angle.copy())


def _after(d: SensorData, start: float) -> np.ndarray:
    return d.time >= start


def _bias0(d, j, start):
    d.tension[:, j] += 1e4  # 10 kN from the first sample
    return 0.0


def _drift(d, j, start):
    t = d.time
    d.tension[:, j] += 2e4 * np.clip((t - start) / (t[-1] - start), 0.0, None)  # to 20 kN
    return start


def _saturation(d, j, start):
    ceiling = float(np.percentile(d.tension[_after(d, start), j], 30))
    d.tension[:, j] = np.minimum(d.tension[:, j], ceiling)
    return float(d.time[np.flatnonzero(d.tension[:, j] == ceiling)[0]])


def _sign(d, j, start):
    d.tension[_after(d, start), j] *= -1
    return start


def _gain10(d, j, start):
    d.tension[_after(d, start), j] *= 10
    return start


def _spikes(d, j, start):
    hit = (np.random.default_rng(9).random(d.time.size) < 0.01) & _after(d, start)
    d.tension[hit, j] += 2e4  # 20 kN spikes in 1 % of the samples
    return start


def _noise(d, j, start):
    late = _after(d, start)
    d.tension[late, j] += np.random.default_rng(8).normal(0.0, 2e4, int(late.sum()))
    return start


def _speed2(d, j, start):
    d.speed[_after(d, start), 0] *= 2  # the head encoder reads double
    return start


def _stuck(d, j, start):
    k = int(np.searchsorted(d.time, start))
    d.tension[k:, j] = d.tension[k, j]
    return start


def _zero(d, j, start):
    d.tension[_after(d, start), j] = 0.0
    return start


def _step(d, j, start):
    d.tension[_after(d, start), j] += 1e4
    return start


def _one(value: float):
    def inject_one(d, j, start):
        d.tension[int(np.searchsorted(d.time, start)), j] = value
        return start
    return inject_one


@dataclass(frozen=True)
class _Fault:
    inject: Callable[[SensorData, int, float], float]
    speed: bool = False  # the fault is on the head speed channel, not tension ``j``
    outlier: bool = False  # one odd sample: to be rejected, the channel kept


#: Sensor faults by name; each injector changes the data in place and returns the time the
#: fault starts (s).
FAULTS: dict[str, _Fault] = {
    "stuck": _Fault(_stuck),
    "zero": _Fault(_zero),
    "step 10 kN": _Fault(_step),
    "bias 10 kN from t = 0": _Fault(_bias0),
    "drift to 20 kN": _Fault(_drift),
    "saturation": _Fault(_saturation),
    "sign flip": _Fault(_sign),
    "gain x10": _Fault(_gain10),
    "spikes 20 kN, 1 %": _Fault(_spikes),
    "noise 20 kN": _Fault(_noise),
    "speed x2": _Fault(_speed2, speed=True),
    "one sample 5 N": _Fault(_one(5.0), outlier=True),
    "one sample 0": _Fault(_one(0.0), outlier=True),
    "one sample 1e300": _Fault(_one(1e300), outlier=True),
}


def inject(data: SensorData, name: str, channel: int, start: float) -> tuple[SensorData, float]:
    """A copy of ``data`` with fault ``name`` on tension sensor ``channel`` (index in the
    layout) from ``start`` s; returns it and the time the fault starts."""
    d = _copy(data)
    return d, FAULTS[name].inject(d, channel, start)


@dataclass(frozen=True)
class FaultRow:
    """What the monitor made of one injected fault.

    Attributes
    ----------
    fault : str
    channel : int
        The faulty channel (index among the observer's outputs).
    flagged : tuple of int
        Every channel flagged.
    detected : bool
        The faulty channel was flagged (an outlier: was not flagged and was rejected once).
    delay_s : float
        Flag time minus fault start (NaN where not flagged).
    false_flags : tuple of int
        Innocent channels flagged.
    outliers : int
        Samples of the faulty channel rejected as outliers.
    """

    fault: str
    channel: int
    flagged: tuple[int, ...]
    detected: bool
    delay_s: float
    false_flags: tuple[int, ...]
    outliers: int


def fault_row(design: ObserverDesign, data: SensorData, name: str, *, sensor: int = 2,
              start: float = 1.0) -> FaultRow:
    """Inject fault ``name`` on tension sensor ``sensor`` from ``start`` s, estimate sample by
    sample (:class:`~chaintension.observe.estimator.Estimator`) and report."""
    fault = FAULTS[name]
    bad, t0 = inject(data, name, sensor, start)
    est = Estimator(design)
    y = bad.measurements
    for k in range(bad.time.size):
        est.step(bad.time[k], y[k], bad.torque[k], tensions=False)
    q = design.system.n_outputs - 2
    channel = q if fault.speed else sensor
    flagged = tuple(int(j) for j in np.flatnonzero(est.flagged))
    outliers = int(est.monitor.outliers[channel])
    if fault.outlier:
        detected = channel not in flagged and outliers == 1
    else:
        detected = channel in flagged
    delay = float(est.fault_time[channel] - t0) if channel in flagged else float("nan")
    return FaultRow(fault=name, channel=channel, flagged=flagged, detected=detected,
                    delay_s=delay, false_flags=tuple(j for j in flagged if j != channel),
                    outliers=outliers)
