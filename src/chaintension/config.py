"""Conveyor configuration: frozen dataclasses, TOML loading, validation and presets.

A conveyor is one TOML file whose sections and keys are declared once, as data, in
:data:`SCHEMA`. Every value is checked against its constraint at the boundary
(:func:`load_config`, :func:`config_from_dict`); the dataclasses behind it are then
trusted everywhere else. All values are SI (m, kg, s, N, N m, rad/s).

Examples
--------
>>> from chaintension.config import load_preset
>>> cfg = load_preset("paper")
>>> cfg.links_per_strand
72
"""

from __future__ import annotations

import dataclasses
import difflib
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import tomli_w

from ._constraints import (  # the schema's constraint types
    _REQUIRED,
    _Allowed,
    _Bool,
    _check_plausible,
    _Int,
    _Key,
    _OneOf,
    _Points,
    _Profile,
    _Real,
    _typename,
)
from ._monitor_config import MONITOR_SCHEMA, MonitorSpec, check_monitor
from ._scenario_config import (  # the [[scenario]] events
    SCENARIO_KINDS,
    SCENARIO_SCHEMA,
    SPEED_RATIO_RANGE,
    ScenarioSpec,
    check_scenarios,
)
from .errors import ConfigError

__all__ = [
    "ChainSpec",
    "ConveyorSpec",
    "SprocketSpec",
    "LoadSpec",
    "FrictionSpec",
    "DriveSpec",
    "SensorSpec",
    "MonitorSpec",
    "ScenarioSpec",
    "SCENARIO_KINDS",
    "SCENARIO_SCHEMA",
    "SPEED_RATIO_RANGE",
    "ConveyorConfig",
    "SCHEMA",
    "PRESETS",
    "MIN_LINKS_PER_STRAND",
    "MAX_LINKS_PER_STRAND",
    "load_config",
    "load_preset",
    "config_from_dict",
    "config_from_toml",
    "config_to_dict",
    "config_to_toml",
]

#: Fewest links per strand a conveyor may have ("a centre distance of a few pitches").
MIN_LINKS_PER_STRAND = 4


#: Every section and key of a conveyor file with its constraint and default
#: (``_REQUIRED`` where a user must give it). One generated test covers each entry.
#:
#: Two kinds of bound, both data here and each covered by a generated test:
#:
#: - the hard bounds (``gt``, ``ge``, ``lt``): outside them the value means nothing
#:   (a negative mass) and is always an error;
#: - ``plausible = (lo, hi)``: what a real armoured face conveyor, or a laboratory rig of
#:   one, can have (chains 14x50 to 60x181, faces up to about 1 km, drives up to some MW).
#:   A value outside is almost always a slip (a unit, a digit) and would otherwise run into
#:   overflow, a stalled drive or a simulation of days; it is an error that names the range
#:   and the likely unit slip, unless the file lists the key in ``allow_implausible``
#:   (a deliberate extreme, kept with the file that needs it). The ranges are wide on
#:   purpose: a value inside one can still give an absurd conveyor, which the model-level
#:   checks (:mod:`chaintension.model.checks`) catch from the steady state.
SCHEMA: dict[str, dict[str, _Key]] = {
    "chain": {
        "pitch": _Key(_Real(gt=0, plausible=(0.01, 0.5), unit="m")),
        "wire_diameter": _Key(_Real(gt=0, plausible=(0.003, 0.2), unit="m")),
        "mass_per_metre": _Key(_Real(gt=0, plausible=(0.1, 500.0), unit="kg/m")),
        "axial_stiffness": _Key(_Real(gt=0, plausible=(1e4, 1e10), unit="N")),
        "damping_time": _Key(_Real(ge=0, plausible=(0.0, 1e-2), unit="s"), 1.5e-5),
        "breaking_force": _Key(_Real(gt=0, plausible=(1e3, 1e8), unit="N")),
        "strands": _Key(_Int(ge=1, plausible=(1, 3)), 2),
    },
    "conveyor": {
        "centre_distance": _Key(_Real(gt=0, plausible=(0.01, 1000.0), unit="m")),
        "pretension": _Key(_Real(gt=0, plausible=(10.0, 1e7), unit="N")),
        "scraper_spacing": _Key(_Real(gt=0, plausible=(0.02, 20.0), unit="m")),
        "scraper_mass": _Key(_Real(ge=0, plausible=(0.0, 1000.0), unit="kg")),
    },
    "sprocket": {
        "pockets": _Key(_Int(ge=3, plausible=(3, 30))),
        "inertia": _Key(_Real(gt=0, plausible=(1e-4, 1e6), unit="kg m^2")),
    },
    "load": {
        "coal_per_metre": _Key(_Real(ge=0, plausible=(0.0, 5000.0), unit="kg/m")),
        "profile": _Key(_Profile(), ()),
    },
    "friction": {
        "chain_trough": _Key(_Real(ge=0, plausible=(0.0, 2.0))),
        "coal_trough": _Key(_Real(ge=0, plausible=(0.0, 2.0))),
        "regularisation_speed": _Key(_Real(gt=0, plausible=(1e-4, 1.0), unit="m/s"), 0.01),
    },
    "drive": {
        "mode": _Key(_OneOf(("droop", "torque", "speed")), "droop"),
        "head": _Key(_Bool(), True),
        "tail": _Key(_Bool(), True),
        "speed": _Key(_Real(gt=0, plausible=(0.05, 50.0), unit="rad/s")),
        "ramp_time": _Key(_Real(ge=0, plausible=(0.0, 600.0), unit="s"), 1.0),
        "rated_torque": _Key(_Real(gt=0, plausible=(1.0, 1e7), unit="N m")),
        "rated_slip": _Key(_Real(gt=0, lt=1, plausible=(1e-3, 0.3)), 0.02),
    },
    "sensors": {
        "tension_points": _Key(_Points(), 8),
        "rate": _Key(_Real(gt=0, plausible=(1.0, 1e5), unit="Hz"), 1000.0),
        "tension_noise": _Key(_Real(ge=0, plausible=(0.0, 1.0)), 0.01),
        "speed_noise": _Key(_Real(ge=0, plausible=(0.0, 10.0), unit="rad/s"), 0.001),
        "allowed": _Key(_Allowed(), ()),
    },
    # the live service (chaintension.live): its keys are in _monitor_config.py
    "monitor": MONITOR_SCHEMA,
}

