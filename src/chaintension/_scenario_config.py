"""The truth run's events: the ``[[scenario]]`` tables of a conveyor file.

Their keys (:data:`SCENARIO_SCHEMA`, constraints as data like every section of
:data:`chaintension.config.SCHEMA`), the frozen :class:`ScenarioSpec` and the checks of the
events against the loop (:func:`check_scenarios`). :mod:`chaintension.config` parses the
tables with the rest of the file and re-exports the names; the events live here because
they are one concept (what happens in a truth run, not the conveyor itself).
"""

from __future__ import annotations

from dataclasses import dataclass

from ._constraints import _Int, _Key, _OneOf, _Profile, _Real
from .errors import ConfigError

__all__ = ["SCENARIO_KINDS", "SCENARIO_SCHEMA", "SPEED_RATIO_RANGE", "ScenarioSpec",
           "check_scenarios"]

#: Events of a truth run, ``[[scenario]]`` tables (an array: any number, in any order);
#: the ``lumped`` and ``prototype`` plants honour every kind
#: (:mod:`chaintension.simulation.plants.events`).
SCENARIO_KINDS = ("chain_break", "jam", "coal_heap", "pretension_loss", "unequal_speeds",
                  "load_profile")
SCENARIO_SCHEMA: dict[str, _Key] = {
    "kind": _Key(_OneOf(SCENARIO_KINDS)),
    "time": _Key(_Real(ge=0)),
    "link": _Key(_Int(ge=0), 0),
    "factor": _Key(_Real(gt=0), 50.0),
    "length": _Key(_Real(gt=0), 3.0),
    "rate": _Key(_Real(gt=0), 0.05),
    "profile": _Key(_Profile(), ()),
}

#: Tail / head speed ratios an ``unequal_speeds`` event may ask for (beyond them one drive
#: would brake the chain against the other at several times its rated torque).
SPEED_RATIO_RANGE = (0.9, 1.1)


@dataclass(frozen=True)
class ScenarioSpec:
    """An event of a truth run (``[[scenario]]``).

    Attributes
    ----------
    kind : str
        From ``time`` on: ``chain_break``, contact point ``link`` carries no tension;
        ``jam``, element ``link`` (a stuck scraper) resists ``factor`` times its trough
        resistance; ``coal_heap``, the elements over ``length`` m from ``link`` on resist
        ``factor`` times theirs (the heap's mass is not added); ``pretension_loss``, the
        pretension falls by ``rate`` of its value per second (to zero at most);
        ``unequal_speeds``, the tail drive's synchronous speed is ``factor`` times the
        head's (droop drives, ``factor`` within :data:`SPEED_RATIO_RANGE`);
        ``load_profile``, the coal on the carrying strand follows ``profile`` (as
        ``[load] profile``).
    time : float, s
    link : int
        Contact point or element (full-model numbering) the event happens at.
    factor : float
    length : float, m
    rate : float, 1/s
    """

    kind: str
    time: float
    link: int = 0
    factor: float = 50.0
    length: float = 3.0
    rate: float = 0.05
    profile: tuple[tuple[float, float], ...] = ()


def check_scenarios(scenarios: tuple[ScenarioSpec, ...], n: int) -> None:
    """The checks of the ``[[scenario]]`` events against a loop of ``n`` contact points (a
    link inside it, an ``unequal_speeds`` ratio within :data:`SPEED_RATIO_RANGE`, a
    ``load_profile`` with a profile).

    Raises
    ------
    ConfigError
        One line naming the event and its key.
    """
    lo, hi = SPEED_RATIO_RANGE
    for j, sc in enumerate(scenarios):
        if sc.link >= n:
            raise ConfigError(f"scenario[{j}].link = {sc.link}: contact point outside the "
                              f"loop (0..{n - 1})")
        if sc.kind == "unequal_speeds" and not lo <= sc.factor <= hi:
            raise ConfigError(f"scenario[{j}].factor = {sc.factor!r}: expected a tail / head "
                              f"speed ratio from {lo:g} to {hi:g} for unequal_speeds")
        if sc.kind == "load_profile" and not sc.profile:
            raise ConfigError(f"scenario[{j}].profile = []: expected [[distance_m, kg_per_m], "
                              "...] pairs for load_profile")
