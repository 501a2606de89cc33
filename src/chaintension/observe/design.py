"""Observer design by name: the registry of methods and :func:`design_observer`.

:func:`design_observer` builds the estimation model (:mod:`.system`, or the large-scale
:mod:`.modal` one) and a gain (:mod:`.gains`) chosen by name from :data:`OBSERVERS`.
"""


from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

from ..io.layout import SensorLayout
from ..model.chain import ChainModel
from .cost import SAY_ABOVE_S, describe_seconds, design_seconds
from .gains import Gain, ObserverError, design_kalman, design_luenberger
from .modal import modal_observer_system
from .system import ObserverNoise, ObserverSystem, observer_system

__all__ = ["OBSERVERS", "ObserverDesign", "design_observer"]


@dataclass(frozen=True)
class _Method:
    design: Callable[[ObserverSystem], Gain]
    time_varying: bool


#: Observers by name; the CLI's ``--observer`` choices.
OBSERVERS: dict[str, _Method] = {
    "kalman": _Method(design_kalman, time_varying=False),
    "kalman-tv": _Method(design_kalman, time_varying=True),
    "luenberger": _Method(design_luenberger, time_varying=False),
}


@dataclass(frozen=True, eq=False)
class ObserverDesign:
    """A designed observer: its estimation model, gain and whether it is time-varying."""

    name: str
    system: ObserverSystem
    gain: Gain
    time_varying: bool

    @property
    def design_s(self) -> float:
        return self.gain.design_s


def design_observer(model: ChainModel, layout: SensorLayout, *, method: str = "kalman",
                    noise: ObserverNoise | None = None,
                    modes: int | None = None, say=None) -> ObserverDesign:
    """Design an observer of ``model`` (full or lumped) for a sensor layout.

    Parameters
    ----------
    model : ChainModel
    layout : SensorLayout
        Tension sensor points in full-model numbering, rate and noise levels.
    method : str
        A key of :data:`OBSERVERS`.
    noise : ObserverNoise, optional
    modes : int, optional
        Build a modal observer of ``model`` keeping this many flexible modes
        (:func:`chaintension.observe.modal.modal_observer_system`) instead of the nodal one.
    say : callable, optional
        Called with a line of text before a design estimated to take more than
        :data:`chaintension.observe.cost.SAY_ABOVE_S` (its size, the estimate from
        :func:`chaintension.observe.cost.design_seconds` and, for a slow ``luenberger``,
        the suggestion of ``kalman``) and once it is done.

    Raises
    ------
    ObserverError
        On an unknown method, or when the gain cannot be designed.
    """
    if method not in OBSERVERS:
        raise ObserverError(f"unknown observer {method!r}; expected one of: "
                            f"{', '.join(OBSERVERS)}")
    n_states = 2 * model.n + 2 if modes is None else 2 * modes + 4
    expect = design_seconds(method, n_states, n=model.n, modes=modes)
    loud = say is not None and expect > SAY_ABOVE_S
    if loud:
        kind = "nodal" if modes is None else f"modal, {modes} modes of {model.n} elements"
        line = (f"designing the {method} observer ({n_states} states, {kind}): "
                f"{describe_seconds(expect)}")
        if method == "luenberger":
            kalman = design_seconds("kalman", n_states, n=model.n, modes=modes)
            line += (f"; pole placement grows fast with the states: the kalman observer "
                     f"takes {describe_seconds(kalman)} (--observer kalman), or lump links "
                     "with --I0")
        say(line)
    t0 = time.perf_counter()
    if modes is None:
        system = observer_system(model, layout, noise=noise)
    else:
        system = modal_observer_system(model, layout, modes=modes, noise=noise)
    m = OBSERVERS[method]
    gain = m.design(system)
    gain = replace(gain, design_s=time.perf_counter() - t0)
    if loud:
        say(f"designed the {method} observer in {gain.design_s:.1f} s")
    return ObserverDesign(name=method, system=system, gain=gain, time_varying=m.time_varying)