#: Most links per strand a model may have, whatever ``allow_implausible`` says: 10^6 links
#: (a 152 km face at the paper's pitch) is 2,000,002 elements, whose element table alone
#: is some 0.3 GB; beyond it even ``config check`` would not fit in memory.
MAX_LINKS_PER_STRAND = 1_000_000

_SPROCKET_ENDS = ("head", "tail")

# --------------------------------------------------------------------------- dataclasses
@dataclass(frozen=True)
class ChainSpec:
    """One strand of round-link chain.

    Attributes
    ----------
    pitch : float
        Link pitch, m.
    wire_diameter : float
        Link wire diameter, m.
    mass_per_metre : float
        Mass of one strand, kg/m.
    axial_stiffness : float
        EA of one strand, N. The link stiffness is ``k = EA / pitch`` (N/m).
    damping_time : float
        Kelvin damping time ``beta``, s: ``c = beta * k``.
    breaking_force : float
        Minimum breaking force of one strand, N.
    strands : int
        Number of strands (chains) on the conveyor.
    """

    pitch: float
    wire_diameter: float
    mass_per_metre: float
    axial_stiffness: float
    damping_time: float
    breaking_force: float
    strands: int


@dataclass(frozen=True)
class ConveyorSpec:
    """Layout: centre distance (m), pretension per strand (N), scrapers (m, kg each)."""

    centre_distance: float
    pretension: float
    scraper_spacing: float
    scraper_mass: float


@dataclass(frozen=True)
class SprocketSpec:
    """A sprocket: ``pockets`` (z) and rotational inertia per shaft, all strands (kg m^2)."""

    pockets: int
    inertia: float


@dataclass(frozen=True)
class LoadSpec:
    """Coal on the carrying strand, kg/m of the whole conveyor.

    ``profile`` optionally gives the load along the face as ``(distance_from_head_m,
    kg_per_m)`` pairs, linearly interpolated and held constant beyond its ends; when
    empty the load is uniform at ``coal_per_metre``.
    """

    coal_per_metre: float
    profile: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class FrictionSpec:
    """Coulomb coefficients (chain and coal on the trough) and tanh regularisation (m/s)."""

    chain_trough: float
    coal_trough: float
    regularisation_speed: float = 0.01


@dataclass(frozen=True)
class DriveSpec:
    """Drives: ``mode`` (droop, torque, or speed: the sprocket speed prescribed and the torque
    read from the constraint, prototype plant only), which ends are driven, nominal
    sprocket speed (rad/s), start-up ramp (s), rated torque per shaft (N m), rated slip."""

    mode: str
    head: bool
    tail: bool
    speed: float
    ramp_time: float
    rated_torque: float
    rated_slip: float


