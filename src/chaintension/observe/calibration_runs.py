"""What a calibration is fitted on: its settings, the virtual conveyors and their runs.

:mod:`.calibration` fits the model-error correction; this module makes what it is fitted
on, from the configuration alone: :class:`CalibrationSettings` (validated), the virtual
conveyors of :func:`calibration_configs` (the configuration and, one at a time, the coal
load, the pretension and the drive speed at ``1 -+ spread`` times the configured value),
their simulated and sampled runs (:func:`virtual_runs`), and :func:`calibration_key`, what
a calibration file records of the configuration it was made for.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time as _time
from dataclasses import dataclass

import numpy as np

from ..config import ConveyorConfig, MonitorSpec, SensorSpec, config_to_dict
from ..errors import ConfigError, SimulationError
from ..io.layout import SensorLayout
from ..io.sensor_table import SensorData
from ..io.sensors import synthesize
from ..model.chain import build_model
from ..model.elements import element_table
from ..simulation.band import TRUTH_BAND
from ..simulation.plants import PLANTS
from ..simulation.run import simulate
from .design import OBSERVERS

__all__ = ["BANDS", "TRUTH_VARIABLES", "VARIED", "CalibrationSettings", "calibration_configs",
           "calibration_key", "sample_runs", "virtual_runs", "virtual_truths"]

#: What a calibration's virtual runs may move away from the configuration: name ->
#: (section, field) of :class:`chaintension.config.ConveyorConfig`.
VARIED = {"coal": ("load", "coal_per_metre"), "pretension": ("conveyor", "pretension"),
          "speed": ("drive", "speed")}

#: How the 1 sigma of a calibration is taken from its virtual runs (see
#: :class:`CalibrationSettings`).
BANDS = ("operating-point", "fit+bias", "held-out", "fit")


@dataclass(frozen=True)
class CalibrationSettings:
    """How the virtual-prototype runs of a calibration are made.

    Attributes
    ----------
    spread : float
        Relative step of coal load, pretension and drive speed away from the configured
        values (``0 < spread < 1``); 0.25 by default.
    duration : float or None, s
        Length of each virtual run; ``None``: the configured drive ramp plus 4 s.
    plant : str
        The truth plant of the virtual runs (a key of
        :data:`chaintension.simulation.plants.PLANTS`); ``"prototype"``.
    seed : int
        Seed of the virtual runs' sensor noise (run ``k`` uses ``seed + k``).
    vary : tuple of str
        What the virtual runs move away from the configuration, each a key of
        :data:`VARIED` (default all three: 7 runs; one: 3 runs).
    band : str
        The 1 sigma: ``"operating-point"`` (default) each run's own in-sample band read
        at the record's operating point, estimated from its mean readings, speed and
        torque (:mod:`.calibration_band`); ``"fit+bias"`` the in-sample residual's band with the
        operating-point bias (each run's mean residual under the map fitted on the other
        runs) added in quadrature; ``"held-out"`` from the whole residuals of maps fitted
        with one virtual run left out, each on the run it did not see (wider: an
        extrapolation of the design); ``"fit"`` from the in-sample residual of the map
        fitted on all runs (narrower: the map has seen those errors). With one virtual run
        there is nothing to hold out and the fit's residual is used (see
        :mod:`.calibration`, step 4, for what each gave).
    check : bool
        Whether :meth:`Calibration.apply` widens the band by the held-out-sensor check on
        the record (:meth:`Calibration.check_ratio`; default ``True``).
    base : str
        The estimate the correction is fitted on top of: ``"interpolate"`` (the baseline,
        default) or an observer of :data:`chaintension.observe.OBSERVERS` (e.g. ``"kalman"``
        on a lumped model: the correction of a dimension-minimized observer), designed
        with its default noise for the model and layout.
    base_modes : int or None
        With an observer base: keep this many flexible modes (the modal observer of
        :mod:`chaintension.observe.modal`, the paper's other dimension-minimized observer)
        instead of the nodal one. ``None`` (default): nodal.
    base_state : int
        With an observer base: the observer's posterior state, projected on this many of
        its leading principal directions over the virtual runs, is a feature of the
        correction too (:mod:`.calibration_base`, which says why and what it gave); 0:
        not. 64 by default (all of a smaller state's). Ignored with the interpolation
        base, which has no state.
    phase_harmonics : int
        Harmonics of the pocket frequency in the sprocket-phase features
        (:mod:`chaintension.observe.phase`); 0: no phase features. 3 by default.
    truth_band : float or None, Hz
        The virtual truths are low-pass filtered at this band, zero-phase, before the map
        is fitted to them (:mod:`chaintension.simulation.band`): the map, and its band, are
        fitted to what an estimate is judged against, not to the meshing impacts above
        it. ``None``: the raw truth. 20 Hz by default.
    every_link : bool
        With a lumped model (``I0 > 1``): the base estimate is carried to every link of the
        full model on the steady slope (:class:`.resolution.FullResolution`) and the
        correction is fitted there, so the calibrated estimate has every link's tension
        and its own band at each (default ``True``). At the retained points the fit is the
        same as without (least squares column by column on the same features). ``False``:
        the correction at the lumped model's contact points only.
    """

    spread: float = 0.25
    duration: float | None = None
    plant: str = "prototype"
    seed: int = 1000
    vary: tuple[str, ...] = ("coal", "pretension", "speed")
    band: str = "operating-point"
    check: bool = True
    base: str = "interpolate"
    base_modes: int | None = None
    base_state: int = 64
    phase_harmonics: int = 3
    truth_band: float | None = TRUTH_BAND
    every_link: bool = True

    def __post_init__(self):
        if not (np.isfinite(self.spread) and 0 < self.spread < 1):
            raise ConfigError(f"calibration spread = {float(self.spread)!r}: expected a "
                              "number between 0 and 1 (exclusive)")
        if self.duration is not None and not (np.isfinite(self.duration)
                                              and self.duration > 0.1):
            raise ConfigError(f"calibration duration = {float(self.duration)!r}: expected "
                              "more than 0.1 s")
        bad = [v for v in self.vary if v not in VARIED]
        if bad:
            raise ConfigError(f"calibration vary = {bad[0]!r}: expected one of "
                              f"{', '.join(VARIED)}")
        if self.plant not in PLANTS:
            raise ConfigError(f"calibration plant = {self.plant!r}: expected one of "
                              f"{', '.join(PLANTS)}")
        if self.base not in ("interpolate", *OBSERVERS):
            raise ConfigError(f"calibration base = {self.base!r}: expected one of "
                              f"interpolate, {', '.join(OBSERVERS)}")
        if self.base_modes is not None:
            if (isinstance(self.base_modes, bool)
                    or not isinstance(self.base_modes, (int, np.integer))
                    or self.base_modes < 1):
                raise ConfigError(f"calibration base_modes = {self.base_modes!r}: expected a "
                                  "whole number of modes >= 1 (or None: the nodal observer)")
            if self.base == "interpolate":
                raise ConfigError("calibration base_modes needs an observer base (the "
                                  "interpolation has no modes)")
        if (isinstance(self.base_state, bool)
                or not isinstance(self.base_state, (int, np.integer))
                or not 0 <= self.base_state <= 4096):
            raise ConfigError(f"calibration base_state = {self.base_state!r}: expected a "
                              "whole number of state components in 0..4096")
        if (isinstance(self.phase_harmonics, bool)
                or not isinstance(self.phase_harmonics, (int, np.integer))
                or not 0 <= self.phase_harmonics <= 10):
            raise ConfigError(f"calibration phase_harmonics = {self.phase_harmonics!r}: "
                              "expected an integer in 0..10")
        if self.truth_band is not None and not (np.isfinite(self.truth_band)
                                                and self.truth_band > 0):
            raise ConfigError(f"calibration truth_band = {float(self.truth_band)!r}: expected "
                              "a number of Hz > 0 (or None: the raw truth)")
        if not isinstance(self.every_link, (bool, np.bool_)):
            raise ConfigError(f"calibration every_link = {self.every_link!r}: expected "
                              "true or false")
        if self.band not in BANDS:
            raise ConfigError(f"calibration band = {self.band!r}: expected one of "
                              f"{', '.join(BANDS)}")


def calibration_key(cfg: ConveyorConfig) -> str:
    """The SHA-256 (hex) of what a calibration depends on in a configuration (pure).

    The conveyor's physics (chain, conveyor, sprockets, load, friction, drive) and the
    sensors' rate and noise; not its name, the configured tension points (a calibration
    checks its layout's points itself), the sensor placement's ``allowed``, the monitor's
    settings or the scenarios, which a calibration does not depend on.
    """
    neutral = dataclasses.replace(
        cfg, name="", monitor=MonitorSpec(), scenarios=(),
        sensors=dataclasses.replace(cfg.sensors, tension_points=SensorSpec.tension_points,
                                    allowed=()))
    doc = config_to_dict(neutral)
    # left out, not only set to defaults: a new [monitor] key (with its default) would
    # otherwise change every key, and every calibration file would be refused
    for section in ("name", "monitor", "scenario"):
        doc.pop(section, None)
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def calibration_configs(cfg: ConveyorConfig, spread: float = 0.25,
                        vary: tuple[str, ...] = tuple(VARIED)) -> dict[str, ConveyorConfig]:
    """The virtual conveyors a calibration is fitted on (pure).

    Parameters
    ----------
    cfg : ConveyorConfig
        The configured conveyor.
    spread : float
        Relative step (see :class:`CalibrationSettings`).
    vary : tuple of str
        Keys of :data:`VARIED`.

    Returns
    -------
    dict
        ``{"configured": cfg, "coal x0.75": ..., "pretension x0.75": ..., ...}``: the
        configuration and, one at a time, each quantity of ``vary`` at ``1 -+ spread``
        times the configured value (a coal-free conveyor gets no coal variants).
    """
    out = {"configured": cfg}
    for f in (1 - spread, 1 + spread):
        for name in vary:
            section, field = VARIED[name]
            value = getattr(getattr(cfg, section), field)
            if value == 0:
                continue
            part = dataclasses.replace(getattr(cfg, section), **{field: f * value})
            out[f"{name} x{f:g}"] = cfg.replace(**{section: part})
    return out


#: A virtual run whose tension leaves this many times the breaking force has diverged
#: (a chain carries a few tenths of it; the run that prompted the check, the multibody
#: plant at 1.35 x pretension, reached 1e68 N and was fitted on without a word).
DIVERGED = 10.0


#: A virtual run whose every tension stays under this fraction of its conveyor's pretension
#: has lost the chain's tension (a tensioned loop cannot: found on the multibody plant at
#: 1.25 x a 60 kN pretension, a run of zero tension everywhere that the sensor check's
#: scales then took for 9-68 kN of prediction error; its cause, a settling that blew up
#: while staying finite, is fixed in the plant, and this check stays as the last guard).
SLACK = 0.05


def check_run(name: str, truth, cfg: ConveyorConfig, plant: str) -> None:
    """Refuse a virtual run whose tension is not finite, beyond :data:`DIVERGED` times the
    breaking force, or everywhere under :data:`SLACK` times the run's pretension (pure check
    of a simulated truth).

    Raises
    ------
    SimulationError
        One line naming the run, the plant and the largest tension.
    """
    tension = np.asarray(truth["tension"].values)
    limit = DIVERGED * float(cfg.chain.breaking_force)
    finite = np.isfinite(tension)
    peak = float(np.max(np.abs(tension[finite]))) if finite.any() else float("nan")
    if not finite.all() or peak > limit:
        what = (f"{np.count_nonzero(~finite)} tensions not a number" if not finite.all()
                else f"tension {peak:.3g} N, over {DIVERGED:g} x the breaking force")
        raise SimulationError(f"calibration run {name!r} on the {plant} plant diverged "
                              f"({what}): a smaller calibration spread keeps the virtual "
                              "conveyors nearer the configured one")
    pretension = float(cfg.conveyor.pretension)
    if peak < SLACK * pretension:
        raise SimulationError(f"calibration run {name!r} on the {plant} plant lost the "
                              f"chain's tension (largest {peak:.3g} N, under {SLACK:g} x its "
                              f"{pretension:.3g} N pretension): a smaller calibration spread "
                              "keeps the virtual conveyors nearer the configured one")


def virtual_runs(cfg: ConveyorConfig, layout: SensorLayout,
                 settings: CalibrationSettings | None = None, say=None
                 ) -> list[tuple[str, object, SensorData]]:
    """The virtual runs of a calibration: simulated and sampled with the layout.

    Parameters
    ----------
    cfg : ConveyorConfig
        The configured conveyor (:func:`calibration_configs` makes the runs' conveyors).
    layout : SensorLayout
    settings : CalibrationSettings, optional
    say : callable, optional
        Called with a line of text per run.

    Returns
    -------
    list of (name, truth, data)
        The run's name, its truth (:class:`xarray.Dataset` of
        :func:`chaintension.simulation.run.simulate`) and its sensor record (run ``k``'s
        noise seeded ``settings.seed + k``). Reusable for every observer model of the
        configuration (:func:`fit_calibration`'s ``runs``).
    """
    settings = settings or CalibrationSettings()
    return sample_runs(virtual_truths(cfg, layout.rate, settings, say=say), layout, settings)


#: What a calibration reads of a virtual run's truth (its sensors are sampled from it and
#: its tension is the target); the rest of a plant's result (the link velocities, a
#: sprocket plant's joints and contact forces) is dropped as each run ends: on face-300
#: a run's whole result is 1.7 GB, these 0.29 GB.
TRUTH_VARIABLES = ("tension", "speed", "torque")


def virtual_truths(cfg: ConveyorConfig, rate: float,
                   settings: CalibrationSettings | None = None, say=None
                   ) -> list[tuple[str, object]]:
    """The virtual runs' truths, simulated at ``rate`` (Hz), not yet sampled by sensors:
    what every sensor layout of one conveyor can share (:func:`sample_runs`).

    Returns
    -------
    list of (name, truth)
        Each truth with :data:`TRUTH_VARIABLES` only.
    """
    settings = settings or CalibrationSettings()
    element_table(cfg)  # validates the conveyor before the runs
    duration = settings.duration or float(cfg.drive.ramp_time) + 4.0
    configs = calibration_configs(cfg, settings.spread, settings.vary)
    out = []
    for k, (name, c) in enumerate(configs.items()):
        t1 = _time.perf_counter()
        truth = simulate(build_model(c), duration=duration, plant=settings.plant,
                         solver="rk4", sample_rate=rate).to_xarray()[list(TRUTH_VARIABLES)]
        check_run(name, truth, c, settings.plant)
        out.append((name, truth))
        if say is not None:
            say(f"calibration run {k + 1}/{len(configs)} ({name}, {settings.plant} "
                f"plant): {_time.perf_counter() - t1:.1f} s")
    return out


def sample_runs(truths: list[tuple[str, object]], layout: SensorLayout,
                settings: CalibrationSettings | None = None
                ) -> list[tuple[str, object, SensorData]]:
    """The virtual truths sampled with a layout (run ``k``'s noise seeded ``settings.seed
    + k``): :func:`virtual_runs`'s result."""
    settings = settings or CalibrationSettings()
    return [(name, truth, synthesize(truth, layout,
                                     rng=np.random.default_rng(settings.seed + k)))
            for k, (name, truth) in enumerate(truths)]
