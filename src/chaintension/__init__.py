"""chaintension: the tension in every link of a scraper-conveyor chain, from a few sensors."""

from .config import ConveyorConfig, load_config, load_preset
from .errors import ChaintensionError, ConfigError, DataError, ModelError, SimulationError
from .model import ChainModel, build_model
from .statespace import StateSpace, state_space

__version__ = "0.1.0"

__all__ = [
    "ChainModel",
    "ChaintensionError",
    "ConfigError",
    "ConveyorConfig",
    "DataError",
    "ModelError",
    "SimulationError",
    "StateSpace",
    "build_model",
    "load_config",
    "load_preset",
    "state_space",
]
