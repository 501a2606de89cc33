"""Long steps say what they will cost before they start (issue 16, daily use): observer
design, the observability test and the time-varying filter, on stderr (the ``say``
callable), never in the library's return values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from chaintension.cli import main
from chaintension.io.sensors import SensorData, equal_interval_layout, synthesize
from chaintension.model.chain import build_model
from chaintension.observe import cost, design, pbh
from chaintension.observe.cost import (
    DESIGN_SECONDS,
    describe_seconds,
    design_seconds,
    observability_seconds,
    tv_realtime_factor,
)
from chaintension.observe.design import design_observer
from chaintension.observe.pbh import observability, q_min
from chaintension.observe.pipeline import design_for_data
from chaintension.simulation.run import simulate


@pytest.fixture(scope="module")
def small(cfg):
    """The paper preset lumped by 8 (20 elements, 42 nodal states)."""
    return build_model(cfg, I0=8)


@pytest.fixture
def loud(monkeypatch):
    """Say every step, however short (the real threshold is a few seconds)."""
    for module in (design, pbh):
        monkeypatch.setattr(module, "SAY_ABOVE_S", 0.0)


# ------------------------------------------------------------------ the estimates
@pytest.mark.parametrize("method", sorted(DESIGN_SECONDS))
def test_design_seconds_meet_the_measured_points_and_grow_as_n_cubed_beyond(method):
    table = DESIGN_SECONDS[method]
    for n, s in table:
        assert design_seconds(method, n) == pytest.approx(s)
    sizes = np.unique(np.geomspace(10, 5000, 60).astype(int))
    t = [design_seconds(method, int(n)) for n in sizes]
    assert np.all(np.diff(t) > 0)  # more states never cost less
    n_top, s_top = table[-1]
    assert design_seconds(method, 2 * n_top) == pytest.approx(8 * s_top)


def test_modal_design_adds_the_sparse_eigensolve():
    nodal = design_seconds("kalman", 160)
    modal = design_seconds("kalman", 160, n=3950, modes=78)
    assert modal - nodal == pytest.approx(cost.MODES_SECONDS_PER_ELEMENT_MODE * 3950 * 79)
    assert design_seconds("kalman-tv", 294) == design_seconds("kalman", 294)


def test_observability_and_tv_estimates():
    for n, s in cost.OBSERVABILITY_SECONDS:
        assert observability_seconds(n) == pytest.approx(s)
    assert observability_seconds(7900) == pytest.approx(8 * 111.0)  # n**3 beyond
    # the 0.05x real time on the paper preset (294 states at 1 kHz): same order
    assert 0.005 < tv_realtime_factor(294, 1000.0) < 0.1
    assert tv_realtime_factor(1000, 1000.0) < tv_realtime_factor(294, 1000.0)


@pytest.mark.parametrize(("seconds", "text"), [
    (0.5, "about 0.5 s"), (12.3, "about 12 s"), (119.0, "about 1.2e+02 s"),
    (600.0, "about 10 min"), (4 * 3600.0, "about 4 h"), (3 * 86400.0, "about 3 days"),
    (math.inf, "forever")])
def test_describe_seconds(seconds, text):
    assert describe_seconds(seconds) == text


# ------------------------------------------------------------------ said, not returned
def test_a_slow_luenberger_design_is_said_first_with_the_kalman_suggestion(small, cfg, loud):
    lines: list[str] = []
    lay = equal_interval_layout(small, 8, cfg.sensors)
    d = design_observer(small, lay, method="luenberger", say=lines.append)
    assert len(lines) == 2, lines
    assert lines[0].startswith("designing the luenberger observer (42 states, nodal): about ")
    assert "--observer kalman" in lines[0] and "--I0" in lines[0]
    assert lines[1].startswith("designed the luenberger observer in ")
    quiet = design_observer(small, lay, method="luenberger")  # no say: no word, same design
    np.testing.assert_allclose(quiet.gain.K, d.gain.K)


def test_a_quick_design_says_nothing(small, cfg):
    lines: list[str] = []
    design_observer(small, equal_interval_layout(small, 8, cfg.sensors), say=lines.append)
    assert lines == []  # estimated well under SAY_ABOVE_S


def test_kalman_tv_on_a_gappy_record_says_its_speed(small, full, cfg):
    truth = simulate(full, duration=0.3).to_xarray()
    data = synthesize(truth, equal_interval_layout(small, 8, cfg.sensors),
                      rng=np.random.default_rng(0))
    keep = ~((data.time > 0.1) & (data.time < 0.15))
    gappy = SensorData(time=data.time[keep], points=data.points, tension=data.tension[keep],
                       speed=data.speed[keep], torque=data.torque[keep])
    lines: list[str] = []
    d, _ = design_for_data(small, gappy, say=lines.append)
    assert d.name == "kalman-tv"
    assert len(lines) == 1 and lines[0].startswith("kalman-tv propagates its 42 x 42 covariance")
    factor = tv_realtime_factor(42, 1000.0)
    assert f"about {factor:.2g}x real time at 1000 Hz" in lines[0]
    lines.clear()
    d, _ = design_for_data(small, data, say=lines.append)  # no gaps: the steady filter
    assert d.name == "kalman" and lines == []


def test_observability_says_its_eigenproblem_and_q_min_solves_it_once(small, cfg, loud,
                                                                      monkeypatch):
    lines: list[str] = []
    lay = equal_interval_layout(small, 8, cfg.sensors)
    rep = observability(small, lay, say=lines.append)
    assert rep.observable
    assert lines == [f"observability: dense eigenproblem of 20 elements, "
                     f"{describe_seconds(observability_seconds(20))} (lump links with --I0 "
                     "for a quicker answer)"]
    calls = []
    real = pbh.all_modes
    monkeypatch.setattr(pbh, "all_modes", lambda m: calls.append(1) or real(m))
    qm = q_min(small, lay, q_max=10)
    assert len(calls) == 1
    # the cross-check: the old way, one observability test (and eigenproblem) per q
    looped = next(q for q in range(1, 11)
                  if observability(small, equal_interval_layout(small, q, lay)).observable)
    assert qm == looped


def test_cli_observability_says_on_stderr_only(loud, capsys):
    assert main(["observability", "--preset", "paper", "--I0", "8", "--q-max", "4",
                 "--json"]) == 0
    out, err = capsys.readouterr()
    assert out.startswith("{") and "eigenproblem" not in out
    assert err.count("dense eigenproblem of 20 elements") == 2, err  # observability, q_min


def test_cli_estimate_says_the_design_cost_on_stderr(full, cfg, loud, tmp_path, capsys):
    from chaintension.io.sensors import layout_from_config, write_sensor_table

    truth = simulate(full, duration=1.2).to_xarray()
    data = synthesize(truth, layout_from_config(cfg), rng=np.random.default_rng(1))
    csv = write_sensor_table(data, tmp_path / "s.csv")
    argv = ["estimate", "--preset", "paper", "--I0", "8", "--data", str(csv), "--out",
            str(tmp_path / "e.nc")]
    assert main(argv) == 0
    out, err = capsys.readouterr()
    assert "designing the kalman observer (42 states, nodal): about " in err
    assert "designing" not in out and out.startswith("wrote ")
    assert main([*argv, "--quiet"]) == 0  # --quiet: no progress, no estimates
    assert "designing" not in capsys.readouterr().err
