"""The run's series: tension over time and loop position (a heat map, the paper's 3-D
surface), tension against time at a few contact points, the drives' torque and speed, and
:func:`simulation_figure` that puts them together.

Every ``plot_*`` function takes a result :class:`xarray.Dataset` (the layout of
:mod:`chaintension.simulation.run`), draws on ``ax`` (created when ``None``) and returns it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import xarray as xr

__all__ = ["default_points", "plot_tension_map", "plot_tension_surface",
           "plot_tension_trajectories", "plot_drives", "simulation_figure"]


def default_points(ds: xr.Dataset, count: int = 4) -> list[int]:
    """A few contact points spread over the loop: both strands, away from the sprockets."""
    n = ds.sizes["contact_point"]
    ns = (n - 2) // 2
    picks = [ns // 4, (3 * ns) // 4, ns + 1 + ns // 4, ns + 1 + (3 * ns) // 4][:count]
    return sorted(set(int(p) for p in picks))


def _decimate(size: int, limit: int) -> np.ndarray:
    return np.unique(np.linspace(0, size - 1, min(size, limit)).astype(int))


#: Line styles cycled over the trajectories of one axes, so that crossing or overlapping
#: lines stay apart by more than their colour.
_STYLES = ("-", "--", "-.", ":")


def _strand_bands(ds: xr.Dataset, ax, positions: np.ndarray) -> None:
    """Thin lines between the strands of a map (position on y) and the strands' names."""
    if "strand" not in ds.coords and "strand" not in ds:
        return
    strand = ds["strand"].values.astype(str)
    edges = np.flatnonzero(strand[1:] != strand[:-1]) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [strand.size]])
    for k in edges:
        ax.axhline((positions[k - 1] + positions[k]) / 2, color="w", lw=0.8, ls="--")
    for a, b in zip(starts, ends):
        if b - a < 2:
            continue
        ax.text(0.005, (positions[a] + positions[b - 1]) / 2, f"{strand[a]} strand",
                transform=ax.get_yaxis_transform(), va="center", ha="left", fontsize=8,
                bbox={"facecolor": "w", "alpha": 0.6, "lw": 0, "pad": 1.5})


def plot_tension_map(ds: xr.Dataset, ax=None, *, truth: xr.Dataset | None = None,
                     var: str = "tension", max_times: int = 1500, max_points: int = 1500,
                     limits: tuple[float, float] | None = None, cmap: str | None = None,
                     title: str | None = None, colorbar: bool = True):
    """Heat map of tension over time (x) and position along the loop (y) with a colour bar;
    with ``truth``, the difference estimate minus actual on a zero-centred diverging scale.

    An engineer reads levels off a map and its colour bar, where a 3-D surface
    (:func:`plot_tension_surface`) hides one side behind the other. The strands are
    separated by dashed lines and named.

    Parameters
    ----------
    ds : xarray.Dataset
        With ``var(time, contact_point)`` in N and the ``position`` coordinate (m).
    ax : matplotlib.axes.Axes, optional
    truth : xarray.Dataset, optional
        A simulation at (at least) ``ds``'s contact points: draw ``ds - truth`` (interpolated
        to ``ds``'s times), in kN, on ``RdBu_r`` with limits +- the 99.5th percentile of
        the absolute difference (colour bar extended where values are beyond).
    var : str
    max_times, max_points : int
        At most this many columns and rows are drawn (evenly decimated).
    limits : (float, float), optional, kN
        Colour limits (e.g. shared between panels); default the data's range (or the
        symmetric percentile of a difference).
    cmap : str, optional
        Default ``viridis`` (tension) or ``RdBu_r`` (difference).
    title : str, optional
    colorbar : bool

    Returns
    -------
    matplotlib.axes.Axes
    """
    import matplotlib.pyplot as plt

    if ax is None:
        ax = plt.figure(figsize=(8, 4.5), layout="constrained").add_subplot()
    ti = _decimate(ds.sizes["time"], max_times)
    pi = _decimate(ds.sizes["contact_point"], max_points)
    t = ds["time"].values[ti]
    x = ds["position"].values[pi]
    z = ds[var].values[np.ix_(ti, pi)] / 1e3
    extend = "neither"
    if truth is not None:
        act = _truth_on(ds, truth).values[np.ix_(ti, pi)] / 1e3
        z = z - act
        if limits is None:
            finite = np.abs(z[np.isfinite(z)])
            top = float(np.percentile(finite, 99.5)) if finite.size else 1.0
            top = top if top > 0 else 1.0
            limits = (-top, top)
            extend = "both" if finite.size and finite.max() > top else "neither"
        cmap = cmap or "RdBu_r"
        label = "estimate − actual (kN)"
    else:
        cmap = cmap or "viridis"
        label = "tension (kN)"
    vmin, vmax = limits if limits is not None else (None, None)
    order = np.argsort(x, kind="stable")
    mesh = ax.pcolormesh(t, x[order], z[:, order].T, shading="nearest", cmap=cmap,
                         vmin=vmin, vmax=vmax, rasterized=True)
    _strand_bands(ds.isel(contact_point=pi[order]), ax, x[order])
    ax.set_xlabel("time (s)")
    ax.set_ylabel("position along loop (m)")
    if colorbar:
        ax.figure.colorbar(mesh, ax=ax, label=label, extend=extend)
    ax.set_title(title or ("estimate minus actual tension" if truth is not None
                           else f"{var} over time and loop position"))
    return ax


