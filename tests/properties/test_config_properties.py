"""Property-based tests over the conveyor configuration (hypothesis, bounded examples).

Any TOML document drawn from a strategy over :data:`chaintension.config.SCHEMA` (the
paper preset with any keys replaced by numbers of any magnitude, wrong types, odd
profiles, and any ``allow_implausible`` list) either loads to a conveyor whose model has a
finite steady state, or raises :class:`ConfigError` with one line; ``config check`` on it
never prints a traceback and exits 0 or 2.
"""

from __future__ import annotations

import math
import tomllib
from typing import Any

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from chaintension._constraints import (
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
from chaintension.cli import main
from chaintension.config import SCHEMA, config_from_toml, preset_text
from chaintension.errors import ConfigError
from chaintension.model import build_model

PLAUSIBLE_KEYS = [f"{s}.{k}" for s, keys in SCHEMA.items() for k, spec in keys.items()
                  if getattr(spec.constraint, "plausible", None) is not None] + ["load.profile"]

# numbers over the whole float range, dense near the plausible values and at the edges
magnitudes = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.builds(lambda m, e: m * 10.0 ** e, st.floats(-10, 10), st.integers(-320, 308)),
    st.sampled_from([0.0, -0.0, 5e-324, 1e-308, 1e308, 1.0, 1000.0, 1e-3]),
    st.integers(-10**6, 10**6),
    st.integers(min_value=10**300, max_value=10**400),
)
wrong_types = st.one_of(st.text(max_size=5), st.booleans(), st.lists(st.integers(), max_size=2),
                        st.dictionaries(st.text(max_size=2), st.integers(), max_size=1))


def _near(x: Any) -> st.SearchStrategy:
    """A plausible-looking value: ``x`` times 10**[-3, 3] (the slips a person makes)."""
    if isinstance(x, bool) or not isinstance(x, (int, float)) or x == 0:
        return st.floats(0, 10)
    if isinstance(x, int):
        return st.integers(max(0, x - 3), x * 10)
    return st.floats(-3, 3).map(lambda e: x * 10.0 ** e)


def _value(constraint: Any, preset: Any = None) -> st.SearchStrategy:
    if isinstance(constraint, _Real | _Int):
        near = _near(preset)
        return st.one_of(near, near, near, magnitudes, wrong_types)
    if isinstance(constraint, _Bool):
        return st.one_of(st.booleans(), wrong_types)
    if isinstance(constraint, _OneOf):
        return st.one_of(st.sampled_from(constraint.options), wrong_types)
    if isinstance(constraint, _Profile):
        pair = st.lists(magnitudes, min_size=1, max_size=3)
        return st.one_of(st.lists(pair, max_size=4), wrong_types)
    if isinstance(constraint, _Points):
        return st.one_of(st.integers(-3, 400), st.lists(st.integers(-3, 400), max_size=4),
                         wrong_types)
    if isinstance(constraint, _Allowed):
        return st.one_of(magnitudes, st.lists(st.integers(-3, 400), max_size=4), wrong_types)
    if isinstance(constraint, _Text):
        return st.one_of(st.text(max_size=8), wrong_types)
    if isinstance(constraint, _NodeMap):
        return st.one_of(st.dictionaries(st.one_of(tags, st.text(max_size=6)),
                                         st.one_of(node_ids, st.text(max_size=8)), max_size=3),
                         wrong_types)
    raise TypeError(constraint)


tags = st.one_of(st.sampled_from(["time", "speed_head", "speed_tail", "torque_head",
                                  "torque_tail", "end_of_run"]),
                 st.integers(0, 400).map(lambda p: f"tension_{p}"))
node_ids = st.one_of(
    st.builds(lambda ns, i: f"ns={ns};i={i}", st.integers(0, 9), st.integers(0, 10**6)),
    st.builds(lambda ns, name: f"ns={ns};s={name}", st.integers(0, 9),
              st.text(min_size=1, max_size=12)),
    st.builds(lambda name: f"nsu=urn:plant:afc;s={name}", st.text(min_size=1, max_size=12)),
)


