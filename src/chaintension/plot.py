"""Figures (a leaf: the library imports without matplotlib; only this module needs it).

Every ``plot_*`` function takes a result :class:`xarray.Dataset` (the layout of
:mod:`chaintension.simulation.run`), draws on ``ax`` (created when ``None``) and returns it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import xarray as xr

from .simulation.band import TRUTH_BAND, truth_in_band
from .simulation.run import PAPER_STEADY_WINDOW, run_windows

__all__ = ["default_points", "plot_tension_map", "plot_tension_surface",
           "plot_tension_trajectories",
           "plot_drives", "plot_rms_along_loop", "simulation_figure", "estimate_figure",
           "face_figure", "plot_loop", "placement_curve_figure", "placement_layout_figure",
           "steady_window"]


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


def _ideal_loop_xy(s: np.ndarray, length: float, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Points at distance ``s`` (m) along the ideal loop from the head's departure point:
    return strand at ``y = -radius`` (head at ``x = 0`` to tail at ``x = length``), the tail
    half circle, the carrying strand at ``y = +radius`` back to the head, the head half circle."""
    wrap = np.pi * radius
    s = np.mod(s, 2 * length + 2 * wrap)
    x = np.empty_like(s)
    y = np.empty_like(s)
    a = s < length
    b = (s >= length) & (s < length + wrap)
    c = (s >= length + wrap) & (s < 2 * length + wrap)
    d = s >= 2 * length + wrap
    x[a], y[a] = s[a], -radius
    th = (s[b] - length) / radius - np.pi / 2
    x[b], y[b] = length + radius * np.cos(th), radius * np.sin(th)
    x[c], y[c] = length - (s[c] - length - wrap), radius
    th = (s[d] - 2 * length - wrap) / radius + np.pi / 2
    x[d], y[d] = radius * np.cos(th), radius * np.sin(th)
    return x, y


def plot_loop(data, ax=None, *, time: float | None = None, cmap: str = "viridis",
              vmin: float | None = None, vmax: float | None = None, colorbar: bool = True):
    """The chain loop at one instant, coloured by link tension (kN).

    Parameters
    ----------
    data : xarray.Dataset or dict
        A result (the layout of :mod:`chaintension.simulation.run`, with its ``config``
        attribute): the contact points are drawn on the ideal loop (straight strands,
        half circles of the effective radius ``R = z pitch / pi``) at their ``position``,
        coloured by ``tension`` at ``time``. Or a snapshot of the prototype plant
        (:meth:`chaintension.simulation.plants.prototype.PrototypePlant.loop_snapshot`):
        ``x``, ``y`` joint positions (m, shape (N,)) and ``tension`` of link ``i`` (joint ``i`` to
        ``i + 1``, N), optionally ``sprockets`` (drawn as their pocket polygons).
    ax : matplotlib.axes.Axes, optional
    time : float, optional, s
        For a dataset: the instant (nearest sample; default the last).
    cmap, vmin, vmax : colour map and its limits (kN; default the data's range)
    colorbar : bool
        Add a colour bar.

    Returns
    -------
    matplotlib.axes.Axes

    Raises
    ------
    DataError
        If a dataset has no ``config`` attribute or ``time`` is outside it, or a snapshot
        misses ``x``, ``y`` or ``tension`` or their shapes differ.
    """
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    from .errors import DataError, plain

    if ax is None:
        ax = plt.figure(figsize=(11, 3.2), layout="constrained").add_subplot()
    title = ""
    sprockets = None
    if isinstance(data, xr.Dataset):
        from .config import config_from_toml

        if "config" not in data.attrs:
            raise DataError("plot_loop: the dataset has no 'config' attribute (geometry unknown)")
        cfg = config_from_toml(data.attrs["config"])
        t = data["time"].values
        ti = t.size - 1 if time is None else int(np.argmin(np.abs(t - time)))
        if time is not None and not (t[0] - 1e-9 <= time <= t[-1] + 1e-9):
            raise DataError(f"plot_loop: time = {plain(time)} s is outside the result "
                            f"({t[0]:g}..{t[-1]:g} s)")
        radius = cfg.sprocket_head.pockets * cfg.chain.pitch / np.pi
        length = cfg.links_per_strand * cfg.chain.pitch
        pos = data["position"].values
        tension = data["tension"].values[ti]
        order = np.argsort(pos)
        x, y = _ideal_loop_xy(pos[order], length, radius)
        tension = tension[order]
        title = f"t = {t[ti]:.3f} s"
    else:
        try:
            x, y = np.asarray(data["x"], float), np.asarray(data["y"], float)
            tension = np.asarray(data["tension"], float)
        except (KeyError, TypeError, IndexError):
            raise DataError("plot_loop: expected a result dataset or a dict with 'x', 'y' "
                            "and 'tension'") from None
        if not (x.ndim == 1 and x.shape == y.shape == tension.shape):
            raise DataError(f"plot_loop: x, y, tension must have one shape (N,), got "
                            f"{x.shape}, {y.shape}, {tension.shape}")
        sprockets = data.get("sprockets") if isinstance(data, dict) else None
    pts = np.stack([x, y], 1)
    segs = np.stack([pts, np.roll(pts, -1, 0)], 1)
    kn = tension / 1e3
    lc = LineCollection(segs, cmap=cmap, linewidths=2.5)
    lc.set_array(kn)
    lc.set_clim(kn.min() if vmin is None else vmin, kn.max() if vmax is None else vmax)
    ax.add_collection(lc)
    ax.plot(x, y, "k.", ms=1.5)
    if sprockets is not None:
        z = int(sprockets["pockets"])
        for (cx, cy), phi in zip(sprockets["centre"], sprockets["angle"]):
            ang = phi + np.pi / (2 * z) + np.arange(2 * z + 1) * np.pi / z
            ax.plot(cx + sprockets["radius"] * np.cos(ang), cy + sprockets["radius"] * np.sin(ang),
                    color="0.5", lw=0.8)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x (m), head at 0")
    ax.set_ylabel("y (m)")
    if title:
        ax.set_title(title)
    if colorbar:
        ax.figure.colorbar(lc, ax=ax, label="tension (kN)", shrink=0.8)
    return ax


