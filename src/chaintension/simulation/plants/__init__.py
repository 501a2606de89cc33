"""Truth plants behind one protocol and one registry (:data:`PLANTS`)."""

from . import linear as _linear  # noqa: F401  (registers "linear")
from . import lumped as _lumped  # noqa: F401  (registers "lumped")
from . import multibody as _multibody  # noqa: F401  (registers "multibody")
from . import prototype as _prototype  # noqa: F401  (registers "prototype")
from .base import PLANTS, LinearForm, Plant, PlantOutputs, TorqueSchedule, make_plant

__all__ = ["PLANTS", "LinearForm", "Plant", "PlantOutputs", "TorqueSchedule", "make_plant"]
