"""The files of ``chaintension design``: the placement table, positions, figures, check.

``DIR/placement.csv`` (:data:`chaintension.study.placement.PLACEMENT_COLUMNS`),
``DIR/positions.csv`` (one row per chosen sensor: ``q, contact_point, position_m,
strand``), ``DIR/accuracy.png`` (worst and mean 1 sigma for ``q``, chosen and equal),
``DIR/layout.png`` (the chosen layouts on the unrolled loop and their 1 sigma),
``DIR/sigma.nc`` (1 sigma along the loop per layout and ``q``), ``DIR/check.csv`` with
``check.md`` (predicted against measured, when a check was run) and ``DIR/design.md``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .placement import PlacementResult
from .report import markdown_table

__all__ = ["positions_table", "write_placement"]


def positions_table(result: PlacementResult) -> pd.DataFrame:
    """One row per chosen sensor: ``q, contact_point, position_m, strand``."""
    where = {int(p): k for k, p in enumerate(result.contact_point)}
    rows = [{"q": q, "contact_point": p, "position_m": float(result.position[where[p]]),
             "strand": str(result.strand[where[p]])}
            for q, pts in enumerate(result.chosen, start=1) for p in pts]
    return pd.DataFrame(rows, columns=["q", "contact_point", "position_m", "strand"])


def write_placement(result: PlacementResult, out: str | Path, *,
                    check: pd.DataFrame | None = None, command: str = "",
                    title: str = "") -> Path:
    """Write the placement's files into ``out`` (created); return the ``design.md`` path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .. import plot

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = result.table
    table.to_csv(out / "placement.csv", index=False, float_format="%.8g")
    positions_table(result).to_csv(out / "positions.csv", index=False, float_format="%.3f")
    ds = result.to_xarray()
    ds.to_netcdf(out / "sigma.nc")
    ax = plot.placement_curve_figure(table)
    ax.figure.savefig(out / "accuracy.png", dpi=120)
    plt.close(ax.figure)
    fig = plot.placement_layout_figure(ds)
    fig.savefig(out / "layout.png", dpi=120)
    plt.close(fig)
    observer = ("nodal steady Kalman filter" if result.modes is None else
                f"modal steady Kalman filter, {result.modes} modes")
    lines = [f"# Sensor placement{': ' + title if title else ''}", ""]
    if command:
        lines += ["Made by", "", "```bash", command, "```", ""]
    lines += [f"Observer: {observer} ({result.n_states} states). Allowed positions: "
              f"{result.candidates.size} of {result.contact_point.size} contact points. "
              f"{result.solves} exact Riccati solves ({result.solve_s:.1f} s), "
              f"{result.screened} candidates screened; {result.wall_s:.1f} s in all.", "",
              "Predicted steady 1 sigma of the tension (N), worst point and mean over the "
              "loop, chosen against equal-interval layouts:", ""]
    wide = table.pivot(index="q", columns="layout", values=["worst_sigma_N", "mean_sigma_N"])
    wide.columns = [f"{v.removesuffix('_sigma_N')}_{k}" for v, k in wide.columns]
    wide = wide.reset_index()
    wide["worst_gain"] = 1 - wide["worst_chosen"] / wide["worst_equal"]
    lines += [markdown_table(wide.replace([np.inf], np.nan)), ""]
    none = wide.loc[~np.isfinite(wide["worst_chosen"]), "q"].tolist()
    if none:
        lines += [f"nan: q = {', '.join(map(str, none))}: no layout tried makes the model "
                  "detectable (the doubling Riccati solve does not converge).", ""]
    lines += ["![accuracy](accuracy.png)", "", "![layout](layout.png)", ""]
    if check is not None:
        check.to_csv(out / "check.csv", index=False, float_format="%.6g")
        md = markdown_table(check)
        (out / "check.md").write_text(md + "\n", encoding="utf-8")
        lines += ["Predicted 1 sigma against the RMS error measured on simulated truths "
                  "(chosen layouts):", "", md, ""]
    path = out / "design.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path
