"""The plant protocol shared by every truth plant, and the registry that names them."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import scipy.sparse as sp

from ...errors import SimulationError
from ...model.chain import ChainModel

__all__ = ["Plant", "PlantOutputs", "LinearForm", "TorqueSchedule", "PLANTS", "register_plant",
           "make_plant"]

#: ``torque(t) -> ndarray (2,)``: drive torques per strand, N m, head then tail.
TorqueSchedule = Callable[[float], np.ndarray]


@dataclass(frozen=True)
class LinearForm:
    """``z' = A z + B u(t)`` for integrators that need the linear structure (``exact``).

    ``inputs(times)`` returns ``u`` at the given times, shape ``(len(times), m)``.
    """

    A: sp.csr_array
    B: sp.csr_array
    state_scale: np.ndarray
    inputs: Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class PlantOutputs:
    """Sampled outputs of a simulation, time-major.

    Attributes
    ----------
    tension : ndarray, shape (T, n), N
    velocity : ndarray, shape (T, n), m/s
    speed : ndarray, shape (T, 2), rad/s (head, tail)
    torque : ndarray, shape (T, 2), N m per strand (head, tail)
    """

    tension: np.ndarray
    velocity: np.ndarray
    speed: np.ndarray
    torque: np.ndarray


class Plant(Protocol):
    """What an integrator and the simulator need from a plant.

    State ``z = [s; v]`` of shape ``(2 n,)`` as in :mod:`chaintension.model.statespace`.
    """

    name: str
    model: ChainModel

    @property
    def n_states(self) -> int: ...

    def initial_state(self) -> np.ndarray: ...

    def rhs(self, t: float, z: np.ndarray) -> np.ndarray: ...

    def jacobian(self, t: float, z: np.ndarray) -> sp.csr_array: ...

    def spectrum_bound(self) -> np.ndarray: ...

    def linear_form(self) -> LinearForm | None: ...

    def outputs(self, times: np.ndarray, states: np.ndarray) -> PlantOutputs: ...


PLANTS: dict[str, Callable[..., Plant]] = {}


def register_plant(name: str):
    """Class decorator: add a plant factory to :data:`PLANTS` under ``name``."""

    def deco(cls):
        PLANTS[name] = cls
        cls.name = name
        return cls

    return deco


def make_plant(name: str, model: ChainModel, *, torque: TorqueSchedule | None = None) -> Plant:
    """Build the plant called ``name`` on ``model``.

    Parameters
    ----------
    name : str
        A key of :data:`PLANTS`.
    model : ChainModel
    torque : callable, optional
        Prescribed drive torques per strand ``torque(t) -> (2,)`` N m; when given the drives
        are torque drives whatever the configured mode.

    Raises
    ------
    SimulationError
        On an unknown plant name.
    """
    if name not in PLANTS:
        raise SimulationError(f"unknown plant {name!r}; expected one of: {', '.join(PLANTS)}")
    return PLANTS[name](model, torque=torque)
