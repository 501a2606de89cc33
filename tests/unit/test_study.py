"""The dimension-minimized observer, the modal reduction, interpolation and the study."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
import xarray as xr

from chaintension.cli import main
from chaintension.errors import SimulationError
from chaintension.io.sensors import SensorLayout, equal_interval_points, synthesize
from chaintension.observe import ObserverError, design_observer
from chaintension.observe.estimator import estimate
from chaintension.observe.pbh import observability, q_min
from chaintension.observe.resolution import (
    FullResolution,
    interpolation_matrix,
    to_full_resolution,
)
from chaintension.observe.system import observer_system
from chaintension.simulation.run import simulate
from chaintension.study.paper import TABLE_COLUMNS, StudySettings, run_study
from chaintension.study.report import findings, markdown_table


@pytest.fixture(scope="module")
def truth(full):
    return simulate(full, duration=2.0, plant="lumped", solver="bdf").to_xarray()


def _layout(model, q):
    pts = model.table.contact_origin[equal_interval_points(model.n, q)]
    return SensorLayout(points=tuple(int(p) for p in pts))


def test_I0_one_is_exactly_the_full_order_observer(full):
    lay = _layout(full, 8)
    a = design_observer(full.lumped(1), lay)
    b = design_observer(full, lay)
    np.testing.assert_array_equal(a.gain.K, b.gain.K)
    np.testing.assert_array_equal(a.system.Phi, b.system.Phi)


def test_modal_observer_with_all_modes_equals_the_full_one(full, truth):
    lay = _layout(full, 8)
    data = synthesize(truth, lay, rng=np.random.default_rng(0))
    nodal = estimate(design_observer(full, lay), data)
    modal = estimate(design_observer(full, lay, modes=full.n - 1), data)
    span = np.ptp(nodal.tension)
    assert np.max(np.abs(modal.tension - nodal.tension)) < 1e-6 * span
    np.testing.assert_allclose(modal.tension_std, nodal.tension_std, rtol=1e-5)
    # a truncated one has the lumped order and still estimates sensibly
    red = full.lumped(6)
    lay6 = _layout(red, 8)
    trunc = design_observer(full, lay6, modes=red.n - 1)
    assert trunc.system.n_states == observer_system(red, lay6).n_states == 2 * red.n + 2
    with pytest.raises(Exception, match="modes = 0"):
        design_observer(full, lay, modes=0)


@pytest.mark.parametrize("I0", [2, 4, 9])
def test_q_min_agrees_with_the_observability_test_and_the_riccati_solver(full, I0):
    red = full.lumped(I0)
    qm = q_min(red, _layout(red, 1))
    assert qm is not None
    assert observability(red, _layout(red, qm)).observable
    design_observer(red, _layout(red, qm))
    if qm > 1:
        assert not observability(red, _layout(red, qm - 1)).observable
        with pytest.raises(ObserverError):
            design_observer(red, _layout(red, qm - 1))


def test_interpolation_follows_the_steady_slope(full):
    red = full.lumped(4)
    pts = red.table.contact_origin
    ss = full.steady_state().tension
    w = interpolation_matrix(full, pts)
    np.testing.assert_allclose(w.sum(axis=1), 1.0)
    # a lumped estimate equal to the steady state at retained points interpolates exactly
    times = np.array([0.0, 0.1])
    ds = xr.Dataset({"tension": (("time", "contact_point"), np.tile(ss[pts], (2, 1))),
                     "tension_std": (("time", "contact_point"), np.ones((2, pts.size)))},
                    coords={"time": times, "contact_point": pts,
                            "position": ("contact_point", full.table.contact_position[pts]),
                            "strand": ("contact_point", full.table.contact_strand[pts])})
    out = to_full_resolution(ds, full)
    np.testing.assert_allclose(out["tension"].values[0], ss, rtol=1e-12)
    assert out["retained"].values.sum() == pts.size
    with pytest.raises(Exception, match="both ends"):
        interpolation_matrix(full, pts[1:])


def test_full_resolution_closed_form(full):
    """:class:`FullResolution` keeps the retained points, carries a deviation linear along
    a strand exactly (a straight line interpolates itself), and agrees with
    :func:`to_full_resolution` on a dataset (two paths to one result)."""
    red = full.lumped(4)
    lift = FullResolution.of(red)
    pts = lift.retained
    ss = full.steady_state().tension
    assert lift.full.n == full.n and np.array_equal(pts, red.table.contact_origin)
    ns = full.table.links_per_strand
    # a deviation linear in the index on each strand, sampled at the retained points
    dev = np.where(np.arange(full.n) <= ns, 3.0 * np.arange(full.n),
                   -2.0 * np.arange(full.n) + 500.0)
    t = lift.tension(np.vstack([ss[pts] + dev[pts], ss[pts]]))
    np.testing.assert_allclose(t[0], ss + dev, rtol=0, atol=1e-9 * ss.max())
    np.testing.assert_allclose(t[1], ss, rtol=1e-12)
    np.testing.assert_allclose(lift.std(np.full((1, pts.size), 7.0)), 7.0, rtol=1e-12)
    rng = np.random.default_rng(3)
    vals = ss[pts] + rng.normal(0, 1e3, (3, pts.size))
    ds = xr.Dataset({"tension": (("time", "contact_point"), vals),
                     "tension_std": (("time", "contact_point"), np.abs(vals) * 1e-2)},
                    coords={"time": np.arange(3.0), "contact_point": pts,
                            "position": ("contact_point", full.table.contact_position[pts]),
                            "strand": ("contact_point", full.table.contact_strand[pts])})
    out = to_full_resolution(ds, full)
    np.testing.assert_allclose(out["tension"].values, lift.tension(vals), rtol=1e-12)
    np.testing.assert_allclose(out["tension_std"].values, lift.std(np.abs(vals) * 1e-2),
                               rtol=1e-12)
    no_cfg = dataclasses.replace(red, config=None)
    with pytest.raises(Exception, match="needs the full model"):
        FullResolution.of(no_cfg)
    assert FullResolution.of(no_cfg, full=full).full is full


def test_study_table_and_report(full, tmp_path):
    settings = StudySettings(I0s=(1, 4, 9), duration=4.2, q=8)
    res = run_study(full, settings)
    tab = res.table
    assert list(tab.columns) == TABLE_COLUMNS
    assert len(tab) == 3 * 2
    assert set(zip(tab["I0"], tab["method"])) == {(i, m) for i in (1, 4, 9)
                                                   for m in ("lumped", "modal")}
    num = tab.drop(columns=["method"]).to_numpy(dtype=float)
    assert np.isfinite(num).all()
    assert (tab["rms_relative"] < 0.02).all()
    np.testing.assert_array_equal(tab["M0"], 2 * tab["N_prime"])
    # I0 = 1: both reductions are the full observer
    one = tab[tab["I0"] == 1].set_index("method")["rms_N"]
    assert one["lumped"] == pytest.approx(one["modal"], rel=1e-6)
    lines = findings(res)
    assert any("rises along both strands" in s for s in lines)
    assert markdown_table(tab).count("\n") == len(tab) + 1
    from chaintension.study.report import write_report

    path = write_report(res, tmp_path)
    for f in ("report.md", "table.csv", "table.md", "maps.png", "trajectories.png",
              "rms_cost.png", "drives.png"):
        assert (tmp_path / f).exists(), f
    assert "![RMS and cost" in path.read_text()


def test_study_settings_validation(full):
    with pytest.raises(SimulationError, match="truth plant 'bogus' is not available"):
        StudySettings(truth="bogus")
    with pytest.raises(SimulationError, match="unknown reduction"):
        StudySettings(methods=("bogus",))
    with pytest.raises(SimulationError, match="ends after"):
        StudySettings(duration=2.0)
    with pytest.raises(Exception, match="I0 = 73 is more than the Ns = 72 links"):
        run_study(full, StudySettings(I0s=(73,)))


def test_reproduce_cli_unknown_truth_is_a_clear_error(capsys, tmp_path):
    rc = main(["reproduce", "--truth", "bogus", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and "bogus" in err[0] and "Traceback" not in err[0]


def test_study_calibrated_rows_and_the_bias_check(tmp_path):
    """``calibration``: a ``cal-`` row beside each reduction, its sensor check the fault
    monitor; ``bias``: on how many sensors a 2 kN bias is flagged within 0.5 s. A 40-pitch
    conveyor against the prototype, calibrated on three prototype runs."""
    import dataclasses

    from chaintension.config import load_preset
    from chaintension.model.chain import build_model
    from chaintension.observe.calibration_runs import CalibrationSettings
    from chaintension.study.report import write_report

    cfg = load_preset("paper")
    cfg = cfg.replace(conveyor=dataclasses.replace(cfg.conveyor,
                                                   centre_distance=40 * cfg.chain.pitch))
    cal = CalibrationSettings(duration=2.6, vary=("pretension",), phase_harmonics=0)
    settings = StudySettings(I0s=(2,), duration=2.6, window=(1.0, 2.0), q=4,
                             truth="prototype", calibration=cal, bias=2e3)
    res = run_study(build_model(cfg), settings)
    tab = res.table
    assert list(tab["method"]) == ["lumped", "cal-lumped", "modal", "cal-modal"]
    assert ((tab["bias_found"] >= 0) & (tab["bias_found"] <= tab["q"])).all()
    assert (tab["faults_flagged"] >= 0).all()
    cal_rows = tab[tab["method"].str.startswith("cal-")]
    kal_rows = tab[~tab["method"].str.startswith("cal-")]
    # the correction on top of each observer: better than the observer alone
    assert (cal_rows["rms_N"].to_numpy() < kal_rows["rms_N"].to_numpy()).all(), tab
    text = write_report(res, tmp_path).read_text()
    assert "Calibrated rows: the correction fitted on virtual `prototype` runs" in text
    assert "cal-lumped: its sensor check flags" in text
    # one row per method: each count is said once
    assert re.search(r"cal-lumped: its sensor check flags .*; a 2000 N bias on one tension "
                     r"sensor is flagged within 0.5 s on \d of the 4 sensors at every I0\.",
                     text), text


def test_study_bias_validation():
    with pytest.raises(SimulationError, match="bias = -1.0: expected a number of N > 0"):
        StudySettings(bias=-1.0)
    with pytest.raises(SimulationError, match="the bias check starts at 2 s and needs 0.5 s "
                                              "before the duration 2.3 s"):
        StudySettings(duration=2.3, window=(1.0, 2.0), bias=2e3)
