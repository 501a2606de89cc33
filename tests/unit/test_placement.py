"""Sensor placement (``chaintension design``): the doubling Riccati solver, the exact steady
1 sigma, the screening bound, the search's invariants and its optimality on a small loop,
the files and the command's errors.

A short conveyor (12 links per strand, 26 contact points, 54 nodal states) keeps every
Riccati solve at milliseconds.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pandas as pd
import pytest
import scipy.linalg as sla
from threadpoolctl import threadpool_limits

from chaintension.cli import main
from chaintension.config import config_to_toml, load_preset
from chaintension.io.sensors import SensorLayout
from chaintension.model.chain import build_model
from chaintension.observe import ObserverError, design_observer
from chaintension.observe.contact_tension import TensionStd
from chaintension.observe.riccati import solve_filter_dare
from chaintension.study.placement import (
    PLACEMENT_COLUMNS,
    LayoutEvaluator,
    PlacementError,
    PlacementSettings,
    candidate_points,
    place_sensors,
)
from chaintension.study.placement_check import CHECK_COLUMNS, check_placement
from chaintension.study.placement_report import write_placement


@pytest.fixture(scope="module")
def short_cfg():
    cfg = load_preset("paper")
    return cfg.replace(conveyor=dataclasses.replace(cfg.conveyor, centre_distance=12 * 0.152))


@pytest.fixture(scope="module")
def short(short_cfg):
    return build_model(short_cfg)


@pytest.fixture(scope="module")
def settings(short_cfg):
    return PlacementSettings.from_config(short_cfg, q_max=4)


def test_doubling_agrees_with_scipy_dare(short, short_cfg):
    lay = SensorLayout(points=(0, 7, 13, 20), rate=1000.0)
    sysm = design_observer(short, lay).system
    p = solve_filter_dare(sysm.Phi, sysm.H, sysm.Qd)
    ref = sla.solve_discrete_are(sysm.Phi.T, sysm.H.T, sysm.Qd, np.eye(sysm.n_outputs))
    assert np.linalg.norm(p - ref) / np.linalg.norm(ref) < 1e-9


def test_doubling_refuses_an_undetectable_layout(short):
    sysm = design_observer(short, SensorLayout(points=(0, 13), rate=1000.0)).system
    with pytest.raises(ObserverError, match="does not converge: the sensors do not make"):
        solve_filter_dare(sysm.Phi, sysm.H[-2:], sysm.Qd)  # encoders only: no pretension
    with pytest.raises(ObserverError, match=r"expected \(N, N\), \(p, N\), \(N, N\)"):
        solve_filter_dare(sysm.Phi, sysm.H[:, :-1], sysm.Qd)


def test_evaluator_sigma_is_the_estimators_steady_sigma(short, settings):
    """Two ways to the reported 1 sigma: the placement's and the designed filter's."""
    pts = (2, 9, 15, 22)
    ev = LayoutEvaluator(short, np.arange(short.n), settings)
    got = ev.evaluate(pts)
    design = design_observer(short, SensorLayout(points=pts, rate=settings.rate))
    ref = TensionStd(design.system.tension_rows)(design.gain.P_post)
    np.testing.assert_allclose(got.sigma, ref, rtol=1e-7)
    assert ev.evaluate(list(reversed(pts))) is got  # cached by layout


def test_screening_is_a_bound_from_above_on_the_exact_worst(short, settings):
    ev = LayoutEvaluator(short, np.arange(short.n), settings)
    base = ev.evaluate((0, 13))
    cands = np.array([3, 6, 9, 17, 20, 24])
    score = ev.screen(base, cands)
    exact = np.array([ev.evaluate((0, 13, int(c))).worst for c in cands])
    assert np.all(score >= exact * (1 - 1e-9))
    assert np.all(score <= base.worst * (1 + 1e-12))


def test_search_invariants_and_reference(short, settings):
    res = place_sensors(short, settings)
    tab = res.table
    assert list(tab.columns) == PLACEMENT_COLUMNS
    assert len(tab) == 2 * settings.q_max
    chosen = tab[tab.layout == "chosen"].set_index("q")
    equal = tab[tab.layout == "equal"].set_index("q")
    ok = np.isfinite(chosen.worst_sigma_N.to_numpy())
    worst = chosen.worst_sigma_N.to_numpy()[ok]
    assert ok[-1] and np.all(np.diff(worst) <= 1e-9 * worst[:-1])  # never worse with more
    # every contact point allowed: the equal layout is a start, so chosen <= equal
    fin = np.isfinite(equal.worst_sigma_N.to_numpy())
    assert np.all(chosen.worst_sigma_N.to_numpy()[fin] <= equal.worst_sigma_N.to_numpy()[fin]
                  * (1 + 1e-12))
    for q, pts in enumerate(res.chosen, start=1):
        assert len(pts) in (0, q)
        if pts:
            assert chosen.loc[q, "points"] == " ".join(map(str, pts))
            assert set(pts) <= set(res.candidates)
    assert res.sigma.shape == (2, settings.q_max, short.n)
    ds = res.to_xarray()
    assert ds["sigma"].dims == ("layout", "q", "contact_point")


def test_search_finds_the_exhaustive_optimum_on_a_small_grid(short, short_cfg):
    """q = 2 and 3 on allowed positions every 0.8 m: greedy + exchange against every layout."""
    s = PlacementSettings.from_config(short_cfg, q_max=3, allowed=0.8)
    res = place_sensors(short, s)
    cands = candidate_points(short, 0.8)
    ev = LayoutEvaluator(short, cands, s)
    for q in (2, 3):
        with threadpool_limits(limits=1, user_api="blas"):
            best = min((r.worst for combo in itertools.combinations(cands, q)
                        if (r := ev.evaluate(combo)) is not None), default=np.inf)
        got = res.table.query("layout == 'chosen' and q == @q").worst_sigma_N.item()
        assert got <= best * 1.02, (q, got, best)


def test_candidate_points(short, full):
    assert candidate_points(short, ()).tolist() == list(range(short.n))
    sp = candidate_points(short, 1.0)
    pos = short.table.contact_position[sp]
    assert np.all(np.diff(pos) > 0.5) and sp.size == int(np.ceil(short.table.loop_length))
    assert candidate_points(short, [5, 1, 5]).tolist() == [1, 5]
    lumped = full.lumped(4)
    assert candidate_points(lumped, [0, 4]).tolist() == [0, 1]
    with pytest.raises(PlacementError, match="allowed sensor position 3 is not a contact point"):
        candidate_points(lumped, [0, 3])


@pytest.mark.parametrize("kw, pattern", [
    (dict(q_max=0), r"q_max = 0: expected an integer >= 1"),
    (dict(q_max=2, screen=True), r"screen = True: expected an integer >= 1"),
    (dict(q_max=2, exchange_moves=-1), r"exchange_moves = -1: expected an integer >= 0"),
    (dict(q_max=2, modes="many"), r"modes = 'many': expected an integer >= 1"),
    (dict(q_max=2, allowed=-3.0), r"allowed = -3.0: expected a spacing in metres > 0"),
    (dict(q_max=2, allowed=(1, -2)), r"allowed = \(1, -2\): expected a spacing"),
])
def test_settings_validation(kw, pattern):
    with pytest.raises(PlacementError, match=pattern):
        PlacementSettings(**kw)


def test_too_few_allowed_positions(short, short_cfg):
    s = PlacementSettings.from_config(short_cfg, q_max=3, allowed=(0, 13))
    with pytest.raises(PlacementError, match="q_max = 3: only 2 allowed sensor positions"):
        place_sensors(short, s)


def test_check_and_files(short, short_cfg, settings, tmp_path):
    res = place_sensors(short, settings)
    check = check_placement(short, res, qs=[4], plants=["lumped"], duration=1.6,
                            window=(1.2, 1.6))
    assert list(check.columns) == CHECK_COLUMNS
    row = check.iloc[0]
    assert 0 < row.measured_rms_N < np.inf and row.coverage_2sigma > 0.9
    with pytest.raises(PlacementError, match="unknown truth plant 'nope'"):
        check_placement(short, res, qs=[4], plants=["nope"])
    with pytest.raises(PlacementError, match=r"check q = 9: the placement has layouts"):
        check_placement(short, res, qs=[9])
    path = write_placement(res, tmp_path / "d", check=check, command="cmd")
    for name in ("placement.csv", "positions.csv", "accuracy.png", "layout.png", "sigma.nc",
                 "check.csv", "check.md", "design.md"):
        assert (tmp_path / "d" / name).is_file(), name
    back = pd.read_csv(tmp_path / "d" / "placement.csv", keep_default_na=False)
    assert back["worst_sigma_N"].astype(float).tolist() == pytest.approx(
        res.table["worst_sigma_N"].tolist(), rel=1e-7)
    assert "cmd" in path.read_text()


def test_design_cli(short_cfg, tmp_path, capsys):
    conf = tmp_path / "short.toml"
    conf.write_text(config_to_toml(short_cfg))
    out = tmp_path / "out"
    assert main(["design", str(conf), "--q-max", "3", "--out", str(out), "--allowed", "0.5",
                 "--quiet", "--no-check"]) == 0
    tab = pd.read_csv(out / "placement.csv", keep_default_na=False)
    assert tab["layout"].tolist() == ["chosen", "equal"] * 3
    capsys.readouterr()
    assert main(["design", str(conf), "--q-max", "3", "--out", str(out), "--allowed",
                 "0,13", "--quiet"]) == 2
    assert "q_max = 3: only 2 allowed sensor positions" in capsys.readouterr().err
    assert main(["design", str(conf), "--q-max", "3", "--out", str(out), "--allowed",
                 "-1"]) == 2
    assert "expected a spacing in metres > 0" in capsys.readouterr().err
    assert main(["design", str(conf), "--q-max", "3", "--out", str(out), "--check-q", "4",
                 "--quiet"]) == 2
    assert "--check-q 4: expected values in 1..3 (--q-max)" in capsys.readouterr().err
    assert main(["design", str(conf), "--q-max", "3", "--out", str(out), "--check-plants",
                 "lumpy", "--quiet"]) == 2
    assert "unknown truth plant 'lumpy'" in capsys.readouterr().err
