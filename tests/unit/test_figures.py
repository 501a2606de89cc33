"""Figures an engineer can read (issue 16): heat maps with colour bars instead of 3-D
surfaces, a map of estimate minus actual, head and tail lines that do not hide each other,
trajectories apart, and no label cut off at the figure's edge."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from chaintension import plot  # noqa: E402
from chaintension.cli import main  # noqa: E402
from chaintension.simulation.run import simulate  # noqa: E402


@pytest.fixture(scope="module")
def truth(full):
    return simulate(full, duration=0.4).to_xarray()


@pytest.fixture(scope="module")
def est(truth):
    """A stand-in estimate: the truth plus seeded noise and a 1-sigma (the figures only
    read the layout)."""
    rng = np.random.default_rng(7)
    ds = truth.copy()
    ds["tension"] = truth["tension"] + rng.normal(0, 300.0, truth["tension"].shape)
    ds["tension_std"] = truth["tension"] * 0 + 400.0
    ds.attrs["observer"] = "kalman"
    return ds


def assert_readable(fig):
    """Every axes labelled (x and y, colour bars included) and nothing drawn beyond the
    figure's edge."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        assert ax.name != "3d", "a 3-D axes where a map belongs"
        assert ax.get_ylabel() or ax.get_xlabel(), ax
        if ax.get_label() != "<colorbar>":
            assert ax.get_ylabel(), ax.get_title()
            # an x axis shared with a labelled one (stacked panels) needs no label of its own
            shared = ax.get_shared_x_axes().get_siblings(ax)
            assert any(a.get_xlabel() for a in shared), ax.get_ylabel()
    tight = fig.get_tightbbox(renderer)
    box = fig.bbox_inches
    tol = 0.02  # inches
    assert tight.x0 >= box.x0 - tol and tight.y0 >= box.y0 - tol, (tight, box)
    assert tight.x1 <= box.x1 + tol and tight.y1 <= box.y1 + tol, (tight, box)
    for ax in fig.axes:
        for text in (ax.xaxis.label, ax.yaxis.label, ax.title):
            if text.get_text():
                bb = text.get_window_extent(renderer)
                assert bb.x0 >= -1 and bb.y0 >= -1, text.get_text()
                assert bb.x1 <= fig.bbox.x1 + 1 and bb.y1 <= fig.bbox.y1 + 1, text.get_text()


def colorbar_labels(fig) -> list[str]:
    return [ax.get_ylabel() for ax in fig.axes if ax.get_label() == "<colorbar>"]


def test_simulation_figure_is_a_map_with_a_colour_bar(truth):
    fig = plot.simulation_figure(truth)
    assert_readable(fig)
    assert colorbar_labels(fig) == ["tension (kN)"]
    plt.close(fig)


def test_estimate_figure_has_a_difference_map_and_one_panel_per_point(est, truth):
    fig = plot.estimate_figure(est, truth)
    assert_readable(fig)
    assert colorbar_labels(fig) == ["tension (kN)", "estimate − actual (kN)"]
    points = plot.default_points(est)
    titles = [ax.get_title(loc="left") for ax in fig.axes]
    for p in points:  # each trajectory on its own panel, named
        assert sum(t.startswith(f"point {p} ") for t in titles) == 1, titles
    diff_ax = next(ax for ax in fig.axes if ax.get_title() == "estimate minus actual tension")
    mesh = diff_ax.collections[0]
    lo, hi = mesh.get_clim()
    assert lo == pytest.approx(-hi) and 0.3 < hi < 2.0  # 300 N noise: +-99.5 % near 0.8 kN
    expected = (est["tension"] - truth["tension"]).values / 1e3
    got = np.asarray(mesh.get_array()).reshape(expected.shape[1], expected.shape[0])
    order = np.argsort(est["position"].values, kind="stable")
    np.testing.assert_allclose(got, expected[:, order].T)
    plt.close(fig)


def test_a_perfect_estimate_maps_to_zero_on_a_symmetric_scale(truth):
    ax = plot.plot_tension_map(truth, truth=truth)
    mesh = ax.collections[0]
    assert np.all(np.asarray(mesh.get_array()) == 0)
    assert mesh.get_clim() == (-1.0, 1.0)
    plt.close(ax.figure)


def test_head_and_tail_stay_visible_when_equal(truth):
    axes = plot.plot_drives(truth)
    for ax in axes:
        head, tail = ax.get_lines()[:2]  # equal here (load sharing): one would hide the other
        np.testing.assert_allclose(head.get_ydata(), tail.get_ydata(), rtol=1e-3, atol=1e-6)
        # different width and dash: the tail, drawn on top, leaves the head showing
        assert head.get_linewidth() > 1.5 * tail.get_linewidth()
        assert head.get_linestyle() != tail.get_linestyle()
    plt.close(axes[0].figure)


def test_trajectories_differ_by_dash_and_the_actual_is_on_top(est, truth):
    ax = plot.plot_tension_trajectories(est, truth=truth)
    lines = [ln for ln in ax.get_lines() if ln.get_xdata().size]
    estimates = [ln for ln in lines if ln.get_color() != "k"]
    actual = [ln for ln in lines if ln.get_color() == "k"]
    assert len({ln.get_linestyle() for ln in estimates}) == len(estimates) == 4
    assert min(ln.get_zorder() for ln in actual) > max(ln.get_zorder() for ln in estimates)
    plt.close(ax.figure)


def test_the_plot_command_writes_readable_pngs(est, truth, tmp_path):
    est.to_netcdf(tmp_path / "est.nc")
    truth.to_netcdf(tmp_path / "run.nc")
    for args, name in ((["run.nc"], "sim.png"), (["est.nc", "--truth", "run.nc"], "est.png")):
        assert main(["plot", *[str(tmp_path / a) if a.endswith(".nc") else a for a in args],
                     "--out", str(tmp_path / name)]) == 0
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
