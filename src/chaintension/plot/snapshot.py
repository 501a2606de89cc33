"""The chain at one instant: the loop coloured by link tension (:func:`plot_loop`, from a
result or a plant's snapshot) and the live page's face view as a static figure
(:func:`face_figure`).
"""

from __future__ import annotations

import numpy as np
import xarray as xr

__all__ = ["plot_loop", "face_figure"]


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

    from ..errors import DataError, plain

    if ax is None:
        ax = plt.figure(figsize=(11, 3.2), layout="constrained").add_subplot()
    title = ""
    sprockets = None
    if isinstance(data, xr.Dataset):
        from ..config import config_from_toml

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

    from ..config import config_from_toml
    from ..model.face import FACE_STRANDS, face_distance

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