@dataclass(frozen=True)
class SensorSpec:
    """Tension sensor layout and sample rate (Hz); noise as fraction (tension), rad/s (speed).

    ``allowed`` says where sensor placement (``chaintension design``) may put a tension
    sensor: contact points (empty: every point) or a spacing in metres along the loop.
    """

    tension_points: int | tuple[int, ...] = 8
    rate: float = 1000.0
    tension_noise: float = 0.01
    speed_noise: float = 0.001
    allowed: float | tuple[int, ...] = ()


@dataclass(frozen=True)
class ConveyorConfig:
    """A whole conveyor. Build with :func:`load_config` or :func:`config_from_dict`.

    ``allow_implausible`` lists the keys (``"section.key"``) whose values the file means
    although they are outside the plausible ranges of :data:`SCHEMA`.
    """

    name: str
    chain: ChainSpec
    conveyor: ConveyorSpec
    sprocket_head: SprocketSpec
    sprocket_tail: SprocketSpec
    load: LoadSpec
    friction: FrictionSpec
    drive: DriveSpec
    sensors: SensorSpec = field(default_factory=SensorSpec)
    allow_implausible: tuple[str, ...] = ()
    monitor: MonitorSpec = field(default_factory=MonitorSpec)
    scenarios: tuple[ScenarioSpec, ...] = ()

    @property
    def links_per_strand(self) -> int:
        """``Ns = round(centre_distance / pitch)``."""
        return int(round(self.conveyor.centre_distance / self.chain.pitch))

    @property
    def n_elements(self) -> int:
        """``n = 2 Ns + 2``."""
        return 2 * self.links_per_strand + 2

    def replace(self, **sections: Any) -> ConveyorConfig:
        """Return a copy with whole sections replaced, validated again.

        Examples
        --------
        >>> cfg = load_preset("paper")
        >>> import dataclasses
        >>> cfg2 = cfg.replace(conveyor=dataclasses.replace(cfg.conveyor, pretension=8e4))
        >>> cfg2.conveyor.pretension
        80000.0
        """
        return config_from_dict(config_to_dict(dataclasses.replace(self, **sections)))


_SECTION_CLASS = {
    "chain": ChainSpec,
    "conveyor": ConveyorSpec,
    "load": LoadSpec,
    "friction": FrictionSpec,
    "drive": DriveSpec,
    "sensors": SensorSpec,
    "monitor": MonitorSpec,
}


# --------------------------------------------------------------------------- parsing
def _unknown(what: str, name: str, known: list[str]) -> ConfigError:
    close = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return ConfigError(f"unknown {what}{hint}; expected one of: {', '.join(known)}")


def _unknown_key(section: str, key: str, value: Any, known: list[str]) -> ConfigError:
    return _unknown(f"key {section}.{key} = {value!r} in [{section}]", key, known)


def _parse_section(section: str, raw: Any, schema: dict[str, _Key],
                   base: dict[str, Any] | None = None, *,
                   allowed: frozenset[str] = frozenset(),
                   schema_section: str | None = None) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise ConfigError(f"[{section}] = {raw!r}: expected a table, got {_typename(raw)}")
    for key in raw:
        if key not in schema:
            raise _unknown_key(section, key, raw[key], list(schema))
    out: dict[str, Any] = {}
    for key, spec in schema.items():
        if key in raw:
            out[key] = spec.constraint.check(f"{section}.{key}", raw[key])
            _check_plausible(f"{schema_section or section}.{key}", f"{section}.{key}",
                             out[key], spec.constraint, allowed)
        elif base is not None and key in base:
            out[key] = base[key]
        elif spec.default is not _REQUIRED:
            out[key] = spec.default
        else:
            raise ConfigError(
                f"{section}.{key} is missing: expected {spec.constraint.describe()}")
    return out


