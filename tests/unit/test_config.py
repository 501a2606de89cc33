"""Validation of conveyor TOML files (``chaintension.config``).

The contract: every bad input raises :class:`ConfigError` with one line naming the key
(``section.key``), the value and what was expected. One generated test covers every entry
of :data:`SCHEMA`, with the bad values derived from the entry's constraint.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import re
import tomllib
from typing import Any

import pytest
import tomli_w

from chaintension._constraints import (
    _REQUIRED,
    _Allowed,
    _Bool,
    _Int,
    _NodeMap,
    _OneOf,
    _Points,
    _Profile,
    _Real,
    _Text,
)
from chaintension.config import (
    MIN_LINKS_PER_STRAND,
    PRESETS,
    SCHEMA,
    ConveyorConfig,
    SprocketSpec,
    config_from_dict,
    config_from_toml,
    config_to_dict,
    config_to_toml,
    load_config,
    load_preset,
    preset_text,
)
from chaintension.errors import ChaintensionError, ConfigError

PAPER_PITCH = 0.152
PAPER_N = 2 * 72 + 2  # contact points of the paper preset


# --------------------------------------------------------------------------- helpers
def paper_doc() -> dict[str, Any]:
    """The paper preset as the dict tomllib returns (a fresh copy each time)."""
    return tomllib.loads(preset_text("paper"))


def load_doc(doc: dict[str, Any]) -> ConveyorConfig:
    """Validate ``doc`` the way a file is read: dump to TOML, parse, validate."""
    return config_from_toml(tomli_w.dumps(doc))


def with_value(section: str, key: str, value: Any) -> dict[str, Any]:
    doc = paper_doc()
    doc[section][key] = value
    return doc


def error_of(doc: dict[str, Any]) -> str:
    with pytest.raises(ConfigError) as info:
        load_doc(doc)
    msg = str(info.value)
    assert "\n" not in msg, msg
    return msg


def _bad_values(constraint: Any) -> list[Any]:
    """Values that violate ``constraint``, derived from its type and bounds."""
    if isinstance(constraint, _Real):
        out: list[Any] = ["1.0", True, math.inf, math.nan]
        if constraint.gt is not None:
            out += [constraint.gt, constraint.gt - 1]
        if constraint.ge is not None:
            out += [constraint.ge - 1, constraint.ge - 1e-3]
        if constraint.lt is not None:
            out += [constraint.lt, constraint.lt + 1]
        return out
    if isinstance(constraint, _Int):
        out = [1.5, True, "2"]
        if constraint.ge is not None:
            out += [constraint.ge - 1]
        return out
    if isinstance(constraint, _Bool):
        return ["yes", 1]
    if isinstance(constraint, _OneOf):
        assert "bogus" not in constraint.options
        return ["bogus", 1]
    if isinstance(constraint, _Profile):
        return ["flat", 5, [[1.0, 2.0], [0.5, 1.0]], [[0.0, -1.0]], [[0.0]], [["a", 1.0]]]
    if isinstance(constraint, _Points):
        return [0, -3, 1.5, True, [], [1, 1], [-1], [1.5], "8"]
    if isinstance(constraint, _Allowed):
        return [0, -10.0, math.inf, math.nan, True, "10", [1, 1], [-1], [1.5], [True]]
    if isinstance(constraint, _Text):
        return [1, True, *([""] if constraint.nonempty else [])]
    if isinstance(constraint, _NodeMap):
        return ["ns=2;s=X", [], {"speed": "ns=2;s=X"}, {"time": "x=1"}, {"time": 5},
                {"tension_01": "ns=2;i=1"}, {"time": "ns=2;i=1", "speed_head": "ns=2;i=1"}]
    raise TypeError(f"no bad values for constraint {constraint!r}: extend _bad_values")


SCHEMA_CASES = [
    pytest.param(section, key, bad, id=f"{section}.{key}={bad!r}")
    for section, keys in SCHEMA.items()
    for key, spec in keys.items()
    for bad in _bad_values(spec.constraint)
]
REQUIRED = [(s, k) for s, keys in SCHEMA.items() for k, spec in keys.items()
            if spec.default is _REQUIRED]
OPTIONAL = [(s, k) for s, keys in SCHEMA.items() for k, spec in keys.items()
            if spec.default is not _REQUIRED]


# --------------------------------------------------------------------------- baseline
def test_valid_baseline_loads() -> None:
    # every negative test below edits this document; it must be valid as it is
    cfg = load_doc(paper_doc())
    assert cfg == load_preset("paper")
    assert cfg.links_per_strand == 72
    assert cfg.n_elements == PAPER_N


@pytest.mark.parametrize("name, ns", [("paper", 72), ("face-300", 1974)])
def test_presets_load(name: str, ns: int) -> None:
    cfg = load_preset(name)
    assert cfg.name == name
    assert cfg.links_per_strand == ns
    assert cfg.sprocket_head.pockets == 7
    assert cfg.sprocket_head == cfg.sprocket_tail


def test_presets_tuple_matches_files() -> None:
    assert set(PRESETS) == {"paper", "face-300"}


@pytest.mark.parametrize("name, hint", [("bogus", None), ("papr", "paper")])
def test_unknown_preset(name: str, hint: str | None) -> None:
    with pytest.raises(ConfigError, match=f"unknown preset '{name}'") as info:
        load_preset(name)
    if hint:
        assert f"did you mean '{hint}'" in str(info.value)
    else:
        assert "did you mean" not in str(info.value)


def test_config_error_is_a_chaintension_error() -> None:
    with pytest.raises(ChaintensionError):
        load_doc(with_value("chain", "pitch", -1.0))


# --------------------------------------------------------------------------- generated
@pytest.mark.parametrize("section, key, bad", SCHEMA_CASES)
def test_every_schema_key_rejects_a_bad_value(section: str, key: str, bad: Any) -> None:
    doc = paper_doc()
    target = doc["sprocket"] if section == "sprocket" else doc.setdefault(section, {})
    target[key] = bad
    msg = error_of(doc)
    assert f"{section}.{key}" in msg
    assert "expected" in msg or "must" in msg
    if not (isinstance(SCHEMA[section][key].constraint, _Profile) and isinstance(bad, list)
            or isinstance(SCHEMA[section][key].constraint, _NodeMap) and isinstance(bad, dict)):
        assert repr(bad) in msg  # the whole value is named (a profile names the bad pair)


@pytest.mark.parametrize("end", ["head", "tail"])
@pytest.mark.parametrize("key", list(SCHEMA["sprocket"]))
def test_every_sprocket_key_rejects_a_bad_override(end: str, key: str) -> None:
    for bad in _bad_values(SCHEMA["sprocket"][key].constraint):
        doc = paper_doc()
        doc["sprocket"][end] = {key: bad}
        msg = error_of(doc)
        assert f"sprocket.{end}.{key} = {bad!r}" in msg


@pytest.mark.parametrize("section, key", REQUIRED, ids=[f"{s}.{k}" for s, k in REQUIRED])
def test_removing_a_required_key_is_missing(section: str, key: str) -> None:
    doc = paper_doc()
    del doc[section][key]
    msg = error_of(doc)
    # sprocket keys are looked up per end after [sprocket] supplied nothing
    assert re.search(rf"\b{section}(\.head|\.tail)?\.{key} is missing: "
                     r"expected (a number|an integer) ", msg), msg
    assert SCHEMA[section][key].constraint.describe() in msg


@pytest.mark.parametrize("section, key", OPTIONAL, ids=[f"{s}.{k}" for s, k in OPTIONAL])
def test_removing_an_optional_key_gives_its_default(section: str, key: str) -> None:
    doc = paper_doc()
    doc[section][key] = _bad_values(SCHEMA[section][key].constraint)[0]
    with pytest.raises(ConfigError):
        load_doc(doc)  # the key is read when present ...
    del doc[section][key]
    cfg = load_doc(doc)  # ... and defaulted when absent
    value = getattr(getattr(cfg, section), key)
    assert value == SCHEMA[section][key].default


@pytest.mark.parametrize("section", [s for s in SCHEMA if any(
    spec.default is _REQUIRED for spec in SCHEMA[s].values())])
def test_missing_section_names_its_keys(section: str) -> None:
    doc = paper_doc()
    del doc[section]
    msg = error_of(doc)
    assert f"section [{section}] is missing" in msg
    for key, spec in SCHEMA[section].items():
        if spec.default is _REQUIRED:
            assert key in msg


def test_sensors_section_is_optional() -> None:
    doc = paper_doc()
    del doc["sensors"]
    cfg = load_doc(doc)
    assert cfg.sensors.tension_points == SCHEMA["sensors"]["tension_points"].default
    assert cfg.sensors.rate == SCHEMA["sensors"]["rate"].default


# --------------------------------------------------------------------------- unknown names
@pytest.mark.parametrize("bad, good", [("chian", "chain"), ("sensor", "sensors"),
                                       ("nmae", "name"), ("frictoin", "friction")])
def test_unknown_section_suggests_close_name(bad: str, good: str) -> None:
    doc = paper_doc()
    doc[bad] = doc.pop(good)
    msg = error_of(doc)
    assert f"unknown section '{bad}'" in msg
    assert f"did you mean '{good}'?" in msg


def test_unknown_section_without_close_name() -> None:
    doc = paper_doc()
    doc["zzzzzz"] = {"a": 1}
    msg = error_of(doc)
    assert "unknown section 'zzzzzz'" in msg
    assert "did you mean" not in msg
    assert "expected one of: name, chain" in msg


@pytest.mark.parametrize("section, bad, good", [
    ("chain", "pitchh", "pitch"),
    ("chain", "mass_per_meter", "mass_per_metre"),
    ("conveyor", "centre_distanc", "centre_distance"),
    ("drive", "sped", "speed"),
    ("sprocket", "pocket", "pockets"),
    ("sensors", "tension_point", "tension_points"),
])
def test_unknown_key_suggests_close_name(section: str, bad: str, good: str) -> None:
    doc = paper_doc()
    value = doc[section].pop(good)
    doc[section][bad] = value
    msg = error_of(doc)
    assert f"unknown key {section}.{bad} = {value!r}" in msg
    assert f"did you mean '{good}'?" in msg


def test_pitchh_message() -> None:
    doc = paper_doc()
    doc["chain"]["pitchh"] = doc["chain"].pop("pitch")
    with pytest.raises(ConfigError,
                       match=r"unknown key chain\.pitchh = 0\.152 .*did you mean 'pitch'\?"):
        load_doc(doc)


def test_unknown_key_without_close_name() -> None:
    msg = error_of(with_value("chain", "zzzzzz", 1))
    assert "unknown key chain.zzzzzz = 1" in msg
    assert "did you mean" not in msg
    assert "expected one of: pitch, wire_diameter" in msg


def test_unknown_sprocket_end_suggests_head() -> None:
    doc = paper_doc()
    doc["sprocket"]["haed"] = {"inertia": 30.0}
    msg = error_of(doc)
    assert "sprocket.haed" in msg
    assert "did you mean 'head'?" in msg


def test_unknown_key_in_sprocket_end() -> None:
    doc = paper_doc()
    doc["sprocket"]["tail"] = {"pokets": 8}
    msg = error_of(doc)
    assert "unknown key sprocket.tail.pokets = 8" in msg
    assert "did you mean 'pockets'?" in msg


# --------------------------------------------------------------------------- wrong types
@pytest.mark.parametrize("section, key, value, pattern", [
    ("chain", "pitch", "0.152", r"chain\.pitch = '0\.152': expected a number, got a string"),
    ("chain", "pitch", True, r"chain\.pitch = True: expected a number, got a boolean"),
    ("drive", "speed", [2.56], r"drive\.speed = \[2\.56\]: expected a number, got a list"),
    ("drive", "speed", {"v": 1.0}, r"drive\.speed = \{'v': 1\.0\}: expected a number, got a table"),
    ("sprocket", "pockets", 7.0, r"sprocket\.pockets = 7\.0: expected an integer, got a number"),
    ("sprocket", "pockets", 7.5, r"sprocket\.pockets = 7\.5: expected an integer, got a number"),
    ("chain", "strands", 2.0, r"chain\.strands = 2\.0: expected an integer, got a number"),
    ("drive", "head", "yes", r"drive\.head = 'yes': expected true or false, got a string"),
    ("drive", "mode", "bogus", r"drive\.mode = 'bogus': expected one of 'droop', 'torque'"),
])
def test_wrong_type(section: str, key: str, value: Any, pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern):
        load_doc(with_value(section, key, value))


def test_section_that_is_not_a_table() -> None:
    doc = paper_doc()
    doc["chain"] = 5
    with pytest.raises(ConfigError, match=r"\[chain\] = 5: expected a table, got an integer"):
        load_doc(doc)
    doc = paper_doc()
    doc["sprocket"] = 5
    with pytest.raises(ConfigError, match=r"\[sprocket\] = 5: expected a table"):
        load_doc(doc)
    doc = paper_doc()
    doc["sprocket"]["head"] = 5
    with pytest.raises(ConfigError, match=r"\[sprocket\.head\] = 5: expected a table"):
        load_doc(doc)


@pytest.mark.parametrize("name", [5, "", True])
def test_bad_name(name: Any) -> None:
    doc = paper_doc()
    doc["name"] = name
    with pytest.raises(ConfigError, match=rf"name = {re.escape(repr(name))}: expected a non-empty"):
        load_doc(doc)


def test_name_defaults() -> None:
    doc = paper_doc()
    del doc["name"]
    assert load_doc(doc).name == "unnamed"


# --------------------------------------------------------------------------- ranges
@pytest.mark.parametrize("value", [0, 0.0, -1, -0.5])
@pytest.mark.parametrize("section, key", [
    ("chain", "mass_per_metre"), ("chain", "axial_stiffness"), ("chain", "pitch"),
    ("drive", "speed"), ("sprocket", "inertia"), ("conveyor", "pretension"),
])
def test_non_positive_is_rejected(section: str, key: str, value: float) -> None:
    pattern = rf"{section}\.{key} = {re.escape(repr(value))}: expected a number > 0"
    with pytest.raises(ConfigError, match=pattern):
        load_doc(with_value(section, key, value))


@pytest.mark.parametrize("value", [math.inf, -math.inf, math.nan])
def test_non_finite_is_rejected(value: float) -> None:
    with pytest.raises(ConfigError, match=r"chain\.axial_stiffness = .*expected a finite number"):
        load_doc(with_value("chain", "axial_stiffness", value))


def test_non_finite_from_toml_text() -> None:
    text = preset_text("paper").replace("speed = 2.56 ", "speed = nan ")
    with pytest.raises(ConfigError, match=r"drive\.speed = nan: expected a finite number"):
        config_from_toml(text)


def test_integer_too_large_for_a_float_is_an_error_not_a_crash() -> None:
    # tomllib reads integers of any size; float() of one overflows
    big = "1" + "0" * 400
    text = preset_text("paper").replace("mass_per_metre = 48.0", f"mass_per_metre = {big}")
    with pytest.raises(ConfigError, match=r"chain\.mass_per_metre = 1000+: expected a finite"):
        config_from_toml(text)
    text = preset_text("paper").replace("profile = []", f"profile = [[0, -{big}]]")
    with pytest.raises(ConfigError, match=r"load\.profile\[0\]"):
        config_from_toml(text)


@pytest.mark.parametrize("value", [0.0, 1.0, 1.5, -0.1])
def test_rated_slip_is_a_fraction(value: float) -> None:
    with pytest.raises(ConfigError, match=r"drive\.rated_slip = "):
        load_doc(with_value("drive", "rated_slip", value))


def test_zero_is_allowed_where_ge_zero() -> None:
    doc = paper_doc()
    doc["conveyor"]["scraper_mass"] = 0.0
    doc["load"]["coal_per_metre"] = 0
    doc["drive"]["ramp_time"] = 0.0
    cfg = load_doc(doc)
    assert cfg.conveyor.scraper_mass == 0.0
    assert cfg.load.coal_per_metre == 0.0
    assert isinstance(cfg.load.coal_per_metre, float)  # integers are read as floats


# --------------------------------------------------------------------------- centre distance
@pytest.mark.parametrize("pitches", [0.1, 1, 2, 3, 3.5, 3.6, 3.99])
def test_centre_distance_shorter_than_a_few_pitches(pitches: float) -> None:
    cd = pitches * PAPER_PITCH
    with pytest.raises(ConfigError) as info:
        load_doc(with_value("conveyor", "centre_distance", cd))
    msg = str(info.value)
    assert f"conveyor.centre_distance = {cd!r}" in msg
    assert f"at least {MIN_LINKS_PER_STRAND} pitches" in msg
    assert f"{MIN_LINKS_PER_STRAND * PAPER_PITCH:g} m" in msg


@pytest.mark.parametrize("cd, ns", [(MIN_LINKS_PER_STRAND * PAPER_PITCH, MIN_LINKS_PER_STRAND),
                                    (0.608, 4), (4.4 * PAPER_PITCH, 4), (5 * PAPER_PITCH, 5)])
def test_centre_distance_of_a_few_pitches_is_accepted(cd: float, ns: int) -> None:
    cfg = load_doc(with_value("conveyor", "centre_distance", cd))
    assert cfg.links_per_strand == ns
    assert cfg.n_elements == 2 * ns + 2


def test_min_centre_distance_follows_pitch() -> None:
    doc = paper_doc()
    doc["allow_implausible"] = ["chain.pitch"]  # a 2 m pitch is no conveyor chain
    doc["chain"]["pitch"] = 2.0
    doc["conveyor"]["centre_distance"] = 7.0  # 3.5 pitches of 2 m
    msg = error_of(doc)
    assert "conveyor.centre_distance = 7.0" in msg and "(8 m for pitch 2 m)" in msg


def test_wire_diameter_must_be_less_than_pitch() -> None:
    with pytest.raises(ConfigError, match=r"chain\.wire_diameter = 0\.152: expected less than"):
        load_doc(with_value("chain", "wire_diameter", 0.152))


def test_at_least_one_driven_sprocket() -> None:
    doc = paper_doc()
    doc["drive"]["head"] = False
    assert load_doc(doc).drive.tail is True
    doc["drive"]["tail"] = False
    with pytest.raises(ConfigError, match=r"drive\.head = false and drive\.tail = false"):
        load_doc(doc)


def test_replace_validates_again() -> None:
    cfg = load_preset("paper")
    with pytest.raises(ConfigError, match=r"conveyor\.pretension = -1\.0"):
        cfg.replace(conveyor=dataclasses.replace(cfg.conveyor, pretension=-1.0))
    cfg2 = cfg.replace(conveyor=dataclasses.replace(cfg.conveyor, pretension=8e4))
    assert cfg2.conveyor.pretension == 8e4 and cfg2.chain == cfg.chain


# --------------------------------------------------------------------------- malformed TOML
def _break_line(text: str, startswith: str, replacement: str) -> tuple[str, int]:
    lines = text.splitlines()
    (idx,) = [j for j, line in enumerate(lines) if line.startswith(startswith)]
    lines[idx] = replacement
    return "\n".join(lines) + "\n", idx + 1


@pytest.mark.parametrize("startswith, replacement", [
    ("pitch =", "pitch = 0.152 0.1"),
    ("speed =", "speed = "),
    ("[drive]", "[drive"),
    ("tension_points =", "tension_points = [1, 2,, 3]"),
    ("inertia =", "inertia = 20.0\ninertia = 30.0"),  # duplicate key, on the next line
])
def test_malformed_toml_names_the_line(startswith: str, replacement: str) -> None:
    text, line = _break_line(preset_text("paper"), startswith, replacement)
    if replacement.count("\n"):
        line += replacement.count("\n")
    assert line > 5  # not a line number that could match by accident
    with pytest.raises(ConfigError, match=rf"malformed TOML: .*\bline {line}\b") as info:
        config_from_toml(text, source="belt.toml")
    assert str(info.value).startswith("belt.toml: ")
    assert "\n" not in str(info.value)


def test_malformed_file_names_path_and_line(tmp_path) -> None:
    path = tmp_path / "belt.toml"
    path.write_text('name = "x"\n\n[chain]\npitch = = 1\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=r"malformed TOML.*line 4\b") as info:
        load_config(path)
    assert str(path) in str(info.value)


def test_invalid_file_names_path(tmp_path) -> None:
    path = tmp_path / "belt.toml"
    path.write_text(tomli_w.dumps(with_value("chain", "pitch", -1.0)), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"chain\.pitch = -1\.0") as info:
        load_config(path)
    assert str(info.value).startswith(f"{path}: ")


def test_valid_file_loads(tmp_path) -> None:
    path = tmp_path / "belt.toml"
    path.write_text(preset_text("face-300"), encoding="utf-8")
    assert load_config(path) == load_preset("face-300")
    assert load_config(str(path)) == load_preset("face-300")


def test_missing_file(tmp_path) -> None:
    path = tmp_path / "nope.toml"
    with pytest.raises(ConfigError, match=r"config file not found: .*nope\.toml"):
        load_config(path)


def test_unreadable_files(tmp_path) -> None:
    with pytest.raises(ConfigError, match="cannot read config file"):
        load_config(tmp_path)  # a directory
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(ConfigError, match="cannot read config file .*latin1"):
        load_config(path)


def test_top_level_must_be_a_table() -> None:
    with pytest.raises(ConfigError, match="expected a table, got a list"):
        config_from_dict([])  # type: ignore[arg-type]


# --------------------------------------------------------------------------- sprockets
def test_sprocket_common_keys_apply_to_both_ends() -> None:
    cfg = load_preset("paper")
    assert cfg.sprocket_head == cfg.sprocket_tail == SprocketSpec(pockets=7, inertia=20.0)


def test_sprocket_head_override() -> None:
    doc = paper_doc()
    doc["sprocket"]["head"] = {"inertia": 30.0}
    cfg = load_doc(doc)
    assert cfg.sprocket_head == SprocketSpec(pockets=7, inertia=30.0)
    assert cfg.sprocket_tail == SprocketSpec(pockets=7, inertia=20.0)


def test_sprocket_tail_override() -> None:
    doc = paper_doc()
    doc["sprocket"]["tail"] = {"pockets": 8}
    cfg = load_doc(doc)
    assert cfg.sprocket_head == SprocketSpec(pockets=7, inertia=20.0)
    assert cfg.sprocket_tail == SprocketSpec(pockets=8, inertia=20.0)


def test_sprocket_ends_without_common_keys() -> None:
    doc = paper_doc()
    doc["sprocket"] = {"head": {"pockets": 6, "inertia": 25.0},
                       "tail": {"pockets": 8, "inertia": 15.0}}
    cfg = load_doc(doc)
    assert cfg.sprocket_head == SprocketSpec(pockets=6, inertia=25.0)
    assert cfg.sprocket_tail == SprocketSpec(pockets=8, inertia=15.0)


def test_sprocket_end_missing_a_key() -> None:
    doc = paper_doc()
    doc["sprocket"] = {"head": {"pockets": 6, "inertia": 25.0}, "tail": {"pockets": 8}}
    with pytest.raises(ConfigError, match=r"sprocket\.tail\.inertia is missing"):
        load_doc(doc)


def test_sprocket_override_from_toml_text() -> None:
    text = (preset_text("paper")
            + "\n[sprocket.head]\ninertia = 35.0\n\n[sprocket.tail]\npockets = 9\n")
    cfg = config_from_toml(text)
    assert cfg.sprocket_head == SprocketSpec(pockets=7, inertia=35.0)
    assert cfg.sprocket_tail == SprocketSpec(pockets=9, inertia=20.0)


def test_missing_sprocket_section() -> None:
    doc = paper_doc()
    del doc["sprocket"]
    with pytest.raises(ConfigError, match=r"section \[sprocket\] is missing.*pockets, inertia"):
        load_doc(doc)


# --------------------------------------------------------------------------- load profile
def test_profile_parsed() -> None:
    doc = with_value("load", "profile", [[0, 0], [5.0, 960]])
    cfg = load_doc(doc)
    assert cfg.load.profile == ((0.0, 0.0), (5.0, 960.0))
    assert all(isinstance(x, float) for pair in cfg.load.profile for x in pair)


def test_empty_profile_is_uniform() -> None:
    assert load_doc(with_value("load", "profile", [])).load.profile == ()
    assert load_preset("paper").load.profile == ()


@pytest.mark.parametrize("profile, pattern", [
    ([[0.0, 1.0], [0.0, 2.0]], r"load\.profile\[1\] = \[0\.0, 2\.0\]: distances must increase"),
    ([[0.0, 1.0], [5.0, 1.0], [3.0, 1.0]], r"load\.profile\[2\] = \[3\.0, 1\.0\]: distances must"),
    ([[0.0, -1.0]], r"load\.profile\[0\] = \[0\.0, -1\.0\]: expected distance >= 0 and load >= 0"),
    ([[1.0, 1.0], [2.0, -5.0]], r"load\.profile\[1\] = \[2\.0, -5\.0\]: expected .*load >= 0"),
    ([[-1.0, 1.0]], r"load\.profile\[0\] = \[-1\.0, 1\.0\]: expected distance >= 0"),
    ([[0.0, math.inf]], r"load\.profile\[0\] = \[0\.0, inf\]"),
    ("flat", r"load\.profile = 'flat': expected a list of \[distance, kg_per_m\] pairs"),
    (480.0, r"load\.profile = 480\.0: expected a list"),
    ([0.0, 480.0], r"load\.profile\[0\] = 0\.0: expected a pair"),
    ([[0.0, 1.0, 2.0]], r"load\.profile\[0\] = \[0\.0, 1\.0, 2\.0\]: expected a pair"),
    ([[0.0]], r"load\.profile\[0\] = \[0\.0\]: expected a pair"),
    ([["0", 1.0]], r"load\.profile\[0\] = \['0', 1\.0\]: expected a pair .* of numbers"),
    ([[True, 1.0]], r"load\.profile\[0\] = \[True, 1\.0\]: expected a pair"),
])
def test_bad_profile(profile: Any, pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern):
        load_doc(with_value("load", "profile", profile))


# --------------------------------------------------------------------------- sensors
def test_tension_points_list_inside_the_loop() -> None:
    cfg = load_doc(with_value("sensors", "tension_points", [0, 10, PAPER_N - 1]))
    assert cfg.sensors.tension_points == (0, 10, PAPER_N - 1)


def test_tension_points_outside_the_loop() -> None:
    doc = with_value("sensors", "tension_points", [0, 10, PAPER_N])
    with pytest.raises(ConfigError, match=rf"sensors\.tension_points = \[0, 10, {PAPER_N}\]: "
                                          rf"contact point {PAPER_N} is outside the loop "
                                          rf"\(0\.\.{PAPER_N - 1}\)"):
        load_doc(doc)


def test_allowed_sensor_positions() -> None:
    assert load_preset("paper").sensors.allowed == ()
    cfg = load_doc(with_value("sensors", "allowed", [40, 0, 10]))
    assert cfg.sensors.allowed == (0, 10, 40)
    assert load_doc(with_value("sensors", "allowed", 2)).sensors.allowed == 2.0
    assert config_from_toml(config_to_toml(cfg)) == cfg
    with pytest.raises(ConfigError, match=rf"sensors\.allowed = \[0, {PAPER_N}\]: contact "
                       rf"point {PAPER_N} is outside the loop"):
        load_doc(with_value("sensors", "allowed", [0, PAPER_N]))
    with pytest.raises(ConfigError, match=r"sensors\.allowed = -1: expected a spacing"):
        load_doc(with_value("sensors", "allowed", -1))


def test_tension_points_count() -> None:
    cfg = load_doc(with_value("sensors", "tension_points", PAPER_N))
    assert cfg.sensors.tension_points == PAPER_N
    with pytest.raises(ConfigError, match=rf"sensors\.tension_points = {PAPER_N + 1}: expected "
                                          rf"at most .* {PAPER_N}"):
        load_doc(with_value("sensors", "tension_points", PAPER_N + 1))


@pytest.mark.parametrize("points, pattern", [
    ([3, 3], r"contact points must not repeat"),
    ([], r"expected an integer >= 1 or a non-empty list"),
    ([1, -1], r"expected an integer >= 1 or a non-empty list"),
    ([1, 2.0], r"expected an integer >= 1 or a non-empty list"),
    ([True], r"expected an integer >= 1 or a non-empty list"),
    (0, r"expected an integer >= 1"),
    (False, r"expected an integer or a list of integers"),
])
def test_bad_tension_points(points: Any, pattern: str) -> None:
    with pytest.raises(ConfigError, match=rf"sensors\.tension_points = {re.escape(repr(points))}: "
                                          + pattern):
        load_doc(with_value("sensors", "tension_points", points))


# --------------------------------------------------------------------------- round trip
def _varied_config() -> ConveyorConfig:
    doc = paper_doc()
    doc["sprocket"]["head"] = {"inertia": 33.0}
    doc["sprocket"]["tail"] = {"pockets": 8}
    doc["load"]["profile"] = [[0.0, 100.0], [5.5, 900.0]]
    doc["sensors"]["tension_points"] = [0, 7, 70]
    doc["drive"]["mode"] = "torque"
    doc["drive"]["tail"] = False
    doc["chain"]["strands"] = 1
    return load_doc(doc)


@pytest.mark.parametrize("name", PRESETS)
def test_round_trip_presets(name: str) -> None:
    cfg = load_preset(name)
    back = config_from_toml(config_to_toml(cfg))
    assert config_to_dict(back) == config_to_dict(cfg)
    assert back == cfg


def test_round_trip_varied() -> None:
    cfg = _varied_config()
    assert cfg.sprocket_head != cfg.sprocket_tail  # the round trip has something to keep
    back = config_from_toml(config_to_toml(cfg))
    assert config_to_dict(back) == config_to_dict(cfg)
    assert back == cfg
    assert back.load.profile == ((0.0, 100.0), (5.5, 900.0))
    assert back.sensors.tension_points == (0, 7, 70)


def test_config_to_dict_is_toml_ready_and_validates() -> None:
    cfg = _varied_config()
    d = config_to_dict(cfg)
    assert config_from_dict(copy.deepcopy(d)) == cfg
    assert tomllib.loads(tomli_w.dumps(d)) == d


@pytest.mark.parametrize("name", PRESETS)
def test_config_to_dict_has_every_key(name: str) -> None:
    d = config_to_dict(load_preset(name))
    assert set(d) == {"name", *SCHEMA}
    for section, keys in SCHEMA.items():
        tables = [d[section]["head"], d[section]["tail"]] if section == "sprocket" else [d[section]]
        for table in tables:
            assert set(table) == set(keys), section


PRESET_KEYS = [
    pytest.param(name, section, key, id=f"{name}-{section}.{key}")
    for name in PRESETS for section, keys in SCHEMA.items() for key in keys
]


@pytest.mark.parametrize("name, section, key", PRESET_KEYS)
def test_preset_text_has_every_key(name: str, section: str, key: str) -> None:
    # `config show --preset` prints the text as shipped: it must be the full TOML
    doc = tomllib.loads(preset_text(name))
    assert doc["name"] == name
    assert key in doc[section]


@pytest.mark.parametrize("name", PRESETS)
def test_preset_text_has_no_unknown_keys(name: str) -> None:
    doc = tomllib.loads(preset_text(name))
    assert set(doc) <= {"name", *SCHEMA}
    for section, table in doc.items():
        if section != "name":
            assert set(table) <= set(SCHEMA[section]), section