def plot_tension_surface(ds: xr.Dataset, ax=None, *, var: str = "tension",
                         max_times: int = 300, max_points: int = 300, cmap: str = "viridis",
                         title: str | None = None):
    """3D surface of tension over time and position along the loop (paper's Figure 13).

    For reading values, :func:`plot_tension_map` (a heat map with a colour bar) is the
    figure the commands draw; this one reproduces the paper's view.

    Parameters
    ----------
    ds : xarray.Dataset
        With ``var(time, contact_point)`` in N and the ``position`` coordinate.
    ax : mpl_toolkits.mplot3d.Axes3D, optional
    max_times, max_points : int
        The surface is drawn on at most this many rows and columns (decimated evenly).
    """
    import matplotlib.pyplot as plt

    if ax is None:
        ax = plt.figure(figsize=(7, 5)).add_subplot(projection="3d")
    ti = _decimate(ds.sizes["time"], max_times)
    pi = _decimate(ds.sizes["contact_point"], max_points)
    t = ds["time"].values[ti]
    x = ds["position"].values[pi]
    z = ds[var].values[np.ix_(ti, pi)] / 1e3
    tt, xx = np.meshgrid(t, x, indexing="ij")
    ax.plot_surface(tt, xx, z, cmap=cmap, linewidth=0, antialiased=False, rcount=len(ti),
                    ccount=len(pi))
    ax.set_xlabel("time (s)")
    ax.set_ylabel("position along loop (m)")
    ax.set_zlabel("tension (kN)")
    ax.set_box_aspect(None, zoom=0.88)  # room for the z label beside the next column
    ax.set_title(title or f"{var} over time and loop position")
    return ax


def plot_tension_trajectories(ds: xr.Dataset, points: Sequence[int] | None = None, ax=None,
                              *, truth: xr.Dataset | None = None, band: str | None = None):
    """Tension against time at a few contact points (paper's Figure 14).

    Parameters
    ----------
    ds : xarray.Dataset
    points : sequence of int, optional
        Contact points to draw (default :func:`default_points`).
    truth : xarray.Dataset, optional
        Actual tension to draw beside ``ds`` (dashed black).
    band : str, optional
        Name of a ``(time, contact_point)`` 1-sigma variable drawn as a +-2 sigma band.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        ax = plt.figure(figsize=(7, 4)).add_subplot()
    points = default_points(ds) if points is None else list(points)
    t = ds["time"].values
    for j, p in enumerate(points):
        y = ds["tension"].sel(contact_point=p).values / 1e3
        pos = float(ds["position"].sel(contact_point=p))
        # each point its own colour and dash: lines that cross or meet stay apart
        line, = ax.plot(t, y, lw=1.2, color=f"C{j}", ls=_STYLES[j % len(_STYLES)],
                        alpha=0.75 if truth is not None else 1.0,
                        label=f"point {p} ({pos:.1f} m)")
        if band is not None and band in ds:
            s = 2 * ds[band].sel(contact_point=p).values / 1e3
            ax.fill_between(t, y - s, y + s, color=line.get_color(), alpha=0.2, lw=0)
        if truth is not None:  # the actual on top: a noisy estimate would hide it
            ax.plot(truth["time"].values, truth["tension"].sel(contact_point=p).values / 1e3,
                    color="k", lw=1.0, zorder=3)
    if truth is not None:
        ax.plot([], [], color="k", lw=1.0, label="actual")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("tension (kN)")
    ax.legend(fontsize="small", loc="best")
    ax.grid(alpha=0.3)
    return ax


def plot_drives(ds: xr.Dataset, axes=None):
    """Drive torque per strand (N m) and sprocket speed (rad/s) against time; two axes."""
    import matplotlib.pyplot as plt

    if axes is None:
        _, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    t = ds["time"].values
    # head wide and solid under tail narrow and dashed: equal drives (load sharing, one
    # speed) would otherwise draw one line over the other
    styles = ({"lw": 2.4, "ls": "-", "alpha": 0.6}, {"lw": 1.1, "ls": "--"})
    for k, d in enumerate(ds["drive"].values):
        style = styles[min(k, 1)]
        axes[0].plot(t, ds["torque"].sel(drive=d).values / 1e3, color=f"C{k}", label=str(d),
                     **style)
        axes[1].plot(t, ds["speed"].sel(drive=d).values, color=f"C{k}", label=str(d),
                     **style)
    axes[0].set_ylabel("torque per strand (kN m)")
    axes[1].set_ylabel("sprocket speed (rad/s)")
    axes[1].set_xlabel("time (s)")
    for a in axes:
        a.grid(alpha=0.3)
        a.legend(fontsize="small")
    return axes


def simulation_figure(ds: xr.Dataset, points: Sequence[int] | None = None):
    """One figure: tension map, trajectories at a few points, torque and speed."""
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(13, 8), layout="constrained")
    grid = fig.add_gridspec(3, 2, width_ratios=[1.2, 1])
    plot_tension_map(ds, fig.add_subplot(grid[:, 0]))
    plot_tension_trajectories(ds, points, fig.add_subplot(grid[0, 1]))
    ax_t = fig.add_subplot(grid[1, 1])
    ax_s = fig.add_subplot(grid[2, 1], sharex=ax_t)
    plot_drives(ds, [ax_t, ax_s])
    name = ds.attrs.get("plant", "")
    fig.suptitle(f"chaintension simulation ({name} plant, {ds.sizes['contact_point']} contact "
                 "points)")
    return fig


def _truth_on(ds: xr.Dataset, truth: xr.Dataset) -> xr.DataArray:
    """Truth tension at the estimate's times and contact points."""
    tt = truth["tension"].sel(contact_point=ds["contact_point"].values)
    return tt.interp(time=ds["time"].values)
