"""``[[scenario]]`` events: validated like every section; a chain break in the lumped plant."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from chaintension.config import (
    ScenarioSpec,
    config_from_toml,
    config_to_toml,
    load_preset,
    preset_text,
)
from chaintension.errors import ConfigError
from chaintension.model.chain import build_model
from chaintension.simulation.run import simulate

BREAK = '\n[[scenario]]\nkind = "chain_break"\ntime = {time}\nlink = {link}\n'


def test_scenario_round_trip():
    text = preset_text("paper") + BREAK.format(time=0.5, link=100)
    cfg = config_from_toml(text)
    assert cfg.scenarios == (ScenarioSpec("chain_break", 0.5, 100),)
    assert config_from_toml(config_to_toml(cfg)) == cfg
    assert load_preset("paper").scenarios == ()
    assert "scenario" not in config_to_toml(load_preset("paper"))


@pytest.mark.parametrize("edit, match", [
    (BREAK.format(time=-1, link=3), r"scenario\[0\].time = -1: expected a number >= 0"),
    (BREAK.format(time=1, link=146), r"scenario\[0\].link = 146: contact point outside"),
    (BREAK.format(time=1, link=1.5), r"scenario\[0\].link = 1.5: expected an integer"),
    (BREAK.replace("chain_break", "meteor").format(time=1, link=1),
     r"scenario\[0\].kind = 'meteor': expected one of 'chain_break'"),
    ('\n[[scenario]]\nkind = "chain_break"\nlink = 1\n', r"scenario\[0\].time is missing"),
    (BREAK.format(time=1, link=1) + "factor = 0\n", r"scenario\[0\].factor = 0: expected"),
    ('\nscenario = 3\n', r"scenario = 3: expected \[\[scenario\]\] tables"),
    (BREAK.format(time=1, link=1).replace("link", "lnk"), r"unknown key scenario\[0\].lnk"),
])
def test_bad_scenarios(edit, match):
    with pytest.raises(ConfigError, match=match):
        if edit.startswith("\nscenario ="):  # a top-level key goes before the tables
            config_from_toml(edit + preset_text("paper"))
        else:
            config_from_toml(preset_text("paper") + edit)


def test_a_broken_link_carries_nothing_from_its_time_on():
    base = load_preset("paper")
    cfg = base.replace(conveyor=dataclasses.replace(base.conveyor,
                                                    centre_distance=20 * base.chain.pitch))
    broken = dataclasses.replace(cfg, scenarios=(ScenarioSpec("chain_break", 0.3, 30),))
    res = simulate(build_model(broken), duration=0.5, plant="lumped").to_xarray()
    ref = simulate(build_model(cfg), duration=0.5, plant="lumped").to_xarray()
    t = res["time"].values
    before, after = t < 0.3 - 1e-9, t >= 0.3
    tension = res["tension"].values
    np.testing.assert_array_equal(tension[before], ref["tension"].values[before])
    assert np.all(tension[after, 30] == 0.0)
    assert tension[before, 30].min() > 0
    # the loop goes slack behind the break: the largest tension has fallen by half 0.2 s on
    assert tension[-1].max() < 0.5 * tension[before].max(axis=1)[-1]


def _small(*scenarios):
    base = load_preset("paper")
    cfg = base.replace(conveyor=dataclasses.replace(base.conveyor,
                                                    centre_distance=20 * base.chain.pitch))
    return dataclasses.replace(cfg, scenarios=tuple(scenarios))


@pytest.fixture(scope="module")
def healthy():
    cfg = _small()
    return simulate(build_model(cfg), duration=1.8, plant="lumped").to_xarray()


@pytest.mark.parametrize("event, check", [
    # a stuck scraper: the drives pull harder
    (ScenarioSpec("jam", 1.2, 30, factor=200.0),
     lambda r, h: r.torque[-1].sum() > h.torque[-1].sum() + 50),
    # a heap over 1 m of the carrying strand: harder too
    (ScenarioSpec("coal_heap", 1.2, 25, factor=5.0, length=1.0),
     lambda r, h: r.torque[-1].sum() > h.torque[-1].sum() + 50),
    # the take-up gives: every link slacker
    (ScenarioSpec("pretension_loss", 1.2, rate=0.3),
     lambda r, h: float(r.tension[-1].mean()) < float(h.tension[-1].mean()) - 5e3),
])
def test_events_change_the_run_after_their_time_only(healthy, event, check):
    res = simulate(build_model(_small(event)), duration=1.8, plant="lumped").to_xarray()
    before = res["time"].values < event.time - 1e-9
    np.testing.assert_array_equal(res["tension"].values[before],
                                  healthy["tension"].values[before])
    assert check(res, healthy)


@pytest.fixture(scope="module")
def proto_healthy():
    return _proto_run()


def _proto_run(*scenarios):
    cfg = _small(*scenarios)
    cfg = cfg.replace(drive=dataclasses.replace(cfg.drive, ramp_time=0.3))
    cfg = dataclasses.replace(cfg, scenarios=tuple(scenarios))
    return simulate(build_model(cfg), duration=0.8, plant="prototype", sample_rate=1000.0)


@pytest.mark.parametrize("event", [
    ScenarioSpec("chain_break", 0.5, 10),
    ScenarioSpec("pretension_loss", 0.5, rate=0.5),
    ScenarioSpec("unequal_speeds", 0.5, factor=1.02),
])
def test_prototype_events_act_from_their_time(proto_healthy, event):
    # the scenario events on the multibody plant, through the same plant_events
    res = _proto_run(event)
    ref = proto_healthy.outputs
    before = res.time < event.time - 1e-9
    np.testing.assert_array_equal(res.outputs.tension[before], ref.tension[before])
    t, tq = res.outputs.tension[-1], res.outputs.torque[-1]
    if event.kind == "chain_break":
        assert t.mean() < 0.1 * ref.tension[-1].mean()
    elif event.kind == "pretension_loss":
        # 0.3 s at 50 % per second: 7.5 kN of the 50 kN (the transient leaves 10 % off)
        lost = ref.tension[-1].mean() - t.mean()
        assert lost == pytest.approx(0.5 * 0.3 * 5e4, rel=0.15)
    else:
        # the faster tail takes more of the load than in the healthy run
        assert (tq[1] - tq[0]) - (ref.torque[-1, 1] - ref.torque[-1, 0]) > 1500
