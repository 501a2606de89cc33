"""The study's report: table (CSV and Markdown), figures, and what they say (a leaf).

:func:`write_report` writes into a folder:

- ``table.csv``, ``table.md``: one row per ``I0`` and reduction;
- ``maps.png`` (the paper's Figure 13 as heat maps, with estimate minus actual),
  ``trajectories.png`` (Figure 14), ``rms_cost.png`` (Figure 15), ``drives.png`` (torque
  and sprocket speed);
- ``report.md``: the figures, the table and statements computed from them, including where
  the result differs from the paper's qualitative claims;
- ``truth.nc``: the truth simulation.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..io.ncappend import write_netcdf
from ..io.output import check_folder, write_atomic, write_figure
from ..simulation.band import TRUTH_BAND
from .paper import BIAS_WITHIN, StudyResult

__all__ = ["write_report", "markdown_table", "findings"]

_MONO = {True: "growing monotonically with I0, as the paper says",
         False: "not monotonic in I0, unlike the paper"}

#: Below this 2-sigma coverage a row's band is called too narrow (a Gaussian error: 0.954).
COVERAGE_LOW = 0.9


def _trend(a: float, b: float) -> str:
    return "falls" if b < a else "rises" if b > a else "stays"


def _i0_list(values) -> str:
    return ", ".join(str(int(v)) for v in values)


def markdown_table(df: pd.DataFrame, *, floatfmt: str = ".4g") -> str:
    """A GitHub Markdown table of a DataFrame (no extra dependency)."""
    head = "| " + " | ".join(df.columns) + " |"
    sep = "|" + "|".join("---" for _ in df.columns) + "|"
    lines = [head, sep]
    for _, row in df.iterrows():
        cells = [format(v, floatfmt) if isinstance(v, (float, np.floating)) else str(v)
                 for v in row]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _strand_slopes(result: StudyResult) -> dict[str, float]:
    truth = result.truth
    w = result.settings.window
    mean = truth["tension"].sel(time=slice(*w)).mean("time")
    out = {}
    for strand in ("return", "carrying"):
        sel = mean.where(truth["strand"] == strand, drop=True)
        pos = sel["position"].values
        out[strand] = float(np.polyfit(pos, sel.values, 1)[0])  # N/m
    return out


def findings(result: StudyResult) -> list[str]:
    """Statements the numbers support, each checked against the paper's claim; every
    number and every direction in a sentence comes from :attr:`StudyResult.table`."""
    tab = result.table
    lines = [f"Lumping factors studied: I0 = {_i0_list(sorted(tab['I0'].unique()))}."]
    slopes = _strand_slopes(result)
    rising = all(v > 0 for v in slopes.values())
    lines.append(
        f"Tension rises along both strands in the direction of travel "
        f"({'as the paper says' if rising else 'NOT as the paper says'}): mean slope "
        f"{slopes['return']:.1f} N/m on the return strand and {slopes['carrying']:.1f} N/m on "
        "the carrying strand over the steady window; it drops across each driven sprocket.")
    for method in tab["method"].unique():
        t = tab[tab["method"] == method].sort_values("I0")
        rms = t["rms_N"].to_numpy()
        i0 = t["I0"].to_numpy()
        mono = bool(np.all(np.diff(rms) >= 0))
        lines.append(
            f"{method}: RMS error over all links goes from {rms[0]:.0f} N at I0 = {i0[0]} to "
            f"{rms[-1]:.0f} N at I0 = {i0[-1]} "
            f"({_MONO[mono]}"
            f"; largest {rms.max():.0f} N at I0 = {i0[int(np.argmax(rms))]}).")
        cost = t["run_s_per_sim_s"].to_numpy()
        design = t["design_s"].to_numpy()
        flagged = t[t["faults_flagged"] > 0]
        why = ""
        if cost[-1] >= cost[0] and len(flagged) and not method.startswith("cal-"):
            why = (f"; the fault monitor flagged channels at I0 = {_i0_list(flagged['I0'])}, "
                   "where the estimator leaves its vectorised path for the sample-by-sample "
                   "one")
        lines.append(
            f"{method}: estimation cost {_trend(*np.round(cost[[0, -1]], 3))} from "
            f"{cost[0]:.3f} to {cost[-1]:.3f} s per simulated second and design time "
            f"{_trend(*np.round(design[[0, -1]], 3))} from {design[0]:.3f} s to "
            f"{design[-1]:.3f} s "
            f"from I0 = {i0[0]} to {i0[-1]} (one timing per row, not repeated: differences of "
            f"a few ms are not a trend){why}.")
        monitor = ("its sensor check" if method.startswith("cal-")
                   else "the fault monitor")
        if len(flagged):
            text = (f"{method}: {monitor} flags a channel of the healthy record (a false flag) "
                    f"at I0 = {_i0_list(flagged['I0'])}: "
                    + ", ".join(str(int(n)) for n in flagged["faults_flagged"]))
        else:
            text = f"{method}: {monitor} flags no channel of the healthy record at any I0"
        found = t[t["bias_found"] >= 0] if "bias_found" in t else t.iloc[:0]
        if len(found) and result.settings.bias is not None:
            f, q = found["bias_found"].to_numpy(), found["q"].to_numpy()
            full = found[f == q]
            text += (f"; a {result.settings.bias:g} N bias on one tension sensor is flagged "
                     f"within {BIAS_WITHIN:g} s on ")
            if f.min() == f.max():
                text += f"{f.min()} of the {q.max()} sensors at every I0"
            else:
                text += (f"{f.min()} to {f.max()} of the {q.max()} sensors, on every one at "
                         + (f"I0 = {_i0_list(full['I0'])}" if len(full) else "no I0"))
        lines.append(text + ".")
        cover = t["coverage_2sigma"].to_numpy()
        low = t[t["coverage_2sigma"] < COVERAGE_LOW]
        text = (f"{method}: 2-sigma coverage {np.nanmin(cover):.2f} to {np.nanmax(cover):.2f} "
                "over all links and times")
        if len(low):
            text += (f"; below {COVERAGE_LOW:.2f} (the band too narrow for the error) at "
                     f"I0 = {_i0_list(low['I0'])}: "
                     + ", ".join(f"{c:.2f}" for c in low["coverage_2sigma"]))
        lines.append(text + ".")
        if "skill" in t:
            skill = t["skill"].to_numpy()
            better = t[t["skill"] > 0]
            worse = t[t["skill"] <= 0]
            text = (f"{method} against the model-free baseline (steady profile plus "
                    f"interpolation between the same sensors): skill 1 - RMS/RMS_baseline "
                    f"{skill.min():.2f} to {skill.max():.2f}; ")
            if len(worse) == 0:
                text += "the observer beats the baseline at every I0"
            elif len(better) == 0:
                text += ("the baseline beats the observer at every I0: the model adds no "
                         "information here")
            else:
                text += (f"the observer beats it at I0 = {_i0_list(better['I0'])} and not at "
                         f"I0 = {_i0_list(worse['I0'])}")
            n_pts = int(result.truth.sizes["contact_point"])
            wins = t["baseline_wins"].to_numpy()
            at = (f"{wins.min()}" if wins.min() == wins.max()
                  else f"{wins.min()} to {wins.max()}")
            lines.append(text + f"; the baseline is better at {at} of {n_pts} contact "
                         "points.")
    if {"lumped", "modal"} <= set(tab["method"]):
        wins = []
        for i0, grp in tab.groupby("I0"):
            r = grp.set_index("method")["rms_N"]
            if i0 == 1:
                continue
            best = "modal" if r["modal"] < r["lumped"] else "lumped"
            wins.append(f"I0 = {i0}: {best} ({r['lumped']:.0f} vs {r['modal']:.0f} N)")
        if wins:
            lines.append("At equal order, the better reduction (lumped vs modal RMS): "
                         + "; ".join(wins) + ".")
    mean_t = float(result.truth["tension"].sel(time=slice(*result.settings.window)).mean())
    lines.append(f"Every observer stays within {100 * tab['rms_N'].max() / mean_t:.2f} % RMS of "
                 f"the mean tension ({mean_t / 1e3:.1f} kN).")
    return lines


def _figures(result: StudyResult, out: Path) -> dict[str, str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plot import plot_drives, plot_tension_map

    files = {}
    i0s = list(result.settings.I0s)
    method = result.settings.methods[0]
    truth = result.truth
    # Figure 13 as maps: the actual tension, then per I0 the estimate and estimate - actual
    # (heat maps with colour bars: the paper's 3-D surfaces hide one strand behind the other)
    cols = 4
    rows = int(np.ceil((len(i0s) + 1) / cols))
    t_kn = truth["tension"].values / 1e3
    limits = (float(np.nanmin(t_kn)), float(np.nanmax(t_kn)))
    fig = plt.figure(figsize=(4.4 * cols, 3.3 * rows * 2), layout="constrained")
    ax = fig.add_subplot(2 * rows, cols, 1)
    plot_tension_map(truth, ax, limits=limits, title="actual")
    for k, i0 in enumerate(i0s, start=2):
        est = result.estimates[(i0, method)]
        plot_tension_map(est, fig.add_subplot(2 * rows, cols, k), limits=limits,
                         title=f"estimated, I0 = {i0} ({method})")
        plot_tension_map(est, fig.add_subplot(2 * rows, cols, rows * cols + k), truth=truth,
                         title=f"estimate - actual, I0 = {i0}")
    diffs = [ax.collections[0] for ax in fig.axes if ax.get_title().startswith("estimate -")]
    top = max(abs(m.get_clim()[1]) for m in diffs)
    for m in diffs:  # one scale for every I0: the panels compare
        m.set_clim(-top, top)
    write_figure(fig, out / "maps.png", dpi=90)
    plt.close(fig)
    files["maps"] = "maps.png"

    # Figure 14: trajectories, one row per point and one column per I0 (apart: points of
    # equal tension would hide each other), the actual drawn over the estimate
    n = truth.sizes["contact_point"]
    ns = (n - 2) // 2
    pts = [ns // 2, ns + 1 + ns // 2, n - 1]
    fig, axes = plt.subplots(len(pts), len(i0s), figsize=(4.4 * len(i0s), 2.4 * len(pts)),
                             layout="constrained", squeeze=False, sharex=True, sharey="row")
    t = truth["time"].values
    for k, i0 in enumerate(i0s):
        est = result.estimates[(i0, method)]
        for j, p in enumerate(pts):
            ax = axes[j, k]
            ax.plot(est["time"], est["tension"].sel(contact_point=p) / 1e3, lw=0.6,
                    color=f"C{j}", alpha=0.8, label="estimated")
            ax.plot(t, truth["tension"].sel(contact_point=p) / 1e3, lw=1.0, color="k",
                    label="actual")
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_title(f"I0 = {i0}")
            if k == 0:
                pos = float(truth["position"].sel(contact_point=p))
                ax.set_ylabel(f"point {p} ({pos:.1f} m)\ntension (kN)")
        axes[-1, k].set_xlabel("time (s)")
    axes[0, 0].legend(fontsize="x-small")
    fig.suptitle("estimated (colour) and actual (black) tension")
    write_figure(fig, out / "trajectories.png", dpi=90)
    plt.close(fig)
    files["trajectories"] = "trajectories.png"

    # Figure 15: RMS and cost against I0
    tab = result.table
    methods = list(tab["method"].unique())  # the calibrated rows' too
    fig, axes = plt.subplots(1, 3, figsize=(15, 4), layout="constrained")
    width = 0.8 / len(methods)
    x = np.arange(len(i0s))
    for j, m in enumerate(methods):
        tm = tab[tab["method"] == m].set_index("I0").loc[i0s]
        axes[0].bar(x + j * width, tm["rms_N"], width, label=m)
        axes[1].bar(x + j * width, tm["run_s_per_sim_s"] * 1e3, width, label=m)
        axes[2].bar(x + j * width, tm["design_s"], width, label=m)
    for ax, lab in zip(axes, ["RMS error, all links (N)", "estimation cost (ms per simulated s)",
                              "design time (s)"]):
        ax.set_xticks(x + width * (len(methods) - 1) / 2, [str(i) for i in i0s])
        ax.set_xlabel("I0")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize="small")
    axes[2].set_yscale("log")
    write_figure(fig, out / "rms_cost.png", dpi=100)
    plt.close(fig)
    files["rms_cost"] = "rms_cost.png"

    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True, layout="constrained")
    plot_drives(truth, axes)
    fig.suptitle(f"truth ({result.settings.truth} plant): drive torque and sprocket speed")
    write_figure(fig, out / "drives.png", dpi=100)
    plt.close(fig)
    files["drives"] = "drives.png"
    return files


def write_report(result: StudyResult, out: str | Path, *, command: str = "") -> Path:
    """Write the study's table, figures, truth and ``report.md`` into ``out``; return it."""
    out = check_folder(out)
    # report.md last and the old one out of the way first: a folder whose report.md is
    # missing is an unfinished study, never a finished one mixing old and new files
    (out / "report.md").unlink(missing_ok=True)
    tab = result.table
    write_atomic(out / "table.csv", lambda p: tab.to_csv(p, index=False))
    md_tab = markdown_table(tab)
    write_atomic(out / "table.md", lambda p: p.write_text(md_tab + "\n", encoding="utf-8"))
    write_netcdf(result.truth, out / "truth.nc")
    files = _figures(result, out)
    s = result.settings
    lines = [
        "# chaintension: the dimension-minimized observer study",
        "",
        f"Reproduce with `{command or 'chaintension reproduce'}`.",
        "",
        f"Truth: the `{s.truth}` plant at full link resolution "
        f"({result.truth.sizes['contact_point']} contact points), start-up with the ramp, then "
        f"constant speed, {s.duration:g} s. Sensors: q equal-interval tension sensors at the "
        "reduced model's contact points (1 % noise as configured), both sprocket encoders, "
        "drive torques as inputs. Error: RMS over "
        f"{s.window[0]:g}-{s.window[1]:g} s at every original contact point, against the "
        f"truth low-pass filtered at {TRUTH_BAND:g} Hz (zero-phase), for "
        f"I0 = {_i0_list(s.I0s)} (lumped estimates "
        "interpolated on the steady slope; a `cal-lumped` row's correction is fitted at "
        "every link on top of that); `rms_retained_N` at the retained points only.",
        "",
        *([f"Calibrated rows: the correction fitted on virtual `{s.calibration.plant}` runs "
           f"of the configured conveyor and, one at a time, its "
           f"{', '.join(s.calibration.vary)} at 1 -/+ {s.calibration.spread:g} times the "
           "configured, on top of each observer (its estimate and its state); its sensor "
           "check is the row's fault monitor.", ""]
          if s.calibration is not None else []),
        "## What the numbers say",
        "",
        *[f"- {f}" for f in findings(result)],
        "",
        "## Table",
        "",
        md_tab,
        "",
        "`M0 = 2 N'` is the paper's observer order; `n_states` adds the two resistance states; "
        "`faults_flagged` counts channels the fault monitor dropped (the sensor check's, on a "
        "`cal-` row), `bias_found` the tension sensors on which a constant bias was flagged "
        f"within {BIAS_WITHIN:g} s (-1: not checked); `cal-lumped` and `cal-modal` are "
        "the model-error correction fitted on virtual runs of the configured conveyor on top "
        "of each observer (`design_s` is then the fit's time); `baseline_rms_N` is the "
        "model-free baseline on the same sensors (the steady profile plus straight-line "
        "interpolation between them), `skill = 1 - rms_N / baseline_rms_N` (> 0: the model "
        "adds information) and `baseline_wins` the contact points where the baseline is "
        "better.",
        "",
        "## Figures",
        "",
        f"![actual and estimated tension maps, and estimate minus actual]({files['maps']})",
        "",
        f"![trajectories]({files['trajectories']})",
        "",
        f"![RMS and cost against I0]({files['rms_cost']})",
        "",
        f"![drive torque and speed]({files['drives']})",
        "",
        f"Study wall time: {result.wall_s:.1f} s.",
        "",
    ]
    return write_atomic(out / "report.md",
                        lambda p: p.write_text("\n".join(lines), encoding="utf-8"))
