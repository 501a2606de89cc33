"""The cost of a simulation, counted before it starts (``chaintension.simulation.cost``)."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest
import tomli_w

from chaintension.cli import main
from chaintension.config import load_preset, preset_text
from chaintension.errors import SimulationError
from chaintension.model import build_model
from chaintension.simulation.cost import (
    _gershgorin_step,
    check_cost,
    simulation_cost,
)
from chaintension.simulation.integrate import RK4_SAFETY, rk4_stable_step
from chaintension.simulation.plants import make_plant


@pytest.mark.parametrize("preset", ["paper", "face-300"])
@pytest.mark.parametrize("plant", ["lumped", "linear"])
def test_gershgorin_step_matches_the_plants_bound(preset: str, plant: str) -> None:
    # two ways to the RK4 bound: O(n) Gershgorin circles and the plant's spectrum bound
    model = build_model(load_preset(preset))
    exact = rk4_stable_step(make_plant(plant, model))
    assert _gershgorin_step(model, plant) == pytest.approx(exact, rel=1e-2)


def test_prototype_gershgorin_step_is_conservative() -> None:
    model = build_model(load_preset("paper"))
    exact = rk4_stable_step(make_plant("prototype", model))
    assert 0.5 * exact <= _gershgorin_step(model, "prototype") <= exact


def test_rk4_steps_are_counted_exactly(full) -> None:
    paper_model = full
    cost = simulation_cost(paper_model, duration=0.2, sample_rate=1000.0)
    h = RK4_SAFETY * rk4_stable_step(make_plant("lumped", paper_model))
    assert cost.samples == 201
    assert cost.steps == 200 * math.ceil(1e-3 / h)
    assert cost.exact and cost.n == paper_model.n
    given = simulation_cost(paper_model, duration=0.2, sample_rate=1000.0, step=2.5e-5)
    assert given.steps == 200 * 40
    other = simulation_cost(paper_model, duration=0.2, solver="bdf")
    assert not other.exact and other.steps == 200 and "at least" in other.describe()


def test_cost_grows_with_duration_and_elements() -> None:
    paper, face = build_model(load_preset("paper")), build_model(load_preset("face-300"))
    a = simulation_cost(paper, duration=1.0)
    assert simulation_cost(paper, duration=2.0).seconds == pytest.approx(2 * a.seconds, 1e-3)
    assert simulation_cost(face, duration=1.0).seconds > a.seconds


def _stiff_model():
    doc = tomllib.loads(preset_text("paper"))
    doc["allow_implausible"] = ["chain.axial_stiffness"]
    doc["chain"]["axial_stiffness"] = 1e20
    from chaintension.config import config_from_toml

    return build_model(config_from_toml(tomli_w.dumps(doc))), doc


def test_check_cost_refuses_a_run_of_days() -> None:
    model, _ = _stiff_model()
    cost = simulation_cost(model, duration=0.2)
    assert cost.step < 1e-12 and cost.seconds > 86400
    with pytest.raises(SimulationError, match=r"this run would take .* days, over the limit of "
                                              r"60 min: the stable RK4 step is only .*"
                                              r"--allow-long"):
        check_cost(cost, limit_s=3600)
    check_cost(simulation_cost(build_model(load_preset("paper")), duration=0.2), limit_s=3600)


def test_simulate_refuses_before_starting(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    _, doc = _stiff_model()
    cfg = tmp_path / "stiff.toml"
    cfg.write_text(tomli_w.dumps(doc), encoding="utf-8")
    out = tmp_path / "run.nc"
    rc = main(["simulate", str(cfg), "--duration", "0.2", "--out", str(out), "--quiet"])
    _, err = capsys.readouterr()
    assert rc == 2
    lines = err.splitlines()
    assert lines[0] == "warning: implausible values allowed for chain.axial_stiffness"
    assert lines[1].startswith("chaintension: error: this run would take") and len(lines) == 2
    assert not out.exists() and not list(tmp_path.glob("run.nc*"))
