"""chaintension: the tension in every link of a scraper-conveyor chain, from a few sensors.

The main job, end to end (each name is re-exported here from its layer)::

    import chaintension as ct
    cfg = ct.load_preset("paper")                        # or ct.load_config("face.toml")
    model = ct.build_model(cfg)                          # the chain model
    truth = ct.simulate(model, duration=5.0).to_xarray() # a truth run ("lumped" plant)
    data = ct.synthesize(truth, ct.layout_from_config(cfg))  # its sensors, with noise
    est = ct.estimate_from_data(model, data).to_xarray() # every link's tension and 1 sigma
    ct.rms_error(est, truth)                             # judged against the truth

Layers, bottom up (``docs/ARCHITECTURE.md``): ground floor (:mod:`.config`, :mod:`.errors`,
:mod:`.memory`), :mod:`.model`, :mod:`.io`, :mod:`.simulation`, :mod:`.observe`,
:mod:`.plot`, :mod:`.study`, and the command line :mod:`.cli` on top.
"""

from ._version import __version__
from .config import ConveyorConfig, load_config, load_preset
from .errors import (
    ChaintensionError,
    ConfigError,
    DataError,
    ModelError,
    OutputError,
    SimulationError,
)
from .io import (
    SensorData,
    SensorLayout,
    layout_from_config,
    read_sensor_table,
    synthesize,
    write_sensor_table,
)
from .model import ChainModel, StateSpace, build_model, natural_frequencies, state_space
from .observe import (
    EstimateResult,
    ObserverNoise,
    design_observer,
    estimate,
    estimate_from_data,
    observability,
)
from .simulation import SimulationResult, read_result, simulate, simulate_to_file
from .study import ErrorSummary, rms_error

__all__ = [
    "ChainModel",
    "ChaintensionError",
    "ConfigError",
    "ConveyorConfig",
    "DataError",
    "ErrorSummary",
    "EstimateResult",
    "ModelError",
    "ObserverNoise",
    "OutputError",
    "SensorData",
    "SensorLayout",
    "SimulationError",
    "SimulationResult",
    "StateSpace",
    "__version__",
    "build_model",
    "design_observer",
    "estimate",
    "estimate_from_data",
    "layout_from_config",
    "load_config",
    "load_preset",
    "natural_frequencies",
    "observability",
    "read_result",
    "read_sensor_table",
    "rms_error",
    "simulate",
    "simulate_to_file",
    "state_space",
    "synthesize",
    "write_sensor_table",
]