KEYS = [(s, k, spec.constraint) for s, keys in SCHEMA.items() for k, spec in keys.items()]


@st.composite
def documents(draw) -> dict[str, Any]:
    doc = tomllib.loads(preset_text("paper"))
    for section, key, constraint in KEYS:
        if draw(st.integers(0, 9)) == 0:  # about two keys per document
            if draw(st.integers(0, 5)) == 0 and key in doc[section]:
                del doc[section][key]
            else:
                doc[section][key] = draw(_value(constraint, doc[section].get(key)))
    if draw(st.booleans()):
        doc["allow_implausible"] = draw(st.lists(st.sampled_from(PLAUSIBLE_KEYS), max_size=4,
                                                 unique=True))
    return doc


def _toml(doc: dict[str, Any]) -> str | None:
    try:
        return tomli_w.dumps(doc)
    except (TypeError, ValueError):  # a value TOML cannot hold (nan keys etc.)
        return None


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(documents())
def test_any_document_loads_to_a_finite_conveyor_or_one_line(doc: dict[str, Any]) -> None:
    text = _toml(doc)
    if text is None:
        return
    try:
        model = build_model(config_from_toml(text))
    except ConfigError as exc:
        msg = str(exc)
        assert msg and "\n" not in msg, msg
        assert "np.float64" not in msg and "np.int64" not in msg, msg
        event("rejected: " + ("implausible" if "implausible for" in msg else "other"))
        return
    event("loaded")
    ss = model.steady_state()
    assert np.all(np.isfinite(ss.tension)) and math.isfinite(ss.chain_speed)
    assert np.all(np.isfinite(ss.torque))


@settings(max_examples=40, deadline=None, suppress_health_check=[
    HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(doc=documents())
def test_config_check_never_tracebacks(doc: dict[str, Any], tmp_path_factory,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    text = _toml(doc)
    if text is None:
        return
    path = tmp_path_factory.mktemp("cfg") / "belt.toml"
    path.write_text(text, encoding="utf-8")
    rc = main(["config", "check", str(path)])
    out, err = capsys.readouterr()
    assert rc in (0, 2), (rc, err)
    assert "Traceback" not in err and "Warning" not in err, err
    if rc == 2:
        assert err.startswith("chaintension: error: ") and err.count("\n") == 1, err
    else:
        assert "nan" not in out and "inf" not in out, out
        assert all(line.startswith("warning: ") for line in err.splitlines()), err


@settings(max_examples=60, deadline=None)
@given(nodes=st.dictionaries(tags, node_ids, max_size=5))
def test_a_valid_node_map_round_trips(nodes) -> None:
    """Any map of known tags to distinct node ids loads, and TOML writes it back the same."""
    from chaintension.config import config_to_toml

    if len(set(nodes.values())) != len(nodes):
        return  # two tags on one node: refused (the error-path test below)
    doc = tomllib.loads(preset_text("paper"))
    doc["monitor"]["opcua_nodes"] = nodes
    cfg = config_from_toml(tomli_w.dumps(doc))
    assert dict(cfg.monitor.opcua_nodes) == nodes
    assert config_from_toml(config_to_toml(cfg)) == cfg


@settings(max_examples=60, deadline=None)
@given(tag=st.text(st.characters(blacklist_categories=("Cs", "Cc")), max_size=12),
       node=st.text(st.characters(blacklist_categories=("Cs", "Cc")), max_size=16))
def test_any_node_map_entry_loads_or_is_one_line(tag, node) -> None:
    doc = tomllib.loads(preset_text("paper"))
    doc["monitor"]["opcua_nodes"] = {tag: node}
    try:
        config_from_toml(tomli_w.dumps(doc))
    except ConfigError as exc:
        msg = str(exc)
        assert "\n" not in msg and "monitor.opcua_nodes" in msg