def placement_curve_figure(table, ax=None):
    """Accuracy for the number of sensors: worst and mean predicted 1 sigma (kN) against
    ``q``, for the chosen and the equal-interval layouts.

    Parameters
    ----------
    table : pandas.DataFrame
        ``placement.csv``: columns ``q``, ``layout`` (``chosen`` or ``equal``),
        ``worst_sigma_N``, ``mean_sigma_N`` (infinite where a layout is not detectable).
    ax : matplotlib.axes.Axes, optional

    Returns
    -------
    matplotlib.axes.Axes
    """
    import matplotlib.pyplot as plt

    if ax is None:
        ax = plt.figure(figsize=(6.5, 4.2), layout="constrained").add_subplot()
    style = {"chosen": ("C0", "o"), "equal": ("C1", "s")}
    for name, (color, marker) in style.items():
        part = table[table["layout"] == name].sort_values("q")
        ok = np.isfinite(part["worst_sigma_N"].to_numpy(float))
        q = part["q"].to_numpy()[ok]
        ax.plot(q, part["worst_sigma_N"].to_numpy(float)[ok] / 1e3, "-", color=color,
                marker=marker, label=f"{name}: worst point")
        ax.plot(q, part["mean_sigma_N"].to_numpy(float)[ok] / 1e3, "--", color=color,
                marker=marker, mfc="none", label=f"{name}: mean over the loop")
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("tension sensors q")
    ax.set_ylabel("predicted 1 sigma of the tension (kN)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    ax.set_title("accuracy for the number of sensors (steady Kalman filter)")
    return ax


def placement_layout_figure(ds: xr.Dataset, *, qs: Sequence[int] | None = None):
    """The chosen layouts on the (unrolled) loop and the 1 sigma they leave.

    Parameters
    ----------
    ds : xarray.Dataset
        :meth:`chaintension.study.placement.PlacementResult.to_xarray`:
        ``sigma(layout, q, contact_point)`` N with ``position`` (m), the layouts in the
        ``chosen`` attribute and ``loop_length_m``.
    qs : sequence of int, optional
        The ``q`` whose 1 sigma is drawn (default: three spread over the range).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    pos = ds["position"].values
    cp = ds["contact_point"].values
    where = {int(p): float(x) for p, x in zip(cp, pos)}
    layouts = [[int(p) for p in part.split()] for part in ds.attrs["chosen"].split(";")]
    q_all = ds["q"].values
    if qs is None:
        qs = sorted({int(q_all[len(q_all) // 3]), int(q_all[(2 * len(q_all)) // 3]),
                     int(q_all[-1])})
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True,
                                      layout="constrained", height_ratios=[1, 1.3])
    order = np.argsort(pos)
    for k, q in enumerate(qs):
        for name, ls in (("chosen", "-"), ("equal", ":")):
            sig = ds["sigma"].sel(layout=name, q=q).values
            top.plot(pos[order], sig[order] / 1e3, ls, color=f"C{k}", lw=1,
                     label=f"q = {q}, {name}")
    top.set_ylabel("predicted 1 sigma (kN)")
    top.grid(alpha=0.3)
    top.legend(fontsize="x-small", ncol=len(qs))
    for q, pts in zip(q_all, layouts):
        xs = [where[p] for p in pts]
        bottom.plot(xs, np.full(len(xs), q), "o", color="C0", ms=4)
    # strands: the return strand starts at the head, the carrying strand after the tail wrap
    strand = ds["strand"].values if "strand" in ds else None
    if strand is not None:
        tail = float(pos[strand == "carrying"].min())
        for ax in (top, bottom):
            ax.axvline(tail, color="0.5", lw=0.8)
        bottom.text(0.01, 1.01, "return strand (head to tail)", transform=bottom.transAxes,
                    fontsize="small", va="bottom")
        bottom.text(tail, q_all[-1] + 0.9, " carrying strand (tail to head)",
                    fontsize="small", va="bottom")
    bottom.set_xlim(0, float(ds.attrs["loop_length_m"]))
    bottom.set_ylim(0.3, q_all[-1] + 1.6)
    bottom.set_xlabel("position along the loop from the head (m)")
    bottom.set_ylabel("q (chosen sensors)")
    bottom.grid(alpha=0.3)
    fig.suptitle("chosen tension sensor layouts")
    return fig


def face_figure(ds: xr.Dataset, *, time: float | None = None):
    """The live page's face view as a static figure for reports.

    Tension along the face (distance from the head) for the carrying and the return strand,
    the +-2 sigma band where the file has ``tension_std``, the warning and alarm levels of
    the configuration's ``[monitor]`` section, the maximum marked with its value and
    position, and the tension sensors where they sit (grey when flagged faulty); a second
    axis in % of the breaking force.

    Parameters
    ----------
    ds : xarray.Dataset
        A simulation or an estimate (with its ``config`` attribute for the levels).
    time : float, optional, s
        The sample drawn (the nearest); default the last.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    from .config import config_from_toml
    from .model.face import FACE_STRANDS, face_distance

    ti = -1 if time is None else int(np.argmin(np.abs(ds["time"].values - time)))
    t_shown = float(ds["time"].values[ti])
    face = face_distance(ds["position"].values, ds["strand"].values)
    strand = ds["strand"].values.astype(str)
    ten = ds["tension"].values[ti] / 1e3
    std = ds["tension_std"].values[ti] / 1e3 if "tension_std" in ds else None
    cfg = config_from_toml(ds.attrs["config"]) if "config" in ds.attrs else None
    bf = cfg.chain.breaking_force / 1e3 if cfg is not None else None
    j = int(np.nanargmax(ten))
    fig, axes = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True, layout="constrained")
    faulty = {}
    if "sensor_fault" in ds and "sensor_point" in ds:
        faulty = {int(p): bool(f) for p, f in zip(ds["sensor_point"].values,
                                                  ds["sensor_fault"].values) if p >= 0}
    points = ds["contact_point"].values
    for ax, name in zip(axes, FACE_STRANDS):
        on = np.flatnonzero(strand == name)
        on = on[np.argsort(face[on])]
        ax.plot(face[on], ten[on], color="C0", lw=1.8, label="tension")
        if std is not None:
            ax.fill_between(face[on], ten[on] - 2 * std[on], ten[on] + 2 * std[on],
                            color="C0", alpha=0.18, lw=0, label="±2σ")
        if cfg is not None:
            top = float(np.nanmax(ten[on] + (2 * std[on] if std is not None else 0.0)))
            off = []
            for share, colour, label in ((cfg.monitor.over_tension_warning, "C1", "warning"),
                                         (cfg.monitor.over_tension_alarm, "C3", "alarm")):
                if share * bf <= 1.3 * top:  # a level far above the chain would flatten it
                    ax.axhline(share * bf, color=colour, ls="--", lw=1,
                               label=f"{label} {100 * share:g} % of breaking")
                else:
                    off.append(f"{label} {share * bf:.0f} kN")
            if off:
                ax.text(0.01, 0.97, "above the scale: " + ", ".join(off), va="top",
                        transform=ax.transAxes, fontsize=8, color="0.35")
        sens = [k for k in on if int(points[k]) in faulty]
        for bad, colour, label in ((False, "C2", "sensors"), (True, "0.6", "faulty sensors")):
            pick = [k for k in sens if faulty[int(points[k])] == bad]
            if pick:
                ax.plot(face[pick], ten[pick], "o", color=colour, ms=6, label=label, zorder=3)
        if strand[j] == name:
            ax.plot(face[j], ten[j], "o", ms=10, mfc="#ffca28", mec="k", zorder=4,
                    label="maximum")
            ax.annotate(f"max {ten[j]:.1f} kN at {face[j]:.1f} m", (face[j], ten[j]),
                        textcoords="offset points", xytext=(8, 8))
        ax.set_title(f"{name} strand", loc="left")
        ax.set_ylabel("tension, kN")
        ax.grid(alpha=0.3)
        if bf:
            sec = ax.secondary_yaxis("right", functions=(lambda v, b=bf: 100 * v / b,
                                                         lambda p, b=bf: p * b / 100))
            sec.set_ylabel("% of breaking force")
    axes[0].legend(loc="upper right", fontsize=8, ncols=3)
    axes[-1].set_xlabel("distance from the head along the face, m")
    fig.suptitle(f"{ds.attrs.get('title', 'tension')} at t = {t_shown:.2f} s "
                 f"(head at 0, tail at {face.max():.1f} m)")
    return fig
