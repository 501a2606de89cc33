"""The chain model: element table, drives, sparse matrices, state space and modes.

Layer 1, over the ground floor (:mod:`chaintension.config`, :mod:`chaintension.errors`).
:func:`build_model` turns a validated configuration into a :class:`ChainModel` (MODEL.md
sections 2-4 and 8, ``docs/MODEL.md``); :func:`state_space` gives its linear state space;
:mod:`.modes` its natural frequencies and modes.
"""

from .chain import ChainModel, SteadyState, build_model, difference_operator
from .checks import check_runnable, conveyor_warnings
from .drives import DRIVES, DriveModel, drive_model
from .elements import ElementTable, element_table, lump
from .modes import lowest_modes, natural_frequencies, static_elongation
from .statespace import INPUT_FORMS, StateSpace, state_space

__all__ = ["ChainModel", "DRIVES", "DriveModel", "ElementTable", "INPUT_FORMS", "StateSpace",
           "SteadyState", "build_model", "check_runnable", "conveyor_warnings",
           "difference_operator", "drive_model", "element_table", "lowest_modes", "lump",
           "natural_frequencies", "state_space", "static_elongation"]
