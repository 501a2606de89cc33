"""Sensor placement's figures (:mod:`chaintension.study.placement`): accuracy for the
number of sensors and the chosen layouts on the loop with the 1 sigma they leave.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import xarray as xr

__all__ = ["placement_curve_figure", "placement_layout_figure"]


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
