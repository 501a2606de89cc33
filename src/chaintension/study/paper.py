"""The paper's study: dimension-minimized observers for I0 = 1 ... 9 against a truth plant.

:func:`run_study` simulates the truth at full link resolution (start-up with the ramp, then
constant speed), synthesises ``q`` equal-interval tension sensors with the configured noise
for each ``I0`` (equal intervals of the reduced model's contact points, so that the
sensors sit at retained points; :func:`chaintension.observe.system.sensor_rows` would map
others), and runs two reduced observers of equal order per ``I0``:

- ``lumped``: the paper's dimension-minimized observer on ``model.lumped(I0)``;
- ``modal``: the full model truncated to its ``N' - 1`` lowest flexible modes with a
  static correction (:mod:`chaintension.observe.modal`).

With ``settings.calibration`` each reduction also gets a calibrated row, ``cal-lumped`` and
``cal-modal``: the model-error correction of :mod:`chaintension.observe.calibration`
fitted on top of that observer (its estimate and its state, :mod:`chaintension.observe.
calibration_base`) on virtual runs of the configured conveyor on ``calibration.plant``
(the runs are simulated once and sampled with each ``I0``'s layout). Its sensor check
(:mod:`chaintension.observe.sensor_check`) is the row's fault monitor. With the truth on
the same plant as the calibration the configured virtual run is the truth's own conveyor
(the rows then show the fault check on a healthy record, not the accuracy off the
configuration: ``benchmarks/calibrated_reduced.py`` judges that); with the other multibody
plant it is a chain the calibration has not seen.

With ``settings.bias`` every row also says on how many of the ``q`` tension sensors a
constant bias of that size, added from 1 s after the window's start, is flagged within
:data:`BIAS_WITHIN` (``bias_found``; the estimate is run again per sensor).

Errors are judged at every original contact point (the lumped observers' estimates are
interpolated on the steady slope, :mod:`chaintension.observe.resolution`; a ``cal-lumped``
row's correction is fitted at every link, ``CalibrationSettings.every_link``, on the
lumped estimate carried there the same way) and at the retained ones, over the steady
window. Beside each observer the table gives the model-free baseline on the same sensors
(the full model's steady profile plus interpolation between the sensors,
:mod:`chaintension.observe.baseline`): its RMS, the observer's skill
``1 - RMS / RMS_baseline`` and the number of contact points where the baseline is better.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import xarray as xr

from ..errors import SimulationError
from ..io.layout import equal_interval_layout
from ..io.sensors import synthesize
from ..model.chain import ChainModel
from ..observe import ObserverNoise, design_observer
from ..observe.baseline import interpolate_estimate
from ..observe.calibration import fit_calibration
from ..observe.calibration_runs import CalibrationSettings, sample_runs, virtual_truths
from ..observe.estimator import estimate
from ..observe.pbh import q_min as find_q_min
from ..observe.resolution import to_full_resolution
from ..simulation.plants import PLANTS
from ..simulation.run import simulate
from .evaluate import STEADY_WINDOW, compare_to_baseline, rms_error

__all__ = ["StudySettings", "StudyResult", "run_study", "METHODS", "TABLE_COLUMNS"]

#: Reductions compared at each order.
METHODS = ("lumped", "modal")

#: A bias counts as found when flagged within this long of its start, s (issue 12's bar).
BIAS_WITHIN = 0.5

TABLE_COLUMNS = ["I0", "N_prime", "M0", "q", "method", "rms_N", "rms_relative",
                 "baseline_rms_N", "skill", "baseline_wins", "max_error_N",
                 "design_s", "run_s_per_sim_s", "q_min", "n_states", "rms_retained_N",
                 "coverage_2sigma", "faults_flagged", "bias_found"]


@dataclass(frozen=True)
class StudySettings:
    """What the study runs.

    Attributes
    ----------
    I0s : tuple of int
        Lumping factors, each at most ``Ns`` (the last element of a strand takes the
        remainder where one does not divide ``Ns``).
    q : int
        Equal-interval tension sensors (raised to ``q_min`` where that is larger).
    truth : str
        Truth plant (a key of :data:`chaintension.simulation.plants.PLANTS`).
    duration : float, s
    window : (float, float), s
        Steady window for the error (the paper's 1 s to 4.1 s).
    seed : int
        Sensor-noise seed.
    methods : tuple of str
    calibration : CalibrationSettings, optional
        With it, a calibrated row per method (module docstring).
    bias : float, N, optional
        With it, the ``bias_found`` column (module docstring); else -1 there.
    solver : str, optional
        Integrator for the truth (default: ``rk4`` for the multibody prototype, whose
        compiled loop is explicit, ``bdf`` otherwise).
    """

    I0s: tuple[int, ...] = (1, 2, 3, 4, 5, 6, 7, 8, 9)
    q: int = 8
    truth: str = "lumped"
    duration: float = 5.0
    window: tuple[float, float] = STEADY_WINDOW
    seed: int = 0
    methods: tuple[str, ...] = METHODS
    solver: str | None = None
    noise: ObserverNoise = field(default_factory=ObserverNoise)
    calibration: CalibrationSettings | None = None
    bias: float | None = None

    def __post_init__(self) -> None:
        if self.truth not in PLANTS:
            raise SimulationError(
                f"truth plant {self.truth!r} is not available; available: {', '.join(PLANTS)}")
        bad = [m for m in self.methods if m not in METHODS]
        if bad:
            raise SimulationError(f"unknown reduction {bad[0]!r}; expected {', '.join(METHODS)}")
        if not self.I0s:
            raise SimulationError("the study needs at least one I0")
        if self.window[1] > self.duration:
            raise SimulationError(f"the window {self.window} ends after the duration "
                                  f"{self.duration} s")
        if self.bias is not None:
            if not (np.isfinite(self.bias) and self.bias > 0):
                raise SimulationError(f"bias = {self.bias!r}: expected a number of N > 0")
            if self.window[0] + 1.0 + BIAS_WITHIN > self.duration:
                raise SimulationError(f"the bias check starts at {self.window[0] + 1.0:g} s "
                                      f"and needs {BIAS_WITHIN:g} s before the duration "
                                      f"{self.duration:g} s")


@dataclass(frozen=True, eq=False)
class StudyResult:
    """Everything the study produced.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per ``I0`` and method, columns :data:`TABLE_COLUMNS`.
    truth : xarray.Dataset
        The truth simulation.
    estimates : dict
        ``(I0, method) -> xarray.Dataset`` at every original contact point.
    settings : StudySettings
    wall_s : float
    """

    table: pd.DataFrame
    truth: xr.Dataset
    estimates: dict
    settings: StudySettings
    wall_s: float


def run_study(full: ChainModel, settings: StudySettings | None = None, *,
              progress: Callable[[str], None] | None = None) -> StudyResult:
    """Run the study on a full-resolution model (see the module docstring).

    Parameters
    ----------
    full : ChainModel
        Unlumped, with its configuration (``full.config``) for the sensor noise.
    settings : StudySettings, optional
    progress : callable, optional
        Called with a line of text at each stage.

    Returns
    -------
    StudyResult
    """
    settings = settings or StudySettings()
    say = progress or (lambda _msg: None)
    cfg = full.config
    if cfg is None:
        raise SimulationError("run_study needs a model built from a configuration")
    for i0 in settings.I0s:
        full.lumped(i0)  # validate every I0 before the long work
    t_start = time.perf_counter()
    say(f"truth: {settings.truth} plant, {full.n} elements, {settings.duration:g} s ...")
    solver = settings.solver or ("rk4" if settings.truth in ("prototype", "multibody")
                                  else "bdf")
    truth = simulate(full, duration=settings.duration, plant=settings.truth,
                     solver=solver, sample_rate=cfg.sensors.rate).to_xarray()
    say(f"truth done in {time.perf_counter() - t_start:.1f} s")
    runs = None
    if settings.calibration is not None:
        say(f"calibration: virtual {settings.calibration.plant} runs ...")
        runs = virtual_truths(cfg, cfg.sensors.rate, settings.calibration, say=say)
    rows, estimates = [], {}
    span = settings.duration
    for i0 in settings.I0s:
        red = full.lumped(i0)
        qmin = find_q_min(red, equal_interval_layout(red, 1, cfg.sensors),
                          q_max=min(red.n, 64))
        q = max(settings.q, qmin or settings.q)
        layout = equal_interval_layout(red, q, cfg.sensors)
        data = synthesize(truth, layout, rng=np.random.default_rng(settings.seed))
        base = interpolate_estimate(full, data, layout).to_xarray()
        sampled = None if runs is None else sample_runs(runs, layout, settings.calibration)
        for method in settings.methods:
            say(f"I0 = {i0}: {method} observer, N' = {red.n}, q = {q} ...")
            model = red if method == "lumped" else full
            modes = None if method == "lumped" else red.n - 1
            design = design_observer(model, layout, noise=settings.noise, modes=modes)
            res = estimate(design, data)
            found = (-1 if settings.bias is None else _bias_found(
                lambda d, design=design: estimate(design, d).fault_time, data, settings))
            row = {"I0": i0, "N_prime": red.n, "M0": 2 * red.n, "q": q, "method": method,
                   "design_s": design.design_s, "run_s_per_sim_s": res.run_s / span,
                   "q_min": qmin, "n_states": design.system.n_states,
                   "faults_flagged": int(res.sensor_fault.sum()), "bias_found": found}
            rows.append(_judged(row, res.to_xarray(), full, red, base, truth, settings,
                                estimates))
            if sampled is None:
                continue
            say(f"I0 = {i0}: the correction on the {method} observer ...")
            cal = fit_calibration(model, layout, runs=sampled, settings=dataclasses.replace(
                settings.calibration, base="kalman", base_modes=modes))
            cres = cal.apply(model, data, layout)
            found = (-1 if settings.bias is None else _bias_found(
                lambda d, cal=cal, model=model: _fault_times(cal, model, d), data, settings))
            row = {**row, "method": f"cal-{method}", "design_s": cal.fit_s,
                   "run_s_per_sim_s": cres.run_s / span,
                   "faults_flagged": int(cres.fault.sum()), "bias_found": found}
            rows.append(_judged(row, cres.to_xarray(), full, red, base, truth, settings,
                                estimates))
    table = pd.DataFrame(rows, columns=TABLE_COLUMNS)
    return StudyResult(table=table, truth=truth, estimates=estimates, settings=settings,
                       wall_s=time.perf_counter() - t_start)


def _judged(row: dict, ds: xr.Dataset, full: ChainModel, red: ChainModel, base: xr.Dataset,
            truth: xr.Dataset, settings: StudySettings, estimates: dict) -> dict:
    """``row`` with the errors of the estimate ``ds`` (at every original contact point and
    at the retained ones); the estimate at full resolution kept in ``estimates``."""
    full_ds = to_full_resolution(ds, full)
    cmp = compare_to_baseline(full_ds, base, truth, window=settings.window)
    err = cmp.estimate
    err_ret = rms_error(full_ds.sel(contact_point=list(red.table.contact_origin)),
                        truth, window=settings.window)
    estimates[(row["I0"], row["method"])] = full_ds
    return {**row, "rms_N": err.rms_overall, "rms_relative": err.rms_relative,
            "baseline_rms_N": cmp.baseline.rms_overall, "skill": cmp.skill,
            "baseline_wins": int(cmp.baseline_wins.size), "max_error_N": err.max_error,
            "rms_retained_N": err_ret.rms_overall, "coverage_2sigma": err.coverage_2sigma}


def _fault_times(cal, model: ChainModel, data) -> np.ndarray:
    """The calibrated sensor check's flag time of each tension sensor, s (-1: none)."""
    flag = cal.faulty_sensors(model, data)
    return np.where(flag >= 0, data.time[np.maximum(flag, 0)], -1.0)


def _bias_found(fault_times: Callable, data, settings: StudySettings) -> int:
    """On how many tension sensors ``settings.bias``, added from 1 s after the window's
    start, is flagged within :data:`BIAS_WITHIN` (by ``fault_times(data) -> (>= q,) s``)."""
    start = settings.window[0] + 1.0
    found = 0
    for j in range(data.points.size):
        ten = data.tension.copy()
        ten[data.time >= start, j] += settings.bias
        t = float(fault_times(dataclasses.replace(data, tension=ten))[j])
        found += int(start <= t <= start + BIAS_WITHIN)
    return found
