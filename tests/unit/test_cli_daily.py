"""Daily use of the command line: every default in ``--help``, ``bench`` as a table."""

from __future__ import annotations

import argparse

import pytest

from chaintension.cli import build_parser, main
from chaintension.study.bench import bench_table


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


SUBCOMMANDS = _subcommands()


@pytest.mark.parametrize("name", list(SUBCOMMANDS))
def test_help_shows_every_default(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([name, "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())  # unwrap the help's line breaks
    for action in SUBCOMMANDS[name]._actions:
        default = action.default
        if (not action.option_strings or default is None or isinstance(default, bool)
                or default is argparse.SUPPRESS):
            continue
        shown = ",".join(map(str, default)) if isinstance(default, list) else str(default)
        assert f"(default: {shown})" in text, (name, action.dest, shown)


def test_simulate_help_names_plant_solver_rate(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for fragment in ("(default: lumped)", "(default: rk4)", "Hz (default: 1000.0)"):
        assert fragment in text


def _bench_result() -> dict:
    ours = {"n_elements": 3950, "n_states": 230, "modes": 103, "design_s": 2.0,
            "realtime_factor": 4.0, "rms_relative": 0.0065, "max_rms_relative_away": 0.01,
            "max_rms_relative_near": 0.012, "wall_s": 10.0, "peak_rss_mib": 800.0,
            "over_budget": False}
    mine = dict(ours, n_elements=146, design_s=0.5)
    dense = dict(ours, n_elements=146, n_states=294, design_s=1.5, rms_relative=0.006)
    return {**ours, "method": "modal Kalman filter with static correction",
            "window_s": [5.5, 7.0],
            "baseline": [{"method": "dense", **dense, "dlqe_design_s": 3.0,
                          "ours_same_data": mine, "rms_ratio_ours_over_dense": 6.5 / 6,
                          "design_ratio_dense_over_ours": 3.0}],
            "dense_extrapolated": {"label": "EXTRAPOLATED (not measured)", "n_elements": 3950,
                                   "design_s": 1.5 * (3950 / 146) ** 3,
                                   "design_ratio_dense_over_ours": 1.5 * (3950 / 146) ** 3 / 2},
            "scaling": {"modes": 103, "exponent": 1.02,
                        "rows": [{"n_elements": 500, "design_s": 1.0, "step_us": 50.0},
                                 {"n_elements": 2000, "design_s": 2.0, "step_us": 200.0}]}}


def test_bench_table_has_a_row_per_run() -> None:
    text = bench_table(_bench_result())
    lines = text.splitlines()
    assert lines[1].split()[:3] == ["run", "n", "states"]
    ours = lines[2].split()
    assert ours[:4] == ["ours", "3950", "230", "2"] and "0.650" in ours
    assert any(line.startswith("dense Kalman") and "146" in line for line in lines)
    assert any("ours, same data" in line for line in lines)
    assert "RMS ours/dense 1.08, design dense/ours 3" in text
    assert "EXTRAPOLATED" in text and "step cost ~ n^1.02" in text
    assert "{" not in text and "np." not in text  # a table, not JSON
