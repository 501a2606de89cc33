"""From a sensor record to an estimate: the observer the record needs, then the run.

:func:`estimate_from_data` is the main job's one call: it lays the sensors out from the
record's own columns and rate, takes their noise levels from the conveyor's configuration,
picks the filter for the data (``kalman`` becomes ``kalman-tv`` when whole rows are absent;
missing cells keep the steady filter with one design per set of available sensors,
:mod:`chaintension.observe.availability`), optionally fits the process noise to the record
(:mod:`chaintension.observe.tuning`) and runs :func:`chaintension.observe.estimator.estimate`.

Before anything is designed the record is checked against the model's conveyor
(:func:`checked_record`, :func:`chaintension.io.plausibility.check_readings`): the one place
both this call and the command line's ``estimate`` check readings, so a Python caller gets
the refusals and warnings the command line gives (a kN column, a file from another
conveyor, time in milliseconds, a corrupt cell).

It sits above both the estimator and the tuner (the tuner runs the estimator), so neither
imports the other's caller.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import DataError
from ..io.layout import SensorLayout
from ..io.plausibility import check_readings
from ..io.sensor_table import SensorData
from ..model.chain import ChainModel
from ..model.elements import element_table
from .baseline import BASELINES, BaselineResult
from .calibration import calibrated_estimate  # noqa: F401  (registers "calibrated")
from .cost import describe_seconds, tv_realtime_factor
from .design import OBSERVERS, ObserverDesign, design_observer
from .estimator import EstimateResult, estimate
from .faults import FaultSettings
from .modal import default_modes
from .tuning import NoiseTuning, tune_force_noise

__all__ = ["AUTO_MODAL_STATES", "ESTIMATORS", "READING_CHECKS", "auto_modes",
           "checked_record", "design_for_data", "estimate_from_data", "record_layout"]

#: Every estimator by name: the observers, then the model-free baselines.
ESTIMATORS: tuple[str, ...] = (*OBSERVERS, *BASELINES)

#: Above this many nodal states, :func:`estimate_from_data` uses the large-scale modal observer
#: (:func:`auto_modes` says how many modes, and when a lumped model's nodal observer, though
#: under this size, would cost more than the full model's modal one).
AUTO_MODAL_STATES = 1000


#: What :func:`checked_record` does with readings that do not fit the conveyor: refuse the
#: record (``"strict"``), say so and go on (``"warn"``, the command line's
#: ``--no-reading-check``), or not look (``"off"``: records synthesized from the same
#: configuration, as the studies make them). Cells beyond physics are treated as missing
#: unless ``"off"``.
READING_CHECKS: tuple[str, ...] = ("strict", "warn", "off")


def checked_record(model: ChainModel, data: SensorData, *,
                   reading_check: str = "strict") -> SensorData:
    """The record checked against the model's conveyor, impossible cells made missing.

    Parameters
    ----------
    model : ChainModel
        Its configuration (``model.config``) is the conveyor the record must fit.
    data : SensorData
        Tension columns numbered on the full model (as the sensor tables are).
    reading_check : str
        One of :data:`READING_CHECKS`.

    Returns
    -------
    SensorData
        ``data`` itself (``"off"``, or nothing beyond physics), or a copy with the
        impossible readings set to NaN. Warnings are issued as
        :class:`~chaintension.errors.DataWarning` (the command line prints them).

    Raises
    ------
    DataError
        An unknown ``reading_check``; a model without a configuration to check against;
        and what :func:`chaintension.io.plausibility.check_readings` refuses (too few
        samples, time in milliseconds, a rate 100x off; with ``"strict"``, a channel that
        does not fit the conveyor, by name and with the likely cause).
    """
    if reading_check not in READING_CHECKS:
        raise DataError(f"reading_check = {reading_check!r}: expected one of "
                        f"{', '.join(READING_CHECKS)}")
    if reading_check == "off":
        return data
    if model.config is None:
        raise DataError("the model has no configuration to check the readings against: "
                        "build it with build_model(cfg), or pass reading_check='off'")
    data, _ = check_readings(data, model.config, strict=reading_check == "strict")
    return data


def _modal_states(modes: int) -> int:
    return 2 * modes + 4


def auto_modes(model: ChainModel, rate: float) -> int | None:
    """The observer ``modes="auto"`` designs: ``None`` (nodal) or the modes kept.

    The full model (``I0 = 1``) is observed nodally up to :data:`AUTO_MODAL_STATES`
    states (``2 n + 2``) and modally beyond, keeping the modes below a tenth of the sample
    rate (the wave content the record carries,
    :func:`chaintension.observe.modal.default_modes` with its long-loop rule).

    A reduced observer never costs more than the full one: a lumped model (``I0 > 1``)
    of a conveyor whose full model is observed modally with ``r`` modes (``2 r + 4``
    states) is observed nodally only when that has no more states than ``2 r + 4``, and
    otherwise modally with at most ``r`` modes. (Before, a lumped model just past
    :data:`AUTO_MODAL_STATES` kept 70 % of its modes, the short-loop rule: 774 states at
    ``I0 = 5`` on a 200 m face against about 100 at ``I0 = 1``; one just under it got a dense
    nodal filter of up to 1000 states.)

    Parameters
    ----------
    model : ChainModel
    rate : float, Hz
        The record's sample rate.

    Returns
    -------
    int or None
    """
    nodal = 2 * model.n + 2
    cap = None  # the states of the full model's own automatic observer
    if model.table.I0 != 1 and model.config is not None:
        full = ChainModel(table=element_table(model.config), drive=model.drive,
                          config=model.config)
        if 2 * full.n + 2 > AUTO_MODAL_STATES:
            cap = default_modes(full, rate, small=0)
    if nodal <= AUTO_MODAL_STATES and (cap is None or nodal <= _modal_states(cap)):
        return None
    modes = default_modes(model, rate, small=0)
    return modes if cap is None else min(modes, cap)


def record_layout(model: ChainModel, data: SensorData, *, sensors=None) -> SensorLayout:
    """The sensor layout of a record: its tension columns, its sample rate, and the noise.

    Parameters
    ----------
    model : ChainModel
        Supplies the configured noise levels (``model.config.sensors``) unless ``sensors``
        is given.
    data : SensorData
    sensors : SensorSpec or SensorLayout, optional
        Anything with ``tension_noise`` (relative) and ``speed_noise`` (rad/s).

    Raises
    ------
    DataError
        When neither ``sensors`` nor the model's configuration gives the noise levels.
    """
    if sensors is None:
        if model.config is None:
            raise DataError("the model has no configuration to take the sensor noise from: "
                            "pass sensors=cfg.sensors")
        sensors = model.config.sensors
    return SensorLayout(points=tuple(int(p) for p in data.points), rate=1.0 / data.dt,
                        tension_noise=sensors.tension_noise, speed_noise=sensors.speed_noise)


def estimate_from_data(model: ChainModel, data: SensorData, *, sensors=None,
                       method: str = "kalman", noise=None, faults: FaultSettings | None = None,
                       progress: bool = False, modes: int | str | None = "auto",
                       tune_noise: bool = False, say=None,
                       reading_check: str = "strict") -> EstimateResult | BaselineResult:
    """Check the record, design an observer for its sensors and run it.

    Parameters
    ----------
    model : ChainModel
        The observer's model (full or lumped, :func:`chaintension.build_model`).
    data : SensorData
        The record (:func:`chaintension.read_sensor_table` or
        :func:`chaintension.synthesize`).
    sensors : SensorSpec or SensorLayout, optional
        The sensors' noise levels; default: the model's configuration (``cfg.sensors``).
    method : str
        A key of :data:`ESTIMATORS`: an observer of :data:`chaintension.observe.OBSERVERS`
        or a baseline of :data:`chaintension.observe.baseline.BASELINES` (``interpolate``:
        the steady profile plus interpolation between the sensors; ``calibrated``: that
        plus a model-error correction fitted on virtual-prototype runs of the configuration,
        :mod:`chaintension.observe.calibration`; ``noise``, ``faults``, ``modes`` and
        ``tune_noise`` do not apply to them). ``kalman`` is replaced by
        ``kalman-tv`` when whole rows are absent (a gap in the time stamps: the steady
        filter would predict across it with the steady covariance).
    noise : ObserverNoise, optional
        Process noise; default :class:`chaintension.observe.ObserverNoise()`.
    faults : FaultSettings, optional
    progress : bool
        A progress bar over the record.
    modes : int, "auto" or None
        Kept modes of a modal (large-scale) observer; ``None``: the nodal model as given;
        ``"auto"``: nodal up to :data:`AUTO_MODAL_STATES` states, modal beyond, and never
        more states for a lumped model than for the full one (:func:`auto_modes`).
    tune_noise : bool
        First fit the force-noise intensity to the record
        (:func:`chaintension.observe.tuning.tune_force_noise`); the result's ``tuning``
        says how.
    say : callable, optional
        Called with a line of text (the command line prints it on stderr): at each tuning
        step, at each virtual run of the ``calibrated`` estimator, before and after a design
        estimated to take more than a few seconds (with
        its estimate, :mod:`chaintension.observe.cost`), and when the time-varying filter
        runs, with its estimated speed.
    reading_check : str
        One of :data:`READING_CHECKS`: the readings are first checked against the model's
        conveyor (:func:`checked_record`; cells beyond physics become missing samples).

    Returns
    -------
    EstimateResult or BaselineResult
        The same result layout (``.tension``, ``.tension_std``, ``.to_xarray()``).

    Raises
    ------
    ObserverError
        On an unknown method.
    DataError
        Readings that do not fit the conveyor (see :func:`checked_record`).

    Examples
    --------
    >>> import numpy as np
    >>> import chaintension as ct
    >>> cfg = ct.load_preset("paper")
    >>> model = ct.build_model(cfg)
    >>> truth = ct.simulate(model, duration=0.2).to_xarray()
    >>> data = ct.synthesize(truth, ct.layout_from_config(cfg, q=8), rng=np.random.default_rng(0))
    >>> est = ct.estimate_from_data(model, data)
    >>> est.tension.shape
    (201, 146)
    """
    data = checked_record(model, data, reading_check=reading_check)
    if method in BASELINES:
        return BASELINES[method](model, data, record_layout(model, data, sensors=sensors),
                                 say=say)
    design, tuning = design_for_data(model, data, sensors=sensors, method=method, noise=noise,
                                     modes=modes, tune_noise=tune_noise, say=say)
    res = estimate(design, data, faults=faults, progress=progress)
    return res if tuning is None else dataclasses.replace(res, tuning=tuning)


def design_for_data(model: ChainModel, data: SensorData, *, sensors=None,
                    method: str = "kalman", noise=None, modes: int | str | None = "auto",
                    tune_noise: bool = False,
                    say=None) -> tuple[ObserverDesign, NoiseTuning | None]:
    """The observer :func:`estimate_from_data` runs, and its noise tuning (or ``None``).

    Same arguments as :func:`estimate_from_data`; tuning uses the record's first
    :data:`chaintension.observe.tuning.TUNE_SECONDS` seconds. ``say`` is told the design's
    estimated cost (when above a few seconds) and, for ``kalman-tv``, the real-time factor
    to expect, since it propagates the covariance at every sample.

    Returns
    -------
    (ObserverDesign, NoiseTuning or None)
    """
    layout = record_layout(model, data, sensors=sensors)
    absent_rows = bool(np.any(np.round(np.diff(data.time) / data.dt) > 1))
    if method == "kalman" and absent_rows:
        method = "kalman-tv"
    if modes == "auto":
        modes = auto_modes(model, layout.rate)
    tuning = None
    if tune_noise:
        tuning = tune_force_noise(model, layout, data, noise=noise, modes=modes, progress=say)
        noise = tuning.noise
    design = design_observer(model, layout, method=method, noise=noise, modes=modes, say=say)
    if say is not None and design.time_varying:
        say(_tv_note(design.system.n_states, layout.rate, data))
    return design, tuning


def _tv_note(n_states: int, rate: float, data: SensorData) -> str:
    """What the time-varying filter will cost on this record, said before it runs."""
    factor = tv_realtime_factor(n_states, rate)
    span = float(data.time[-1] - data.time[0]) if data.time.size > 1 else 0.0
    return (f"kalman-tv propagates its {n_states} x {n_states} covariance at every "
            f"sample: about {factor:.2g}x real time at {rate:g} Hz, "
            f"{describe_seconds(span / factor)} for this {span:.3g} s record (the steady "
            "kalman filter is 100x or more faster on a record without gaps)")
