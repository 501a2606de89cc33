"""An estimate's figures: the RMS error along the loop against the truth in its band,
:func:`estimate_figure` (trajectories with their band, maps, the error), and the process
noise fitted to a record (:func:`tuning_figure`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import xarray as xr

from ..simulation.band import TRUTH_BAND, truth_in_band
from ..simulation.run import PAPER_STEADY_WINDOW, run_windows
from .series import default_points, plot_tension_map, plot_tension_trajectories

__all__ = ["steady_window", "plot_rms_along_loop", "estimate_figure", "tuning_figure"]


def steady_window(ds: xr.Dataset) -> tuple[float, float]:
    """The window a figure judges an estimate on by default: steady running after the
    configured ramp (:func:`chaintension.simulation.run.run_windows`), else the paper's."""
    return run_windows(ds).get("steady", PAPER_STEADY_WINDOW)


def _rms_on(ds: xr.Dataset, truth: xr.Dataset, window) -> np.ndarray:
    """RMS error at each point over ``window``, against the truth in its band (low-pass
    filtered at :data:`~chaintension.simulation.band.TRUTH_BAND`, zero-phase, as
    :func:`chaintension.study.rms_error` judges)."""
    sel = (ds["time"] >= window[0]) & (ds["time"] <= window[1])
    est = ds["tension"].where(sel, drop=True)
    act, _, _ = truth_in_band(truth, ds["contact_point"].values, est["time"].values,
                              TRUTH_BAND, margin=0.25)
    return np.sqrt(((est.values - act) ** 2).mean(axis=0))


def plot_rms_along_loop(ds: xr.Dataset, truth: xr.Dataset, ax=None, *,
                        window: tuple[float, float] | None = None,
                        baseline: xr.Dataset | None = None):
    """RMS estimation error (kN) against position along the loop over a time window
    (default :func:`steady_window`), with a baseline estimate's RMS when given."""
    import matplotlib.pyplot as plt

    if ax is None:
        ax = plt.figure(figsize=(7, 3)).add_subplot()
    window = steady_window(ds) if window is None else window
    sel = (ds["time"] >= window[0]) & (ds["time"] <= window[1])
    if not bool(sel.any()):  # a record shorter than the window: judge the whole of it
        t = ds["time"].values
        window = (float(t[0]), float(t[-1]))
        sel = ds["time"] >= window[0]
    rms = _rms_on(ds, truth, window) / 1e3
    ax.plot(ds["position"].values, rms, lw=1,
            label=f"RMS error ({ds.attrs.get('observer', 'estimate')})")
    if baseline is not None:
        ax.plot(baseline["position"].values, _rms_on(baseline, truth, window) / 1e3, lw=1,
                color="C3", label=f"RMS error ({baseline.attrs.get('observer', 'baseline')})")
    if "tension_std" in ds:
        ax.plot(ds["position"].values, ds["tension_std"].where(sel, drop=True).mean("time") / 1e3,
                lw=1, ls="--", label="mean 1 sigma")
    pts = [int(p) for p in ds["sensor_point"].values if p >= 0] if "sensor_point" in ds else []
    if pts:
        pos = truth["position"].sel(contact_point=pts).values
        ax.plot(pos, np.zeros(len(pos)), "k^", ms=6, label="tension sensors")
    ax.set_xlabel("position along loop (m)")
    ax.set_ylabel(f"error {window[0]:g}-{window[1]:g} s (kN)\n(truth below "
                  f"{TRUTH_BAND:g} Hz)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    return ax


def estimate_figure(ds: xr.Dataset, truth: xr.Dataset | None = None,
                    points: Sequence[int] | None = None, *,
                    window: tuple[float, float] | None = None,
                    baseline: xr.Dataset | None = None):
    """An estimate at a glance: estimated against actual tension at a few points, one panel
    each with its +-2 sigma band (the paper's Figure 14, apart so that no trajectory hides
    another); the estimate's tension map; with ``truth``, the map of estimate minus actual
    and the RMS error along the loop over ``window`` (default :func:`steady_window`),
    beside ``baseline``'s if given.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    if points is None:
        pts = default_points(ds.assign_coords(contact_point=np.arange(ds.sizes["contact_point"])))
        points = [int(ds["contact_point"].values[p]) for p in pts]
    points = list(points)
    traj_rows = max(1, (len(points) + 1) // 2)
    ratios = [1.0] * traj_rows + [1.4] + ([1.1] if truth is not None else [])
    fig = plt.figure(figsize=(12, 2.6 * traj_rows + 3.6 + (3.0 if truth is not None else 0)),
                     layout="constrained")
    grid = fig.add_gridspec(len(ratios), 2, height_ratios=ratios)
    first = None
    for k, p in enumerate(points):
        r, c = divmod(k, 2)
        span = grid[r, :] if len(points) == 1 else grid[r, c]
        ax = fig.add_subplot(span, sharex=first)
        first = first or ax
        plot_tension_trajectories(ds, [p], ax, truth=truth, band="tension_std")
        pos = float(ds["position"].sel(contact_point=p))
        ax.set_title(f"point {p} ({pos:.1f} m)", loc="left", fontsize="medium")
        if k:
            ax.get_legend().remove()

    row = traj_rows
    if truth is not None:
        plot_tension_map(ds, fig.add_subplot(grid[row, 0]), title="estimated tension")
        plot_tension_map(ds, fig.add_subplot(grid[row, 1]), truth=truth)
        plot_rms_along_loop(ds, truth, fig.add_subplot(grid[row + 1, :]), window=window,
                            baseline=baseline)
    else:
        plot_tension_map(ds, fig.add_subplot(grid[row, :]), title="estimated tension")
    obs = ds.attrs.get("observer", "")
    actual = " and actual (black)" if truth is not None else ""
    fig.suptitle(f"chaintension estimate ({obs}, I0 = {ds.attrs.get('I0', 1)}): estimated "
                 f"tension (colour, +-2 sigma band){actual}")
    return fig


def tuning_figure(tuning):
    """Mean NIS against the force noise scanned by
    :func:`chaintension.observe.tuning.tune_force_noise`, with the tuned value."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), layout="constrained")
    ax.loglog(tuning.forces, tuning.nis, "o-", lw=1, label="mean NIS of the tension channels")
    ax.axhline(1.0, color="k", lw=0.8, ls="--", label="consistent (NIS = 1)")
    ax.loglog([tuning.noise.force], [tuning.nis_tuned], "r*", ms=12,
              label=f"tuned: {tuning.noise.force:.3g} N/sqrt(Hz)")
    ax.set_xlabel("process force noise per element (N/sqrt(Hz))")
    ax.set_ylabel("mean normalised innovation squared")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize="small")
    ax.set_title("process noise fitted to the record")
    return fig
