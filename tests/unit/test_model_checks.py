"""Can the configured conveyor run? ``chaintension.model.checks`` and ``config check``.

Errors (no override): stalled drives, a steady tension at the breaking force, non-finite
arithmetic. Warnings: slack, overloaded drives, a low safety factor, a chain too fast.
Then every configuration of issue 16 that ``config check`` used to call valid (or crash
on): one line and exit 2, or a valid conveyor with a finite steady state.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w

from chaintension.cli import main
from chaintension.config import config_from_toml, preset_text
from chaintension.errors import ConfigError
from chaintension.model import build_model, conveyor_warnings


def doc_with(edits: dict[tuple[str, str], Any], allow: tuple[str, ...] = ()) -> dict[str, Any]:
    doc = tomllib.loads(preset_text("paper"))
    for (section, key), value in edits.items():
        doc[section][key] = value
    if allow:
        doc["allow_implausible"] = list(allow)
    return doc


def model_of(edits: dict[tuple[str, str], Any], allow: tuple[str, ...] = ()):
    return build_model(config_from_toml(tomli_w.dumps(doc_with(edits, allow))))


# --------------------------------------------------------------------------- errors
def test_stalled_drives_are_an_error_naming_the_torque_needed() -> None:
    with pytest.raises(ConfigError, match=r"drive\.rated_torque = 100: the droop drives stall "
                                          r"\(steady slip 1\.4 >= 1.*needs about 699\d N m"):
        model_of({("drive", "rated_torque"): 100.0})


def test_stall_needs_more_than_the_rated_torque() -> None:
    # the closed-form stall point: slip = rated_slip * needed / rated -> 1
    model = model_of({})
    need = float(model.table.resistance.sum()) * float(model.table.radii.mean())  # both shafts
    rated_at_stall = need * model.config.drive.rated_slip  # per shaft (2 shafts, 2 strands)
    model_of({("drive", "rated_torque"): rated_at_stall * 1.05})
    with pytest.raises(ConfigError, match="stall"):
        model_of({("drive", "rated_torque"): rated_at_stall * 0.95})


def test_breaking_in_running_is_an_error() -> None:
    with pytest.raises(ConfigError, match=r"chain\.breaking_force = 55000: the steady-state "
                                          r"peak tension 5\.9\d*e\+04 N per strand reaches it"):
        model_of({("chain", "breaking_force"): 5.5e4, ("conveyor", "pretension"): 5.0e4})


@pytest.mark.parametrize("section, key, value, what", [
    ("drive", "speed", 5e-324, "droop gain"),
    ("drive", "speed", 1e-308, "droop gain"),
    ("friction", "chain_trough", 1e308, "element resistance"),
    ("friction", "coal_trough", 1e308, "element resistance"),
    ("chain", "axial_stiffness", 5e-324, "steady-state tension"),
    ("chain", "mass_per_metre", 1e308, "steady chain speed"),
])
def test_non_finite_arithmetic_is_an_error(section: str, key: str, value: float,
                                           what: str) -> None:
    with pytest.raises(ConfigError, match=f"non-finite {what}"):
        model_of({(section, key): value}, allow=(f"{section}.{key}",))


# --------------------------------------------------------------------------- warnings
def test_presets_have_no_warnings() -> None:
    for name in ("paper", "face-300"):
        cfg = config_from_toml(preset_text(name))
        assert conveyor_warnings(build_model(cfg)) == []


@pytest.mark.parametrize("edits, allow, fragment", [
    ({("conveyor", "pretension"): 2.0e3}, (), "slack links"),
    ({("drive", "rated_torque"): 2000.0}, (), "the drives are overloaded: steady slip 0.07"),
    ({("conveyor", "pretension"): 2.0e6}, (), "safety factor 1.44 on the breaking force"),
    ({("drive", "speed"): 1e6}, ("drive.speed",), "chain speed 3.34e+05 m/s is above 4 m/s"),
    ({("drive", "speed"): 20.0}, (), "chain speed 6.68 m/s is above 4 m/s"),
])
def test_warnings(edits: dict, allow: tuple[str, ...], fragment: str) -> None:
    lines = conveyor_warnings(model_of(edits, allow))
    assert any(fragment in line for line in lines), lines
    assert all("\n" not in line and "np." not in line for line in lines)


# --------------------------------------------------------------------------- config check
#: The issue's configurations: (edits, allowed keys, what the one-line error says, or None
#: for a valid conveyor that ``config check`` prints with a finite steady state).
ISSUE_CASES = {
    "pitch 1e-308": ({("chain", "pitch"): 1e-308}, (), "chain.pitch = 1e-308: implausible"),
    "centre_distance 1e308": ({("conveyor", "centre_distance"): 1e308}, (), "implausible"),
    "speed 5e-324": ({("drive", "speed"): 5e-324}, (), "drive.speed = 5e-324: implausible"),
    "speed 5e-324 allowed": ({("drive", "speed"): 5e-324}, ("drive.speed",), "non-finite"),
    "speed 1e-308 allowed": ({("drive", "speed"): 1e-308}, ("drive.speed",), "non-finite"),
    "chain_trough 1e308": ({("friction", "chain_trough"): 1e308}, (), "implausible"),
    "coal_trough 1e308 allowed": ({("friction", "coal_trough"): 1e308},
                                  ("friction.coal_trough",), "non-finite"),
    "regularisation 1e-308": ({("friction", "regularisation_speed"): 1e-308}, (),
                              "implausible"),
    "EA 5e-324": ({("chain", "axial_stiffness"): 5e-324}, (), "implausible"),
    "EA 5e-324 allowed": ({("chain", "axial_stiffness"): 5e-324},
                          ("chain.axial_stiffness",), "non-finite steady-state tension"),
    "EA 1e20": ({("chain", "axial_stiffness"): 1e20}, (), "implausible"),
    "damping_time 10": ({("chain", "damping_time"): 10.0}, (), "implausible"),
    "centre_distance 1e5": ({("conveyor", "centre_distance"): 1e5}, (), "looks like mm"),
    "centre_distance 1e5 allowed": ({("conveyor", "centre_distance"): 1e5},
                                    ("conveyor.centre_distance",), "stall"),
    "pretension above breaking": ({("conveyor", "pretension"): 5e6}, (), "break at rest"),
    "breaking_force 1": ({("chain", "breaking_force"): 1.0}, (), "1 looks like MN"),
    "stalling torque": ({("drive", "rated_torque"): 100.0}, (), "stall"),
    "1000 strands": ({("chain", "strands"): 1000}, (), "implausible"),
    "1000 strands allowed": ({("chain", "strands"): 1000}, ("chain.strands",), "stall"),
    "334 km/s": ({("drive", "speed"): 1e6}, (), "implausible"),
    "1.4e18 m loop": ({("conveyor", "centre_distance"): 7e17}, (), "implausible"),
    "rate 0.001 Hz": ({("sensors", "rate"): 0.001}, (), "sensors.rate = 0.001: implausible"),
    "rate 1e9 Hz": ({("sensors", "rate"): 1e9}, (), "implausible"),
    "centre distance in mm": ({("conveyor", "centre_distance"): 10944.0}, (),
                              "did you mean 10.944?"),
    "pitch 152": ({("chain", "pitch"): 152}, (), "152 looks like mm"),
    "regularisation 1e-308 allowed": ({("friction", "regularisation_speed"): 1e-308},
                                      ("friction.regularisation_speed",), None),
    "EA 1e20 allowed": ({("chain", "axial_stiffness"): 1e20}, ("chain.axial_stiffness",), None),
}


@pytest.mark.parametrize("name", list(ISSUE_CASES))
def test_config_check_on_the_issue_cases(name: str, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    edits, allow, fragment = ISSUE_CASES[name]
    path = tmp_path / "belt.toml"
    path.write_text(tomli_w.dumps(doc_with(edits, allow)), encoding="utf-8")
    rc = main(["config", "check", str(path)])
    out, err = capsys.readouterr()
    assert "Traceback" not in err and "Warning:" not in err  # no library warning leaks
    if fragment is None:
        assert rc == 0, err
        assert "valid" in out and "nan" not in out
        assert all(line.startswith("warning: ") for line in err.splitlines())
        model = build_model(config_from_toml(path.read_text()))
        assert np.all(np.isfinite(model.steady_state().tension))
    else:
        assert rc == 2, (out, err)
        assert err.startswith("chaintension: error: ") and err.count("\n") == 1, err
        assert fragment in err, err
        assert out == ""


def test_values_are_plain_numbers_in_check_output(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config", "check", "--preset", "paper"]) == 0
    out, _ = capsys.readouterr()
    assert "np." not in out and not math.isnan(float(out.split("chain speed ")[1].split()[0]))


@pytest.mark.parametrize("mode", ["droop", "torque"])
@pytest.mark.parametrize("ramp", [5e-324, 1e-308, 1e-12])
def test_a_subnormal_ramp_is_an_instant_start(mode: str, ramp: float) -> None:
    """``drive.ramp_time = 5e-324`` (within its plausible range) overflowed to an infinite
    ramp slope with a RuntimeWarning on stderr (the fuzz campaign): it is a ramp of 0."""
    from chaintension.model.drives import INSTANT_RAMP

    assert ramp < INSTANT_RAMP
    drive = model_of({("drive", "ramp_time"): ramp, ("drive", "mode"): mode}).drive
    instant = model_of({("drive", "ramp_time"): 0.0, ("drive", "mode"): mode}).drive
    assert drive.ramp_time == 0.0
    t = np.array([0.0, 1e-3, 1.0])
    np.testing.assert_array_equal(drive.sync_speed(t), instant.sync_speed(t))
    np.testing.assert_array_equal(drive.torque_accel, instant.torque_accel)
    assert np.isfinite(drive.torque_accel).all()
