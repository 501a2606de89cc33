"""The command line's behaviour on good and bad conveyor input (``chaintension.cli.main``).

Bad input: exit code 2 and one line on stderr, ``chaintension: error: ...``, naming the
key, the value and what was expected; never a traceback.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import tomli_w

from chaintension.cli import main
from chaintension.config import (
    SCHEMA,
    config_from_toml,
    config_to_toml,
    load_config,
    load_preset,
    preset_text,
)


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_line_error(rc: int, out: str, err: str, *fragments: str) -> None:
    assert rc == 2, (rc, out, err)
    assert "Traceback" not in err
    assert err.startswith("chaintension: error: "), err
    assert err.endswith("\n") and err.count("\n") == 1, err
    for fragment in fragments:
        assert fragment in err, (fragment, err)
    assert out == ""


def write(tmp_path: Path, text: str, name: str = "belt.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def paper_doc() -> dict[str, Any]:
    return tomllib.loads(preset_text("paper"))


def edited(fn: Callable[[dict[str, Any]], None]) -> str:
    doc = paper_doc()
    fn(doc)
    return tomli_w.dumps(doc)


def _set(section: str, key: str, value: Any) -> Callable[[dict[str, Any]], None]:
    def fn(doc: dict[str, Any]) -> None:
        doc[section][key] = value
    return fn


def _rename(section: str, old: str, new: str) -> Callable[[dict[str, Any]], None]:
    def fn(doc: dict[str, Any]) -> None:
        doc[section][new] = doc[section].pop(old)
    return fn


def _rename_section(old: str, new: str) -> Callable[[dict[str, Any]], None]:
    def fn(doc: dict[str, Any]) -> None:
        doc[new] = doc.pop(old)
    return fn


def _delete(section: str, key: str) -> Callable[[dict[str, Any]], None]:
    def fn(doc: dict[str, Any]) -> None:
        del doc[section][key]
    return fn


BAD_FILES = [
    pytest.param(_rename("chain", "pitch", "pitchh"),
                 ["chain.pitchh = 0.152", "did you mean 'pitch'?"], id="unknown-key"),
    pytest.param(_rename_section("chain", "chian"),
                 ["unknown section 'chian'", "did you mean 'chain'?"], id="unknown-section"),
    pytest.param(_set("chain", "pitch", "0.152"),
                 ["chain.pitch = '0.152'", "expected a number, got a string"], id="string"),
    pytest.param(_set("chain", "mass_per_metre", True),
                 ["chain.mass_per_metre = True", "expected a number, got a boolean"], id="bool"),
    pytest.param(_set("sprocket", "pockets", 7.5),
                 ["sprocket.pockets = 7.5", "expected an integer"], id="float-pockets"),
    pytest.param(_set("chain", "mass_per_metre", 0.0),
                 ["chain.mass_per_metre = 0.0", "expected a number > 0"], id="zero-mass"),
    pytest.param(_set("chain", "axial_stiffness", -1.97e8),
                 ["chain.axial_stiffness = -197000000.0", "expected a number > 0"],
                 id="negative-stiffness"),
    pytest.param(_set("chain", "pitch", 0),
                 ["chain.pitch = 0", "expected a number > 0"], id="zero-pitch"),
    pytest.param(_set("drive", "speed", -2.56),
                 ["drive.speed = -2.56", "expected a number > 0"], id="negative-speed"),
    pytest.param(_set("conveyor", "centre_distance", 0.3),
                 ["conveyor.centre_distance = 0.3", "expected at least 4 pitches"],
                 id="short-centre-distance"),
    pytest.param(_set("drive", "mode", "bogus"),
                 ["drive.mode = 'bogus'", "expected one of 'droop', 'torque'"], id="one-of"),
    pytest.param(_delete("chain", "pitch"),
                 ["chain.pitch is missing", "expected a number > 0"], id="missing-key"),
    pytest.param(_set("load", "profile", [[0.0, 1.0], [0.0, 2.0]]),
                 ["load.profile[1] = [0.0, 2.0]", "distances must increase"], id="profile"),
    pytest.param(_set("sensors", "tension_points", [0, 200]),
                 ["sensors.tension_points = [0, 200]", "contact point 200 is outside the loop"],
                 id="tension-points"),
    pytest.param(_set("sprocket", "head", {"pockets": 2}),
                 ["sprocket.head.pockets = 2", "expected an integer >= 3"], id="head-override"),
]


@pytest.mark.parametrize("action", ["check", "show"])
@pytest.mark.parametrize("edit, fragments", BAD_FILES)
def test_bad_file_is_one_line_exit_2(tmp_path, capsys, edit, fragments, action) -> None:
    path = write(tmp_path, edited(edit))
    rc, out, err = run(capsys, "config", action, path)
    assert_one_line_error(rc, out, err, str(path), *fragments)


@pytest.mark.parametrize("argv", [
    ["modes", "{path}", "--count", "3"],
    ["simulate", "{path}", "--duration", "0.01", "--out", "{out}", "--quiet"],
])
def test_bad_file_in_other_commands(tmp_path, capsys, argv) -> None:
    path = write(tmp_path, edited(_set("chain", "pitch", -0.152)))
    out_file = tmp_path / "res.nc"
    argv = [a.format(path=path, out=out_file) for a in argv]
    rc, out, err = run(capsys, *argv)
    assert_one_line_error(rc, out, err, "chain.pitch = -0.152", "expected a number > 0")
    assert not out_file.exists()


def test_malformed_toml_names_line(tmp_path, capsys) -> None:
    lines = preset_text("paper").splitlines()
    (idx,) = [j for j, line in enumerate(lines) if line.startswith("speed =")]
    lines[idx] = "speed = 2.56 rad/s"
    path = write(tmp_path, "\n".join(lines) + "\n")
    rc, out, err = run(capsys, "config", "check", path)
    assert_one_line_error(rc, out, err, str(path), "malformed TOML", f"line {idx + 1},")


def test_integer_too_large_is_exit_2(tmp_path, capsys) -> None:
    text = preset_text("paper").replace("mass_per_metre = 48.0", "mass_per_metre = 1" + "0" * 400)
    path = write(tmp_path, text)
    rc, out, err = run(capsys, "config", "check", path)
    assert_one_line_error(rc, out, err, "chain.mass_per_metre = 1000", "expected a finite number")


def test_missing_file(tmp_path, capsys) -> None:
    path = tmp_path / "nope.toml"
    rc, out, err = run(capsys, "config", "check", path)
    assert_one_line_error(rc, out, err, "config file not found", str(path))


def test_directory_instead_of_file(tmp_path, capsys) -> None:
    rc, out, err = run(capsys, "config", "check", tmp_path)
    assert_one_line_error(rc, out, err, "cannot read config file", str(tmp_path))


def test_no_conveyor_given(capsys) -> None:
    rc, out, err = run(capsys, "config", "check")
    assert_one_line_error(rc, out, err, "no conveyor given", "--preset", "paper", "face-300")


def test_file_and_preset_together(tmp_path, capsys) -> None:
    path = write(tmp_path, preset_text("paper"))
    rc, out, err = run(capsys, "config", "check", path, "--preset", "paper")
    assert_one_line_error(rc, out, err, "not both")


def test_unknown_preset_exit_2(capsys) -> None:
    rc, out, err = run(capsys, "config", "show", "--preset", "bogus")
    assert rc == 2
    assert out == ""
    assert "Traceback" not in err
    assert "'bogus'" in err and "paper" in err  # argparse's choice error


# --------------------------------------------------------------------------- good input
def test_show_preset_prints_the_shipped_text(capsys) -> None:
    rc, out, err = run(capsys, "config", "show", "--preset", "paper")
    assert rc == 0 and err == ""
    assert out == preset_text("paper")
    assert config_from_toml(out) == load_preset("paper")


@pytest.mark.parametrize("name", ["paper", "face-300"])
def test_show_preset_full_prints_every_key(capsys, name) -> None:
    rc, out, err = run(capsys, "config", "show", "--preset", name, "--full")
    assert rc == 0 and err == ""
    assert config_from_toml(out) == load_preset(name)
    doc = tomllib.loads(out)
    for section, keys in SCHEMA.items():
        tables = [doc[section]["head"], doc[section]["tail"]] if section == "sprocket" \
            else [doc[section]]
        for table in tables:
            assert set(table) == set(keys), (section, table)


def test_show_file_prints_full_config(tmp_path, capsys) -> None:
    doc = paper_doc()
    doc["sprocket"]["tail"] = {"pockets": 8}
    del doc["sensors"]
    path = write(tmp_path, tomli_w.dumps(doc))
    rc, out, err = run(capsys, "config", "show", path)
    assert rc == 0 and err == ""
    assert out == config_to_toml(load_config(path))
    assert tomllib.loads(out)["sprocket"]["tail"]["pockets"] == 8
    assert "tension_points = 8" in out  # the default is printed


def test_check_face_300(capsys) -> None:
    rc, out, err = run(capsys, "config", "check", "--preset", "face-300")
    assert rc == 0, err
    assert err == ""  # no slack-link warning
    assert out.startswith("face-300: valid. Ns = 1974 links per strand")


def test_check_paper(capsys) -> None:
    rc, out, err = run(capsys, "config", "check", "--preset", "paper")
    assert rc == 0, err
    assert out.startswith("paper: valid. Ns = 72 links per strand, n = 146 elements")


def test_check_valid_file(tmp_path, capsys) -> None:
    path = write(tmp_path, preset_text("paper").replace('name = "paper"', 'name = "mine"'))
    rc, out, err = run(capsys, "config", "check", path)
    assert rc == 0, err
    assert out.startswith("mine: valid.")
