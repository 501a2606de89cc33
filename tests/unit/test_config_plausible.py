"""Plausible ranges, unit slips, the hard cross-field bounds and ``allow_implausible``.

The ranges are data in :data:`chaintension.config.SCHEMA`; one generated test covers each
side of each range. The issue-16 configurations (values ``config check`` used to call valid)
are each checked to give one line, not a traceback or a NaN steady state.
"""

from __future__ import annotations

import math
import tomllib
from typing import Any

import pytest
import tomli_w

from chaintension.config import (
    MAX_LINKS_PER_STRAND,
    SCHEMA,
    config_from_toml,
    config_to_toml,
    preset_text,
)
from chaintension.errors import ConfigError


def paper_doc() -> dict[str, Any]:
    return tomllib.loads(preset_text("paper"))


def load(doc: dict[str, Any]):
    return config_from_toml(tomli_w.dumps(doc))


def error_of(doc: dict[str, Any]) -> str:
    with pytest.raises(ConfigError) as info:
        load(doc)
    msg = str(info.value)
    assert "\n" not in msg, msg
    return msg


def _outside(constraint: Any) -> list[float]:
    """Values just outside the plausible range but inside the hard bounds."""
    lo, hi = constraint.plausible
    out = [hi * 10 if hi > 0 else 1.0]
    if lo > 0:
        out.append(lo / 10)
    if isinstance(hi, int) and not isinstance(hi, bool) and not isinstance(lo, float):
        out = [int(v) for v in out if v >= 1 and v == int(v)] or [hi + 1]
    lt, gt = getattr(constraint, "lt", None), getattr(constraint, "gt", None)
    return [v for v in out if (lt is None or v < lt) and (gt is None or v > gt)]


RANGE_CASES = [
    pytest.param(section, key, value, id=f"{section}.{key}={value!r}")
    for section, keys in SCHEMA.items() for key, spec in keys.items()
    if getattr(spec.constraint, "plausible", None) is not None
    for value in _outside(spec.constraint)
]


def _set(doc: dict[str, Any], section: str, key: str, value: Any) -> None:
    doc[section][key] = value


@pytest.mark.parametrize("section, key, value", RANGE_CASES)
def test_every_plausible_range_rejects_outside(section: str, key: str, value: float) -> None:
    doc = paper_doc()
    _set(doc, section, key, value)
    msg = error_of(doc)
    lo, hi = SCHEMA[section][key].constraint.plausible
    assert f"{section}.{key} = {value!r}: implausible" in msg
    assert f"expected {lo:g} .. {hi:g}" in msg
    assert f"add '{section}.{key}' to allow_implausible" in msg


@pytest.mark.parametrize("section, key, value", RANGE_CASES)
def test_allow_implausible_lifts_that_range(section: str, key: str, value: float) -> None:
    doc = paper_doc()
    _set(doc, section, key, value)
    doc["allow_implausible"] = [f"{section}.{key}"]
    try:
        cfg = load(doc)
    except ConfigError as exc:  # another check may still refuse it, but not this range
        assert "implausible for a scraper conveyor" not in str(exc)
    else:
        assert cfg.allow_implausible == (f"{section}.{key}",)
        assert config_from_toml(config_to_toml(cfg)) == cfg  # the override round-trips


@pytest.mark.parametrize("section, key", [(s, k) for s, keys in SCHEMA.items()
                                          for k, spec in keys.items()
                                          if getattr(spec.constraint, "plausible", None)])
def test_presets_are_plausible(section: str, key: str) -> None:
    lo, hi = SCHEMA[section][key].constraint.plausible
    for name in ("paper", "face-300"):
        doc = tomllib.loads(preset_text(name))
        tables = ([doc[section]] if section != "sprocket" else
                  [doc["sprocket"], *(doc["sprocket"].get(e, {}) for e in ("head", "tail"))])
        for table in tables:
            if key in table:
                assert lo <= table[key] <= hi, (name, section, key)


