"""The rigid-link plant (``multibody``) against the point-mass prototype, on the loops of
the Exudyn cross-check (``crosscheck_exudyn.py``: the ``paper`` preset, ``Ns`` links a
strand, ``z`` pockets, no coal, head speed-prescribed, tail free), and their cost at 1,000
links.

Prints, per case, the cross-check's quantities for both plants (mean head torque; mean
tension at the tight side, slack side, tail entry and over the loop; the tight side's
amplitudes at the pocket and link frequencies; head and free-tail speed ripple) and writes
the figure of the first case: tension at the tight side, slack side and tail entry against
time, both plants. ``--speed-links N``: CPU and wall seconds per simulated second of both
plants at ``N`` links, start-up (settling with numba compilation) stated separately. Both
plants run their default RK4 step (``multibody``: also capped to resolve the contact).

Run::

    python benchmarks/multibody_vs_prototype.py                      # 4 cases, ~3 min
    python benchmarks/multibody_vs_prototype.py --cases 19:7 --figure mb.png
    python benchmarks/multibody_vs_prototype.py --speed-links 1000 --speed-duration 0.5
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from crosscheck_exudyn import amplitude, case_config  # noqa: E402

from chaintension import build_model  # noqa: E402
from chaintension.simulation.integrate import integrate  # noqa: E402
from chaintension.simulation.plants import make_plant  # noqa: E402

PLANTS = ("prototype", "multibody")


def carriers(plant, states: np.ndarray):
    """Where the tension is carried and how much: ``x, y`` (m) and tension (N), each (T, N):
    the prototype's link midpoints and link tensions, the multibody plant's bearings (at
    their pitch points) and bearing tensions."""
    if plant.name == "multibody":
        xb, yb = plant.pitch_points(states)
        return np.roll(xb, -1, 1), np.roll(yb, -1, 1), plant.bearing_tension(states)
    x, y = plant.joints(states)[:2]
    return ((x + np.roll(x, -1, 1)) / 2, (y + np.roll(y, -1, 1)) / 2,
            plant.link_tension(states))


def strand(xm, ym, ten, x_at: float, upper: bool) -> np.ndarray:
    """Tension (T,) of the carrier nearest ``x_at`` on a strand."""
    d = np.abs(xm - x_at) + np.where((ym > 0) == upper, 0.0, 1e9)
    return ten[np.arange(ten.shape[0]), np.argmin(d, 1)]


def run(name: str, cfg, times: np.ndarray) -> dict:
    model = build_model(cfg)
    t0 = time.perf_counter()
    plant = make_plant(name, model)
    z0 = plant.initial_state()
    t1, c1 = time.perf_counter(), time.process_time()
    states = integrate(plant, times, solver="rk4", z0=z0)
    t2, c2 = time.perf_counter(), time.process_time()
    return {"plant": plant, "states": states, "setup_s": t1 - t0, "run_s": t2 - t1,
            "run_cpu_s": c2 - c1}


def strand_mean(xm, ym, ten, p: float, length: float, upper: bool, w) -> float:
    """Mean tension (N) over a strand's free span (the carriers between 1.5 pitches from
    either wheel centre) and the window ``w``: the level of the mean tension profile."""
    span = ((ym > 0) == upper) & (xm > 1.5 * p) & (xm < length - 1.5 * p)
    return float((ten[w] * span[w]).sum() / span[w].sum())


def figures(r: dict, times: np.ndarray, window) -> dict:
    plant, states = r["plant"], r["states"]
    xm, ym, ten = carriers(plant, states)
    p, L = plant.pitch, plant.length
    w = (times >= window[0]) & (times <= window[1])
    dt = float(times[1] - times[0])
    out = plant.outputs(times, states)
    tight = strand(xm, ym, ten, 1.5 * p, True)
    slack = strand(xm, ym, ten, 1.5 * p, False)
    tail = strand(xm, ym, ten, L - 1.5 * p, False)
    f_pocket = plant.pockets * plant.model.drive.speed / (2 * np.pi)
    return {"mean_torque": float(out.torque[w, 0].mean()),
            "tight": float(tight[w].mean()), "slack": float(slack[w].mean()),
            "tail": float(tail[w].mean()), "loop_mean": float(ten[w].mean()),
            "carry_mean": strand_mean(xm, ym, ten, p, L, True, w),
            "carry_mid": float(strand(xm, ym, ten, L / 2, True)[w].mean()),
            "return_mean": strand_mean(xm, ym, ten, p, L, False, w),
            "return_mid": float(strand(xm, ym, ten, L / 2, False)[w].mean()),
            "amp_pocket": amplitude(tight[w], dt, f_pocket),
            "amp_link": amplitude(tight[w], dt, 2 * f_pocket),
            "peak_tight": float(tight[w].max()),
            "head_ripple": float(np.ptp(out.speed[w, 0])),
            "tail_speed_p2p": float(np.ptp(out.speed[w, 1])),
            "series": {"tight": tight, "slack": slack, "tail": tail}}


ROWS = [("mean head torque (N m)", "mean_torque", "{:.0f}"),
        ("tight side into the head, mean (kN)", "tight", "k"),
        ("slack side out of the head, mean (kN)", "slack", "k"),
        ("tail entry (return strand), mean (kN)", "tail", "k"),
        ("loop mean tension (kN)", "loop_mean", "k"),
        ("carrying strand's free span, mean (kN)", "carry_mean", "k"),
        ("carrying strand at mid-span, mean (kN)", "carry_mid", "k"),
        ("return strand's free span, mean (kN)", "return_mean", "k"),
        ("return strand at mid-span, mean (kN)", "return_mid", "k"),
        ("tight side amplitude at the pocket frequency (kN)", "amp_pocket", "k"),
        ("tight side amplitude at the link frequency (kN)", "amp_link", "k"),
        ("tight side peak (kN)", "peak_tight", "k"),
        ("head speed ripple, peak to peak (rad/s)", "head_ripple", "{:.4f}"),
        ("free tail speed, peak to peak (rad/s)", "tail_speed_p2p", "{:.3f}")]


def fmt(v: float, spec: str) -> str:
    return f"{v / 1e3:.2f}" if spec == "k" else spec.format(v)


def plot(path: Path, times, res: dict, label: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for ax, key in zip(axes, ("tight", "slack", "tail")):
        for name, style in zip(PLANTS, ("-", "--")):
            ax.plot(times, res[name]["series"][key] / 1e3, style, lw=0.8, label=name)
        ax.set_ylabel(f"{key} (kN)")
    axes[0].legend(loc="upper right")
    axes[0].set_title(label, fontsize=8)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def speed(n_links: int, pockets: int, duration: float) -> dict:
    ns = (n_links - 2 * pockets) // 2
    cfg = case_config(ns, pockets, coal=0.0, ramp=0.5)
    times = np.round(np.arange(0.0, duration + 5e-4, 1e-3), 12)
    out = {}
    for name in PLANTS:
        r = run(name, cfg, times)
        out[name] = {"setup_s": round(r["setup_s"], 2),
                     "wall_per_sim_s": round(r["run_s"] / duration, 2),
                     "cpu_per_sim_s": round(r["run_cpu_s"] / duration, 2)}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", nargs="+", default=["19:7", "19:9", "40:7", "40:9"])
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--window", type=float, nargs=2, default=(1.0, 3.0))
    ap.add_argument("--ramp", type=float, default=0.5)
    ap.add_argument("--figure", type=Path, default=Path("multibody_vs_prototype.png"))
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--speed-links", type=int, default=0)
    ap.add_argument("--speed-duration", type=float, default=0.5)
    args = ap.parse_args(argv)
    if args.speed_links:
        print(json.dumps(speed(args.speed_links, 7, args.speed_duration), indent=1))
        return 0
    times = np.round(np.arange(0.0, args.duration + 5e-4, 1e-3), 12)
    results = {}
    for i, case in enumerate(args.cases):
        ns, z = (int(v) for v in case.split(":"))
        cfg = case_config(ns, z, coal=0.0, ramp=args.ramp)
        res = {name: figures(run(name, cfg, times), times, args.window) for name in PLANTS}
        label = (f"{2 * ns + 2 * z} links (Ns = {ns}), {z} pockets, no coal, head at "
                 f"{cfg.drive.speed} rad/s, tail free; window {args.window[0]:g}-"
                 f"{args.window[1]:g} s")
        print(f"\n### {label}\n\n| quantity | prototype | multibody | multibody / prototype"
              f" - 1 |\n|---|---|---|---|")
        for row, key, spec in ROWS:
            a, b = res["prototype"][key], res["multibody"][key]
            rel = f"{(b / a - 1) * 100:+.0f} %" if abs(a) > 1e-12 else "n/a"
            print(f"| {row} | {fmt(a, spec)} | {fmt(b, spec)} | {rel} |")
        sys.stdout.flush()
        if i == 0 and args.figure:
            plot(args.figure, times, res, label)
            print(f"\nfigure: {args.figure}")
        results[case] = {n: {k: v for k, v in r.items() if k != "series"}
                         for n, r in res.items()}
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