def config_from_dict(data: dict[str, Any]) -> ConveyorConfig:
    """Validate a parsed TOML document and build a :class:`ConveyorConfig`.

    Parameters
    ----------
    data : dict
        The document as :mod:`tomllib` returns it.

    Returns
    -------
    ConveyorConfig

    Raises
    ------
    ConfigError
        On an unknown section or key, a wrong type, a value out of range, a missing
        required key, or a centre distance shorter than ``MIN_LINKS_PER_STRAND`` pitches.
        The message names the key, the value and what was expected.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"configuration: expected a table, got {_typename(data)}")
    known = ["name", *SCHEMA, "allow_implausible", "scenario"]
    for key in data:
        if key not in known:
            raise _unknown(f"section {key!r}", key, known)
    name = data.get("name", "unnamed")
    if not isinstance(name, str) or not name:
        raise ConfigError(f"name = {name!r}: expected a non-empty string")
    allowed = _parse_allowed(data.get("allow_implausible", []))
    parsed: dict[str, Any] = {}
    for section, schema in SCHEMA.items():
        if section == "sprocket":
            continue
        required = [k for k, s in schema.items() if s.default is _REQUIRED]
        if section not in data and required:
            raise ConfigError(f"section [{section}] is missing; it needs keys: "
                              f"{', '.join(required)}")
        raw = data.get(section, {})
        parsed[section] = _SECTION_CLASS[section](
            **_parse_section(section, raw, schema, allowed=allowed))
    _check_profile_plausible(parsed["load"].profile, allowed)

    sprocket_raw = data.get("sprocket")
    if sprocket_raw is None:
        raise ConfigError("section [sprocket] is missing; it needs keys: pockets, inertia")
    if not isinstance(sprocket_raw, dict):
        raise ConfigError(f"[sprocket] = {sprocket_raw!r}: expected a table, "
                          f"got {_typename(sprocket_raw)}")
    for key in sprocket_raw:
        if key not in SCHEMA["sprocket"] and key not in _SPROCKET_ENDS:
            raise _unknown_key("sprocket", key, sprocket_raw[key],
                               [*SCHEMA["sprocket"], *_SPROCKET_ENDS])
    common = {k: v for k, v in sprocket_raw.items() if k not in _SPROCKET_ENDS}
    base = _parse_section("sprocket", {k: v for k, v in common.items()},
                          {k: _Key(s.constraint, None) for k, s in SCHEMA["sprocket"].items()},
                          allowed=allowed)
    base = {k: v for k, v in base.items() if v is not None}
    ends = {}
    for end in _SPROCKET_ENDS:
        raw_end = sprocket_raw.get(end, {})
        ends[end] = SprocketSpec(**_parse_section(f"sprocket.{end}", raw_end,
                                                  SCHEMA["sprocket"], base=base,
                                                  allowed=allowed, schema_section="sprocket"))

    raw_sc = data.get("scenario", [])
    if not isinstance(raw_sc, list):
        raise ConfigError(f"scenario = {raw_sc!r}: expected [[scenario]] tables")
    scenarios = tuple(ScenarioSpec(**_parse_section(f"scenario[{j}]", item, SCENARIO_SCHEMA))
                      for j, item in enumerate(raw_sc))
    cfg = ConveyorConfig(name=name, sprocket_head=ends["head"], sprocket_tail=ends["tail"],
                         allow_implausible=tuple(sorted(allowed)), scenarios=scenarios,
                         **parsed)
    _check_cross_fields(cfg)
    return cfg


def _parse_allowed(value: Any) -> frozenset[str]:
    """``allow_implausible``: a list of ``"section.key"`` names of keys with a plausible range."""
    keys = [f"{s}.{k}" for s, keys in SCHEMA.items() for k, spec in keys.items()
            if getattr(spec.constraint, "plausible", None) is not None] + ["load.profile"]
    if not isinstance(value, list) or not all(isinstance(x, str) for x in value):
        raise ConfigError(f"allow_implausible = {value!r}: expected a list of key names "
                          f"such as ['chain.pitch']")
    for name in value:
        if name not in keys:
            raise _unknown(f"key {name!r} in allow_implausible", name, keys)
    return frozenset(value)


def _check_profile_plausible(profile: tuple[tuple[float, float], ...],
                             allowed: frozenset[str]) -> None:
    """Each load of the profile within the plausible range of ``load.coal_per_metre``."""
    constraint = SCHEMA["load"]["coal_per_metre"].constraint
    for j, (_, load) in enumerate(profile):
        _check_plausible("load.profile", f"load.profile[{j}] load", load, constraint, allowed)


def _check_cross_fields(cfg: ConveyorConfig) -> None:
    """Checks across keys. The hard ones (no override): a loop of at least
    ``MIN_LINKS_PER_STRAND`` and at most ``MAX_LINKS_PER_STRAND`` links; a wire thinner
    than the pitch; a driven sprocket; sensors inside the loop; a pretension below the
    breaking force (the chain would break standing still)."""
    cd, pitch = cfg.conveyor.centre_distance, cfg.chain.pitch
    ratio = cd / pitch
    if not ratio <= MAX_LINKS_PER_STRAND:
        raise ConfigError(
            f"conveyor.centre_distance = {cd!r} with chain.pitch = {pitch!r}: "
            f"{ratio:.3g} links per strand, expected at most {MAX_LINKS_PER_STRAND} "
            f"(a model that large does not fit in memory)")
    min_cd = MIN_LINKS_PER_STRAND * pitch
    # the relative slack admits a centre distance written as exactly 4 pitches in decimal
    if cfg.links_per_strand < MIN_LINKS_PER_STRAND or cd < min_cd * (1 - 1e-9):
        raise ConfigError(
            f"conveyor.centre_distance = {cd!r}: expected at least "
            f"{MIN_LINKS_PER_STRAND} pitches ({min_cd:g} m for pitch {pitch:g} m), "
            f"got {cd / pitch:.3g} pitches")
    if cfg.chain.wire_diameter >= cfg.chain.pitch:
        raise ConfigError(
            f"chain.wire_diameter = {cfg.chain.wire_diameter!r}: expected less than the "
            f"pitch {cfg.chain.pitch!r}")
    if cfg.conveyor.pretension >= cfg.chain.breaking_force:
        raise ConfigError(
            f"conveyor.pretension = {cfg.conveyor.pretension!r}: expected less than "
            f"chain.breaking_force = {cfg.chain.breaking_force!r} (both per strand, N): "
            f"the chain would break at rest")
    if not (cfg.drive.head or cfg.drive.tail):
        raise ConfigError("drive.head = false and drive.tail = false: expected at least one "
                          "driven sprocket")
    points = cfg.sensors.tension_points
    n = cfg.n_elements
    if isinstance(points, int):
        if points > n:
            raise ConfigError(f"sensors.tension_points = {points}: expected at most the "
                              f"number of contact points, {n}")
    else:
        bad = [p for p in points if p >= n]
        if bad:
            raise ConfigError(f"sensors.tension_points = {list(points)!r}: contact point "
                              f"{bad[0]} is outside the loop (0..{n - 1})")
    allowed = cfg.sensors.allowed
    if isinstance(allowed, tuple) and allowed and allowed[-1] >= n:
        raise ConfigError(f"sensors.allowed = {list(allowed)!r}: contact point {allowed[-1]} "
                          f"is outside the loop (0..{n - 1})")
    check_scenarios(cfg.scenarios, n)
    check_monitor(cfg.monitor, cfg.sensors.rate)


def config_from_toml(text: str, *, source: str = "<string>") -> ConveyorConfig:
    """Parse and validate TOML text. Malformed TOML raises :class:`ConfigError` with the line."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: malformed TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{source}: malformed TOML: arrays or tables nested too deep "
                          f"(a conveyor file needs at most 3 levels)") from None
    try:
        return config_from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def load_config(path: str | Path) -> ConveyorConfig:
    """Read and validate a conveyor TOML file.

    Raises
    ------
    ConfigError
        If the file is missing or unreadable, or its content is invalid.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {str(p)!r}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read config file {str(p)!r}: {exc}") from None
    return config_from_toml(text, source=str(p))


#: Names of the presets shipped inside the package.
PRESETS: tuple[str, ...] = ("paper", "face-300")


def preset_text(name: str) -> str:
    """The TOML text of an embedded preset, comments included."""
    if name not in PRESETS:
        close = difflib.get_close_matches(name, PRESETS, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ConfigError(f"unknown preset {name!r}{hint}; expected one of: {', '.join(PRESETS)}")
    return resources.files("chaintension.presets").joinpath(f"{name}.toml").read_text("utf-8")


def load_preset(name: str) -> ConveyorConfig:
    """Load an embedded preset (``"paper"`` or ``"face-300"``)."""
    return config_from_toml(preset_text(name), source=f"preset {name!r}")


def config_to_dict(cfg: ConveyorConfig) -> dict[str, Any]:
    """The full configuration as a TOML-ready dict (every key, defaults included)."""
    out: dict[str, Any] = {"name": cfg.name}
    if cfg.allow_implausible:
        out["allow_implausible"] = list(cfg.allow_implausible)
    for section in SCHEMA:
        if section == "sprocket":
            out["sprocket"] = {"head": dataclasses.asdict(cfg.sprocket_head),
                               "tail": dataclasses.asdict(cfg.sprocket_tail)}
            continue
        d = dataclasses.asdict(getattr(cfg, section))
        for key, value in d.items():
            dump = getattr(SCHEMA[section][key].constraint, "dump", None)
            if dump is not None:
                d[key] = dump(value)
            elif isinstance(value, tuple):
                d[key] = [list(v) if isinstance(v, tuple) else v for v in value]
        out[section] = d
    if cfg.scenarios:
        out["scenario"] = [{**dataclasses.asdict(sc), "profile": [list(v) for v in sc.profile]}
                           for sc in cfg.scenarios]
    return out


def config_to_toml(cfg: ConveyorConfig) -> str:
    """The full configuration as TOML text; :func:`config_from_toml` reads it back unchanged."""
    return tomli_w.dumps(config_to_dict(cfg))
