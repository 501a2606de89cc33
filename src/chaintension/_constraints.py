"""The constraint types of the configuration schema: bounds, option sets, plausible ranges.

Each constraint checks one value (``check(where, value)``: the value as stored, or a
one-line :class:`~chaintension.errors.ConfigError` naming the key, the bound and the value)
and says in words what it accepts (``describe()``); :data:`chaintension.config.SCHEMA`
declares every key of a conveyor file with one of them, so that one generated test covers
every bound. Out of ``config.py`` so that the schema module holds the schema.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

from .errors import ConfigError


@dataclass(frozen=True)
class _Real:
    """A real number with optional hard bounds (``gt``, ``ge``, ``lt``) and a plausible
    range ``plausible = (lo, hi)`` in ``unit`` (see :func:`_check_plausible`)."""

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    plausible: tuple[float, float] | None = None
    unit: str = ""

    def check(self, where: str, value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} = {value!r}: expected a number, got {_typename(value)}")
        x = _as_float(value)
        if not math.isfinite(x):
            raise ConfigError(f"{where} = {value!r}: expected a finite number")
        if self.gt is not None and not x > self.gt:
            raise ConfigError(f"{where} = {value!r}: expected a number > {self.gt:g}")
        if self.ge is not None and not x >= self.ge:
            raise ConfigError(f"{where} = {value!r}: expected a number >= {self.ge:g}")
        if self.lt is not None and not x < self.lt:
            raise ConfigError(f"{where} = {value!r}: expected a number < {self.lt:g}")
        return x

    def describe(self) -> str:
        parts = [f"> {self.gt:g}" if self.gt is not None else "",
                 f">= {self.ge:g}" if self.ge is not None else "",
                 f"< {self.lt:g}" if self.lt is not None else ""]
        bounds = " and ".join(p for p in parts if p)
        return "a number" + (f" {bounds}" if bounds else "")


@dataclass(frozen=True)
class _Int:
    """An integer with an optional lower bound and a plausible range (see :class:`_Real`)."""

    ge: int | None = None
    plausible: tuple[int, int] | None = None
    unit: str = ""

    def check(self, where: str, value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} = {value!r}: expected an integer, got {_typename(value)}")
        if self.ge is not None and value < self.ge:
            raise ConfigError(f"{where} = {value!r}: expected an integer >= {self.ge}")
        return int(value)

    def describe(self) -> str:
        return "an integer" + (f" >= {self.ge}" if self.ge is not None else "")


@dataclass(frozen=True)
class _Bool:
    def check(self, where: str, value: Any) -> bool:
        if not isinstance(value, bool):
            raise ConfigError(
                f"{where} = {value!r}: expected true or false, got {_typename(value)}")
        return value

    def describe(self) -> str:
        return "true or false"


@dataclass(frozen=True)
class _OneOf:
    options: tuple[str, ...]

    def check(self, where: str, value: Any) -> str:
        if not isinstance(value, str) or value not in self.options:
            opts = ", ".join(repr(o) for o in self.options)
            raise ConfigError(f"{where} = {value!r}: expected one of {opts}")
        return value

    def describe(self) -> str:
        return "one of " + ", ".join(repr(o) for o in self.options)


@dataclass(frozen=True)
class _Text:
    """A string, optionally non-empty."""

    nonempty: bool = False

    def check(self, where: str, value: Any) -> str:
        if not isinstance(value, str) or (self.nonempty and not value):
            raise ConfigError(f"{where} = {value!r}: expected "
                              f"{'a non-empty' if self.nonempty else 'a'} string")
        return value

    def describe(self) -> str:
        return "a non-empty string" if self.nonempty else "a string"


@dataclass(frozen=True)
class _Profile:
    """A coal-load profile: a list of ``[distance_from_head_m, kg_per_m]`` pairs."""

    def check(self, where: str, value: Any) -> tuple[tuple[float, float], ...]:
        if not isinstance(value, list):
            raise ConfigError(f"{where} = {value!r}: expected a list of [distance, kg_per_m] pairs")
        pairs = []
        for j, item in enumerate(value):
            if (not isinstance(item, list) or len(item) != 2
                    or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in item)):
                raise ConfigError(
                    f"{where}[{j}] = {item!r}: expected a pair [distance_m, kg_per_m] of numbers")
            d, c = _as_float(item[0]), _as_float(item[1])
            if d < 0 or c < 0 or not (math.isfinite(d) and math.isfinite(c)):
                raise ConfigError(f"{where}[{j}] = {item!r}: expected distance >= 0 and load >= 0")
            if pairs and d <= pairs[-1][0]:
                raise ConfigError(f"{where}[{j}] = {item!r}: distances must increase")
            pairs.append((d, c))
        return tuple(pairs)

    def describe(self) -> str:
        return "a list of [distance_m, kg_per_m] pairs"


@dataclass(frozen=True)
class _Points:
    """Tension sensor layout: an int (that many at equal intervals) or a list of points."""

    def check(self, where: str, value: Any) -> int | tuple[int, ...]:
        if isinstance(value, bool):
            raise ConfigError(f"{where} = {value!r}: expected an integer or a list of integers")
        if isinstance(value, int):
            if value < 1:
                raise ConfigError(f"{where} = {value!r}: expected an integer >= 1")
            return value
        if isinstance(value, list) and value and all(
                isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in value):
            if len(set(value)) != len(value):
                raise ConfigError(f"{where} = {value!r}: contact points must not repeat")
            return tuple(value)
        raise ConfigError(
            f"{where} = {value!r}: expected an integer >= 1 or a non-empty list of "
            "contact points (integers >= 0)")

    def describe(self) -> str:
        return "an integer >= 1 or a list of contact points"


@dataclass(frozen=True)
class _Allowed:
    """Where a tension sensor may go: a list of contact points (empty: anywhere) or a
    spacing in metres along the loop (a sensor every so many metres from the head)."""

    def check(self, where: str, value: Any) -> float | tuple[int, ...]:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            v = _as_float(value)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"{where} = {value!r}: expected a spacing in metres > 0")
            return v
        if isinstance(value, list) and all(
                isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in value):
            if len(set(value)) != len(value):
                raise ConfigError(f"{where} = {value!r}: contact points must not repeat")
            return tuple(sorted(value))
        raise ConfigError(f"{where} = {value!r}: expected a spacing in metres > 0 or a list "
                          "of contact points (integers >= 0; empty: every point)")

    def describe(self) -> str:
        return "a spacing in metres or a list of contact points (empty: every point)"


#: The tags of a PLC's node map (:class:`_NodeMap`): ``tension_<contact point>`` and these.
NODE_TAGS = ("time", "speed_head", "speed_tail", "torque_head", "torque_tail", "end_of_run")
_TAG = re.compile(r"(tension_(0|[1-9][0-9]*)|" + "|".join(NODE_TAGS) + r")\Z")
# an OPC UA node id in its string form (OPC 10000-6, 5.3.1.10): an optional namespace
# (index or URI), then a numeric, string, GUID or opaque identifier
_NODE_ID = re.compile(r"((ns=(0|[1-9][0-9]{0,4})|nsu=[^;]+);)?"
                      r"(i=[0-9]{1,10}|s=.+|g=[0-9a-fA-F]{8}(-[0-9a-fA-F]{4}){3}-[0-9a-fA-F]{12}"
                      r"|b=[A-Za-z0-9+/]+={0,2})\Z", re.DOTALL)


@dataclass(frozen=True)
class _NodeMap:
    """A PLC's node ids by tag: a table ``{tag = "ns=3;s=Name", ...}``, stored as sorted
    ``(tag, node id)`` pairs; tags are those of :data:`NODE_TAGS` and ``tension_<point>``,
    node ids the OPC UA string form, no two tags on one node."""

    def check(self, where: str, value: Any) -> tuple[tuple[str, str], ...]:
        if not isinstance(value, dict):
            raise ConfigError(f"{where} = {value!r}: expected a table of tag = \"node id\" "
                              f"(e.g. speed_head = \"ns=3;s=AFC.Speed\"), got {_typename(value)}")
        seen: dict[str, str] = {}
        for tag, node in value.items():
            if not _TAG.match(tag):
                raise ConfigError(f"{where}.{tag} = {node!r}: unknown tag; expected "
                                  f"tension_<contact point> or one of {', '.join(NODE_TAGS)}")
            if not isinstance(node, str) or not _NODE_ID.match(node):
                raise ConfigError(f"{where}.{tag} = {node!r}: expected an OPC UA node id "
                                  "such as \"ns=3;s=AFC.Speed\" or \"ns=2;i=1001\"")
            if node in seen:
                raise ConfigError(f"{where}.{tag} = {node!r}: the node of {seen[node]} too; "
                                  "expected one node per tag")
            seen[node] = tag
        return tuple(sorted(value.items()))

    def dump(self, value: tuple[tuple[str, str], ...]) -> dict[str, str]:
        """The stored pairs as the TOML table they were read from."""
        return dict(value)

    def describe(self) -> str:
        return "a table of tag = \"node id\""


_REQUIRED = object()


@dataclass(frozen=True)
class _Key:
    constraint: Any
    default: Any = _REQUIRED


def _as_float(value: int | float) -> float:
    """``float(value)``, with an integer too large for a float (TOML allows any size in
    :mod:`tomllib`) mapped to ``inf`` so that the finiteness check reports it."""
    try:
        return float(value)
    except OverflowError:
        return math.inf if value > 0 else -math.inf


def _num(x: float) -> str:
    """A number as a person writes it (``0.152``, ``1e+07``), never ``np.float64(...)``."""
    return f"{float(x):g}"


def _check_plausible(key: str, where: str, value: float, constraint: Any,
                     allowed: frozenset[str]) -> None:
    """Raise :class:`ConfigError` if ``value`` is outside the constraint's plausible range
    and ``key`` (``section.key``) is not in ``allowed``; name the likely unit slip."""
    rng = getattr(constraint, "plausible", None)
    if rng is None or key in allowed:
        return
    lo, hi = rng
    if lo <= value <= hi:
        return
    value_in, value = value, _as_float(value)  # an integer of any size: arithmetic in floats
    unit = constraint.unit
    shown = f"{_num(lo)} .. {_num(hi)}" + (f" {unit}" if unit else "")
    # of the unit slips that bring the value into range, the one nearest the range's middle
    centre = math.sqrt(lo * hi) if lo > 0 else hi / 100
    fits = [(abs(math.log10(value / factor / centre)), value / factor, typed)
            for factor, typed in _UNIT_SLIPS.get(unit, ())
            if value > 0 and lo <= value / factor <= hi]
    if fits:
        _, si, typed = min(fits)
        hint = (f"; {_num(value)} looks like {typed}, not {unit or 'a fraction'}: "
                f"did you mean {_num(si)}?")
    else:
        ratio = value / hi if value > hi else (lo / value if value > 0 else math.inf)
        hint = (f"; it is about 1000x {'above' if value > hi else 'below'} that range"
                if 300 <= ratio <= 3000 else "")
    raise ConfigError(
        f"{where} = {value_in!r}: implausible for a scraper conveyor (expected {shown}){hint}; "
        f"all values are SI; if it is meant, add {key!r} to allow_implausible")


def _typename(value: Any) -> str:
    return {bool: "a boolean", str: "a string", list: "a list", dict: "a table",
            int: "an integer", float: "a number"}.get(type(value), type(value).__name__)


#: Unit slips worth naming, per SI unit: ``(factor, unit typed)``, where a value typed in
#: that unit is ``factor`` times the SI value. A value outside its plausible range whose
#: ``value / factor`` falls inside it is reported as probably typed in that unit.
_UNIT_SLIPS: dict[str, tuple[tuple[float, str], ...]] = {
    "m": ((1e3, "mm"), (1e2, "cm"), (1e-3, "km")),
    "kg/m": ((1e3, "g/m"), (1e-3, "t/m")),
    "kg": ((1e3, "g"), (1e-3, "t")),
    "kg m^2": ((1e6, "g m^2"),),
    "N": ((1e-3, "kN"), (1e-6, "MN")),
    "N m": ((1e-3, "kN m"), (1e-6, "MN m")),
    "s": ((1e3, "ms"),),
    "rad/s": ((60 / (2 * math.pi), "rpm"),),
    "m/s": ((1e3, "mm/s"),),
    "Hz": ((1e-3, "kHz"),),
    "": ((1e2, "per cent"),),
}

