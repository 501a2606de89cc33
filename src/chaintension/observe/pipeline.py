"""From a sensor record to an estimate: the observer the record needs, then the run.

:func:`estimate_from_data` is the main job's one call: it lays the sensors out from the
record's own columns and rate, takes their noise levels from the conveyor's configuration,
picks the filter for the data (``kalman`` becomes ``kalman-tv`` when whole rows are absent;
missing cells keep the steady filter with one design per set of available sensors,
:mod:`chaintension.observe.availability`), optionally fits the process noise to the record
(:mod:`chaintension.observe.tuning`) and runs :func:`chaintension.observe.estimator.estimate`.

It sits above both the estimator and the tuner (the tuner runs the estimator), so neither
imports the other's caller.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import DataError
from ..io.sensors import SensorData, SensorLayout
from ..model.chain import ChainModel
from ..model.elements import element_table
from .baseline import BASELINES, BaselineResult
from .calibration import calibrated_estimate  # noqa: F401  (registers "calibrated")
from .design import OBSERVERS, ObserverDesign, design_observer
from .estimator import EstimateResult, estimate
from .faults import FaultSettings
from .modal import default_modes
from .tuning import NoiseTuning, tune_force_noise

__all__ = ["AUTO_MODAL_STATES", "ESTIMATORS", "auto_modes", "design_for_data",
           "estimate_from_data", "record_layout"]

#: Every estimator by name: the observers, then the model-free baselines.
ESTIMATORS: tuple[str, ...] = (*OBSERVERS, *BASELINES)

#: Above this many nodal states, :func:`estimate_from_data` uses the large-scale modal observer
#: (:func:`auto_modes` says how many modes, and when a lumped model's nodal observer, though
#: under this size, would cost more than the full model's modal one).
AUTO_MODAL_STATES = 1000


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
                       tune_noise: bool = False, say=None) -> EstimateResult | BaselineResult:
    """Design an observer for the data's sensors and run it.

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
        Called with a line of text at each tuning step (and each virtual run of the
        ``calibrated`` estimator).

    Returns
    -------
    EstimateResult or BaselineResult
        The same result layout (``.tension``, ``.tension_std``, ``.to_xarray()``).

    Raises
    ------
    ObserverError
        On an unknown method.

    Examples
    --------
    >>> import numpy as np
    >>> import chaintension as ct
    >>> cfg = ct.load_preset("paper")
    >>> model = ct.build_model(cfg)
    >>> truth = ct.simulate(model, duration=0.2).to_xarray()
    >>> data = ct.synthesize(truth, ct.sensor_layout(cfg, q=8), rng=np.random.default_rng(0))
    >>> est = ct.estimate_from_data(model, data)
    >>> est.tension.shape
    (201, 146)
    """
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
    :data:`chaintension.observe.tuning.TUNE_SECONDS` seconds.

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
    return design_observer(model, layout, method=method, noise=noise, modes=modes), tuning
