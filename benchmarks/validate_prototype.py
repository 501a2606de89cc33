"""Validation of the virtual-prototype plant (MODEL.md §7.3): prints the figures.

Checks, on the ``paper`` preset (``Ns = 72``, ``z = 7``, 158 joints) unless said:

1. steady running: mean drive torques against the closed-form steady state
   (``sum W * R`` shared by the droop drives), mean tension profile against
   ``build_model(cfg).steady_state()`` (shape after removing the mean, and the mean);
2. polygonal action: spectra of sprocket speed, drive torque and link tension, peaks at the
   pocket-passing frequency ``z omega / 2 pi`` and the joint-passing frequency
   ``z omega / pi``; speed ripple against the chordal prediction;
3. numerical honesty: halving the RK4 step; energy balance over a steady stretch;
4. tension-only law: low pretension, where the slack appears, prototype against lumped;
5. cost: wall seconds per simulated second on ``paper`` (5 s) and on a 1000-link loop.

Run ``python benchmarks/validate_prototype.py [--out DIR] [--quick]``; with ``--out`` a
spectrum figure and a loop snapshot are saved there (PNG, not committed).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from chaintension import build_model, load_preset
from chaintension.memory import avoid_hugepage_stalls
from chaintension.simulation.plants import make_plant
from chaintension.simulation.run import simulate


def _cfg(*, pretension=None, ramp=None, ns=None):
    cfg = load_preset("paper")
    cv, dr, sp = cfg.conveyor, cfg.drive, cfg.sprocket_head
    if ns is not None:  # scale resistance-driven quantities with the length
        f = ns / cfg.links_per_strand
        cv = dataclasses.replace(cv, centre_distance=ns * cfg.chain.pitch,
                                 pretension=cv.pretension * f)
        dr = dataclasses.replace(dr, rated_torque=dr.rated_torque * f)
        sp = dataclasses.replace(sp, inertia=sp.inertia * f)
    if pretension is not None:
        cv = dataclasses.replace(cv, pretension=pretension)
    if ramp is not None:
        dr = dataclasses.replace(dr, ramp_time=ramp)
    return cfg.replace(conveyor=cv, drive=dr, sprocket_head=sp, sprocket_tail=sp)


def _peaks(sig: np.ndarray, dt: float, fmax: float = 40.0, count: int = 4):
    s = (sig - sig.mean()) * np.hanning(sig.size)
    f = np.fft.rfftfreq(sig.size, dt)
    a = np.abs(np.fft.rfft(s)) * 2 / np.hanning(sig.size).sum()
    sel = (f > 0.5) & (f < fmax)
    idx = np.argsort(-a[sel])[:count]
    return f[sel][idx], a[sel][idx], f, a


def steady(res, window):
    m = res.model
    w = (res.time >= window[0]) & (res.time <= window[1])
    o = res.outputs
    ss = m.steady_state()
    tq = o.torque[w].mean(0)
    total_w = float(m.table.resistance.sum())
    r = m.table.head_radius
    mean_prof = o.tension[w].mean(0)
    shape = (mean_prof - mean_prof.mean()) - (ss.tension - ss.tension.mean())
    print(f"1. steady running, window {window[0]:.1f}-{window[1]:.1f} s")
    print(f"   torque per strand head/tail {tq[0]:.0f} / {tq[1]:.0f} N m; closed form "
          f"{ss.torque[0]:.0f} / {ss.torque[1]:.0f}; total {tq.sum():.0f} against "
          f"sum(W) R = {total_w * r:.0f} ({100 * (tq.sum() / (total_w * r) - 1):+.2f} %)")
    print(f"   sprocket speed {o.speed[w].mean(0).round(4)} rad/s; closed form "
          f"{ss.sprocket_speed.round(4)}")
    print(f"   tension profile: shape error max {abs(shape).max() / 1e3:.2f} kN, RMS "
          f"{np.sqrt(np.mean(shape ** 2)) / 1e3:.2f} kN (profile span "
          f"{np.ptp(ss.tension) / 1e3:.1f} kN); mean {mean_prof.mean() / 1e3:.2f} kN against "
          f"pretension {m.table.pretension / 1e3:.1f} kN at rest")
    return w


def polygonal(res, w, out: Path | None):
    o = res.outputs
    z = res.model.config.sprocket_head.pockets
    om = float(o.speed[w].mean())
    f_pocket, f_joint = z * om / (2 * np.pi), z * om / np.pi
    dt = float(res.time[1] - res.time[0])
    print(f"2. polygonal action: omega {om:.4f} rad/s, pocket passing z w / 2 pi = "
          f"{f_pocket:.3f} Hz, joint passing z w / pi = {f_joint:.3f} Hz")
    sigs = {"speed head": o.speed[w, 0], "torque head": o.torque[w, 0],
            "tension cp 36 (return)": o.tension[w, 36],
            "tension cp 140 (carrying)": o.tension[w, 140]}
    spectra = {}
    for name, s in sigs.items():
        fp, ap, f, a = _peaks(s, dt)
        spectra[name] = (f, a)
        print(f"   {name:26s} peaks " + ", ".join(f"{x:.2f} Hz ({y:.3g})" for x, y in zip(fp, ap)))
    v = o.speed[w, 0]
    d = np.pi / (2 * z)
    print(f"   sprocket speed ripple p-p {100 * np.ptp(v) / v.mean():.2f} % "
          f"(chordal: 1/cos(pi/2z) - 1 = {100 * (1 / np.cos(d) - 1):.2f} % if the chain ran at "
          f"constant speed; 1 - cos(pi/2z) = {100 * (1 - np.cos(d)):.2f} % for the chain at "
          f"constant omega)")
    if out is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(len(spectra), 1, figsize=(8, 9), sharex=True,
                                 layout="constrained")
        for ax, (name, (f, a)) in zip(axes, spectra.items()):
            ax.semilogy(f, a, lw=0.8)
            for k in (1, 2, 3, 4):
                ax.axvline(k * f_pocket, color="C1", lw=0.6, ls="--")
            ax.set_ylabel(name, fontsize="small")
            ax.set_xlim(0, 25)
        axes[-1].set_xlabel("frequency (Hz); dashed: multiples of z w / 2 pi")
        fig.savefig(out / "prototype_spectra.png", dpi=120)
        print(f"   wrote {out / 'prototype_spectra.png'}")


def halving(cfg, duration, window):
    m = build_model(cfg)
    h = 0.8 * make_plant("prototype", m).stable_step()
    rows = []
    for step in (h, h / 2):
        r = simulate(m, duration=duration, plant="prototype", step=step)
        w = (r.time >= window[0]) & (r.time <= window[1])
        o = r.outputs
        rows.append((o.torque[w].sum(1).mean(), np.sqrt(np.mean(o.tension[w] ** 2)),
                     np.sqrt(np.mean((o.tension[w] - o.tension[w].mean(0)) ** 2))))
    (t1, r1, f1), (t2, r2, f2) = rows
    print(f"3a. step halving (h = {h:.3g} s): mean torque {100 * (t2 / t1 - 1):+.3f} %, RMS "
          f"tension {100 * (r2 / r1 - 1):+.3f} %, "
          f"RMS of the fluctuation {100 * (f2 / f1 - 1):+.2f} %")


def energy(res, window):
    plant = make_plant("prototype", res.model)
    e = plant.energy(res.states)
    i0, i1 = np.searchsorted(res.time, window)
    d = {k: float(v[i1] - v[i0]) for k, v in e.items()}
    lhs = d["drive"]
    rhs = d["kinetic"] + d["elastic"] + d["link_damping"] + d["trough"] + d["sprocket"] \
        - d["gravity"] - d["coal"]
    print(f"3b. energy {window[0]:.1f}-{window[1]:.1f} s: drive work {lhs:.1f} J = "
          f"trough {d['trough']:.1f} + sprocket contact {d['sprocket']:.1f} + link damping "
          f"{d['link_damping']:.1f} + d(kinetic) {d['kinetic']:.1f} + d(elastic) "
          f"{d['elastic']:.1f} - gravity {d['gravity']:.1f} - coal {d['coal']:.1f} = "
          f"{rhs:.1f} J; error {100 * (rhs / lhs - 1):+.3f} %")


def slack(duration):
    cfg = _cfg(pretension=3.0e3, ramp=0.3)
    m = build_model(cfg)
    ss = m.steady_state()
    print(f"4. low pretension 3 kN: closed-form minimum {ss.tension.min() / 1e3:.2f} kN at "
          f"contact {ss.tension.argmin()}")
    for plant in ("lumped", "prototype"):
        r = simulate(m, duration=duration, plant=plant)
        w = r.time >= 0.8
        t = r.outputs.tension[w]
        frac = (t <= 1.0).mean(0)
        print(f"   {plant:9s}: mean-profile minimum at contact {t.mean(0).argmin()}, "
              f"least sample {t.min() / 1e3:.2f} kN at contact {t.min(0).argmin()}, "
              f"slack (T <= 1 N) at contacts {np.flatnonzero(frac > 0).tolist()[:12]}")


def cost():
    for label, cfg, dur in (("paper (158 joints)", load_preset("paper"), 5.0),
                            ("1000-link loop", _cfg(ns=493), 1.0)):
        m = build_model(cfg)
        t0 = time.perf_counter()
        plant = make_plant("prototype", m)
        plant.initial_state()
        setup = time.perf_counter() - t0
        r = simulate(m, duration=dur, plant="prototype")
        print(f"5. {label}: {make_plant('prototype', m).n_joints} joints, setup (settling) "
              f"{setup:.2f} s, {dur:g} s simulated in {r.wall_time:.2f} s wall = "
              f"{r.wall_time / dur:.2f} s per simulated s")


def main(argv=None) -> int:
    avoid_hugepage_stalls()  # see chaintension.memory
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="folder for figures")
    ap.add_argument("--quick", action="store_true", help="shorter runs")
    args = ap.parse_args(argv)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
    dur = 3.0 if args.quick else 6.0
    cfg = _cfg(ramp=0.5)
    res = simulate(build_model(cfg), duration=dur, plant="prototype")
    window = (1.5, dur)
    w = steady(res, window)
    polygonal(res, w, args.out)
    halving(cfg, 2.0, (1.2, 2.0))
    energy(res, (2.0, dur))
    slack(1.5)
    cost()
    if args.out is not None:
        import matplotlib

        matplotlib.use("Agg")
        from chaintension.plot import plot_loop

        plant = make_plant("prototype", res.model)
        ax = plot_loop(plant.loop_snapshot(res.states[-1]))
        ax.figure.savefig(args.out / "prototype_loop.png", dpi=120)
        print(f"   wrote {args.out / 'prototype_loop.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