# --------------------------------------------------------------------------- unit slips
@pytest.mark.parametrize("section, key, value, slip", [
    ("chain", "pitch", 152, "152 looks like mm, not m: did you mean 0.152?"),
    ("chain", "wire_diameter", 48.0, "looks like mm, not m: did you mean 0.048?"),
    ("conveyor", "centre_distance", 10944.0, "looks like mm, not m: did you mean 10.944?"),
    ("conveyor", "scraper_spacing", 912.0, "looks like mm, not m"),
    ("chain", "breaking_force", 2.9, "2.9 looks like MN, not N: did you mean 2.9e+06?"),
    ("chain", "breaking_force", 290.0, "looks like kN, not N: did you mean 290000?"),
    ("conveyor", "pretension", 5.0, "looks like kN, not N: did you mean 5000?"),
    ("drive", "rated_torque", 0.5, "0.5 looks like kN m, not N m: did you mean 500?"),
    ("chain", "damping_time", 1.5, "looks like ms, not s: did you mean 0.0015?"),
    ("drive", "speed", 244.5, "looks like rpm, not rad/s: did you mean 25.6"),
    ("chain", "mass_per_metre", 48000.0, "looks like g/m, not kg/m: did you mean 48?"),
    ("friction", "chain_trough", 30.0, "looks like per cent, not a fraction: did you mean 0.3?"),
])
def test_unit_slip_is_named(section: str, key: str, value: float, slip: str) -> None:
    doc = paper_doc()
    doc[section][key] = value
    msg = error_of(doc)
    assert slip in msg, msg
    assert "SI" in msg


def test_no_slip_named_where_none_fits() -> None:
    msg = error_of({**paper_doc(), "chain": {**paper_doc()["chain"], "strands": 1000}})
    assert "looks like" not in msg and "about 1000x above" in msg


# --------------------------------------------------------------------------- hard, no override
def test_pretension_at_or_above_breaking_force() -> None:
    doc = paper_doc()
    doc["conveyor"]["pretension"] = doc["chain"]["breaking_force"]
    msg = error_of(doc)
    assert "conveyor.pretension = 2900000.0: expected less than chain.breaking_force" in msg
    assert "break at rest" in msg


def test_too_many_links_even_when_allowed() -> None:
    doc = paper_doc()
    doc["allow_implausible"] = ["chain.pitch", "chain.wire_diameter",
                              "conveyor.centre_distance"]
    doc["chain"]["pitch"] = 1e-308
    doc["chain"]["wire_diameter"] = 1e-309
    msg = error_of(doc)
    assert f"inf links per strand, expected at most {MAX_LINKS_PER_STRAND}" in msg
    doc["chain"]["pitch"], doc["chain"]["wire_diameter"] = 0.152, 0.048
    doc["conveyor"]["centre_distance"] = 1e308
    assert "links per strand, expected at most" in error_of(doc)


def test_profile_loads_are_checked_for_plausibility() -> None:
    doc = paper_doc()
    doc["load"]["profile"] = [[0.0, 480.0], [5.0, 480000.0]]
    msg = error_of(doc)
    assert "load.profile[1] load = 480000.0: implausible" in msg and "g/m" in msg
    doc["allow_implausible"] = ["load.profile"]
    assert load(doc).load.profile[1] == (5.0, 480000.0)


@pytest.mark.parametrize("value, pattern", [
    ("chain.pitch", r"allow_implausible = 'chain\.pitch': expected a list of key names"),
    (["chain.pich"], r"unknown key 'chain\.pich' in allow_implausible \(did you mean "
                     r"'chain\.pitch'\?\)"),
    (["drive.mode"], r"unknown key 'drive\.mode' in allow_implausible"),
    ([1], r"allow_implausible = \[1\]: expected a list"),
])
def test_bad_allow_implausible(value: Any, pattern: str) -> None:
    doc = paper_doc()
    doc["allow_implausible"] = value
    with pytest.raises(ConfigError, match=pattern):
        load(doc)


def test_deeply_nested_profile_is_one_line() -> None:
    text = preset_text("paper").replace("profile = []", "profile = " + "[" * 2000 + "]" * 2000)
    with pytest.raises(ConfigError, match=r"malformed TOML: arrays or tables nested too deep"):
        config_from_toml(text)


def test_messages_have_plain_numbers() -> None:
    doc = paper_doc()
    doc["chain"]["pitch"] = 152
    msg = error_of(doc)
    assert "np." not in msg and "float64" not in msg
    assert math.isclose(float(msg.split("did you mean ")[1].split("?")[0]), 0.152)
