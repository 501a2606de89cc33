"""Process noise from the data: the force-noise intensity that makes the innovations consistent.

The observer's 1-sigma is only as honest as its process noise. The default
(:class:`chaintension.observe.system.ObserverNoise`, 20 N/sqrt(Hz) per element) is
conservative: against a truth that the model matches (the ``lumped`` plant) the band is
about 15 times the actual error between the sensors, while against the multibody
prototype, whose chordal ripple no model here has, it is about right. What a record can
tell is how large the innovations ``nu = y - H x_prior`` are compared with what the filter
predicts, ``H P H^T + R``: their ratio, the normalised innovation squared (NIS), is 1 on
average for a consistent filter (Bar-Shalom, Li and Kirubarajan, *Estimation with
applications to tracking and navigation*, 2001, section 5.4). :func:`tune_force_noise`
scans the force noise on a log grid, designs the steady Kalman filter for each value,
runs it over the record and picks the value where the mean NIS of the tension channels
crosses 1 (interpolated in log-log; the filter is then designed once more there). No
truth is needed: it works on a recorded log of a real conveyor, and the result is then
used for live estimation.

Measured on the paper preset, 8 sensors, 1 % noise, error over 1 s to the end of the record
(``tests/unit/test_tuning.py``):

=====================  ==========================  =====================================
truth, observer        default (20 N/sqrt(Hz))     tuned
=====================  ==========================  =====================================
lumped, full order     RMS 269 N                   0.1 (the grid's low end), RMS 30 N
lumped, I0 = 4         RMS 372 N                   0.1 (low end), RMS 30 N, 2-sigma 99.9 %
prototype, full order  RMS 2549 N, 2-sigma 99.3 %  20.5, the same
prototype, I0 = 4      RMS 2596 N, 2-sigma 96.8 %  41, RMS 2773 N, 1-sigma 90 %, 2-sigma 98 %
=====================  ==========================  =====================================

Tuning only the force noise is a choice: it is the term that sets the band between the
sensors; the pretension and resistance random walks are kept as given. At the sensors the
measurement noise dominates the innovation, so a consistent NIS does not make the band
between them exact: against the lumped truth the tuned 1-sigma still covers about 90 %
of the errors (68 % would be exact).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import DataError
from ..io.layout import SensorLayout
from ..io.sensor_table import SensorData
from ..model.chain import ChainModel
from .cost import SAY_ABOVE_S, describe_seconds, design_seconds
from .design import design_observer
from .estimator import estimate
from .faults import FaultSettings
from .filter import innovation_variance
from .system import ObserverNoise

__all__ = ["NoiseTuning", "tune_force_noise", "mean_nis", "DEFAULT_FORCE_GRID", "TUNE_SECONDS"]

#: Seconds of a record (from its start) the tuning uses: enough for the innovation
#: statistics, and ten estimates of it fit in memory whatever the record's length.
TUNE_SECONDS = 30.0

#: Force-noise intensities scanned, N/sqrt(Hz) per element.
DEFAULT_FORCE_GRID = tuple(float(x) for x in np.logspace(-1, 3, 9))


@dataclass(frozen=True)
class NoiseTuning:
    """The result of :func:`tune_force_noise`.

    Attributes
    ----------
    noise : ObserverNoise
        The given noise with the tuned ``force``.
    forces, nis : tuple of float
        The scanned force intensities (N/sqrt(Hz)) and the mean NIS of each.
    nis_tuned : float
        Mean NIS at the tuned force.
    bounded : str or None
        ``"low"`` or ``"high"`` when the NIS does not cross 1 on the grid and the tuned
        force is the grid's end; ``None`` otherwise.
    """

    noise: ObserverNoise
    forces: tuple[float, ...]
    nis: tuple[float, ...]
    nis_tuned: float
    bounded: str | None


def mean_nis(design, result, *, warmup_s: float = 1.0) -> float:
    """Mean normalised innovation squared of the tension channels after ``warmup_s``.

    Parameters
    ----------
    design : ObserverDesign
        A steady-state design (its prior covariance gives the predicted innovation
        variance).
    result : EstimateResult
        ``design`` run over a record.
    """
    s = design.system
    var = innovation_variance(s.H, design.gain.P_prior)
    late = (result.time - result.time[0]) >= warmup_s
    q = s.n_outputs - 2
    used = result.measured[late][:, :q]
    if not used.any():
        raise DataError(f"no tension sample after the first {warmup_s:g} s to tune on")
    nu = result.residual[late][:, :q] / s.y_sigma[:q]
    return float(np.mean((nu**2 / var[:q])[used]))


def tune_force_noise(model: ChainModel, layout: SensorLayout, data: SensorData, *,
                     noise: ObserverNoise | None = None, modes: int | None = None,
                     forces=DEFAULT_FORCE_GRID, warmup_s: float = 1.0,
                     seconds: float = TUNE_SECONDS, progress=None) -> NoiseTuning:
    """The force noise at which the steady Kalman filter's innovations are consistent.

    Parameters
    ----------
    model : ChainModel
    layout : SensorLayout
    data : SensorData
        The record to tune on (at least a few seconds after ``warmup_s``).
    noise : ObserverNoise, optional
        Pretension and resistance intensities are kept from it.
    modes : int, optional
        As :func:`chaintension.observe.design_observer`.
    forces : sequence of float
        Increasing grid, N/sqrt(Hz).
    warmup_s : float
        Innovations of the filter's start-up left out, s.
    seconds : float
        Use the record's first ``seconds`` only.
    progress : callable, optional
        Called with a line per grid point.

    Returns
    -------
    NoiseTuning

    Raises
    ------
    DataError
        On a grid that is not positive and increasing, or no tension data after
        ``warmup_s``.
    """
    forces = tuple(float(f) for f in forces)
    if len(forces) < 2 or not all(0 < a < b for a, b in zip(forces, forces[1:])):
        raise DataError(f"force grid {forces!r}: expected at least 2 increasing values > 0")
    base = noise or ObserverNoise()
    say = progress or (lambda _m: None)
    head = (data.time - data.time[0]) < seconds
    if not head.all():
        data = SensorData(time=data.time[head], points=data.points,
                          tension=data.tension[head], speed=data.speed[head],
                          torque=data.torque[head],
                          angle=None if data.angle is None else data.angle[head])
    quiet = FaultSettings(enabled=False)  # a badly tuned filter must not drop sensors

    def nis_at(force: float) -> float:
        d = design_observer(model, layout, noise=replace(base, force=force), modes=modes)
        return mean_nis(d, estimate(d, data, faults=quiet), warmup_s=warmup_s)

    n_states = 2 * model.n + 2 if modes is None else 2 * modes + 4
    each = design_seconds("kalman", n_states, n=model.n, modes=modes)
    if len(forces) * each > SAY_ABOVE_S:
        say(f"tuning the process noise: {len(forces)} designs of {n_states} states, "
            f"{describe_seconds(each)} each, and as many runs over {data.time.size} samples")
    values = []
    for f in forces:
        values.append(nis_at(f))
        say(f"force {f:.3g} N/sqrt(Hz): mean NIS {values[-1]:.3g}")
    lf, ln = np.log(forces), np.log(np.maximum(values, 1e-300))
    below = np.flatnonzero(ln <= 0.0)
    if below.size == 0:
        force, bounded = forces[-1], "high"
    elif below[0] == 0:
        force, bounded = forces[0], "low"
    else:
        j = below[0]  # first grid point at or below 1: the crossing is in [j - 1, j]
        w = ln[j - 1] / (ln[j - 1] - ln[j])
        force, bounded = float(np.exp(lf[j - 1] + w * (lf[j] - lf[j - 1]))), None
    tuned = values[forces.index(force)] if force in forces else nis_at(force)
    return NoiseTuning(noise=replace(base, force=force), forces=forces,
                       nis=tuple(float(v) for v in values), nis_tuned=float(tuned),
                       bounded=bounded)
