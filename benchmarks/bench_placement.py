"""Sensor placement on a whole face: face-300, q up to 24, allowed positions every 10 m.

Measures, in one run, on one core (the process is pinned to one CPU and BLAS to one
thread):

- the whole search (``place_sensors``), wall seconds against the 120 s target, exact
  Riccati solves and screened candidates;
- the exact solve itself: the doubling solver of ``chaintension.observe.riccati`` against
  SciPy's ``solve_discrete_are`` (the baseline) on the same layouts, p50 / p99 seconds
  and the ratio, and the largest relative difference of the two solutions;
- what the search buys: worst predicted 1 sigma of the chosen layout over the
  equal-interval one per q;
- what the exchange refinement buys: the same search with no exchange (``--no-ablation``
  skips it).

Usage::

    python benchmarks/bench_placement.py                 # face-300, q_max 24, every 10 m
    python benchmarks/bench_placement.py --q-max 12 --allowed 20

The load average is printed: on a shared machine the times scale with it.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import scipy.linalg as sla
from threadpoolctl import threadpool_limits

from chaintension.config import load_preset
from chaintension.model.chain import build_model
from chaintension.observe.riccati import solve_filter_dare
from chaintension.study.placement import (
    LayoutEvaluator,
    PlacementSettings,
    candidate_points,
    place_sensors,
)


def _pct(a, p):
    return float(np.percentile(np.asarray(a), p))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="face-300")
    ap.add_argument("--q-max", type=int, default=24)
    ap.add_argument("--allowed", type=float, default=10.0, help="spacing, m")
    ap.add_argument("--solver-layouts", type=int, default=8,
                    help="layouts timed with both Riccati solvers")
    ap.add_argument("--no-ablation", action="store_true")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; "
          "pinned to one CPU, BLAS one thread")
    cfg = load_preset(args.preset)
    model = build_model(cfg)
    settings = PlacementSettings.from_config(cfg, q_max=args.q_max, allowed=args.allowed)
    t0 = time.perf_counter()
    res = place_sensors(model, settings)
    wall = time.perf_counter() - t0
    print(f"{args.preset}: n = {model.n} elements, {res.candidates.size} allowed positions "
          f"(every {args.allowed:g} m), observer {res.n_states} states "
          f"({'nodal' if res.modes is None else f'{res.modes} modes'})")
    print(f"search q = 1..{args.q_max}: {wall:.1f} s wall (target 120 s: "
          f"{wall / 120:.2f} of it), {res.solves} exact solves ({res.solve_s:.1f} s), "
          f"{res.screened} candidates screened")
    tab = res.table
    ch = tab[tab.layout == "chosen"].set_index("q")["worst_sigma_N"]
    eq = tab[tab.layout == "equal"].set_index("q")["worst_sigma_N"]
    print("q   worst chosen N   worst equal N   chosen / equal")
    for q in range(1, args.q_max + 1):
        if np.isfinite(ch[q]) and np.isfinite(eq[q]):
            print(f"{q:<3} {ch[q]:>14.1f} {eq[q]:>15.1f} {ch[q] / eq[q]:>16.3f}")
        else:
            print(f"{q:<3} {ch[q]:>14} {eq[q]:>15}")

    # the exact solve: doubling against SciPy on the same layouts
    rng = np.random.default_rng(0)
    cands = candidate_points(model, args.allowed)
    ev = LayoutEvaluator(model, cands, settings)
    t_sda, t_ref, diff = [], [], []
    with threadpool_limits(limits=1, user_api="blas"):
        for k in range(args.solver_layouts):
            q = [8, 16, 24][k % 3]
            rows = np.sort(rng.choice(cands, size=min(q, cands.size), replace=False))
            h = ev.measurement_rows(rows)
            a = time.perf_counter()
            p = solve_filter_dare(ev.system.Phi, h, ev.system.Qd)
            b = time.perf_counter()
            ref = sla.solve_discrete_are(ev.system.Phi.T, h.T, ev.system.Qd,
                                         np.eye(h.shape[0]))
            c = time.perf_counter()
            t_sda.append(b - a)
            t_ref.append(c - b)
            diff.append(float(np.linalg.norm(p - ref) / np.linalg.norm(ref)))
    print(f"exact solve, {args.solver_layouts} random layouts of 8/16/24 sensors: doubling "
          f"p50 {_pct(t_sda, 50):.3f} s p99 {_pct(t_sda, 99):.3f} s; scipy "
          f"solve_discrete_are p50 {_pct(t_ref, 50):.3f} s p99 {_pct(t_ref, 99):.3f} s; "
          f"scipy / doubling (p50) {_pct(t_ref, 50) / _pct(t_sda, 50):.1f}; largest "
          f"relative difference {max(diff):.1e}")

    # how good is the screening? one greedy step from the chosen q = 8 layout, every free
    # position solved exactly, against the screening's ranking
    q0 = min(8, args.q_max)
    base = ev.evaluate([int(np.flatnonzero(res.contact_point == p)[0])
                        for p in res.chosen[q0 - 1]])
    free = np.array([c for c in cands if c not in set(base.rows)], dtype=int)
    with threadpool_limits(limits=1, user_api="blas"):
        score = ev.screen(base, free)
        exact = np.array([ev.evaluate([*base.rows, int(c)]).worst for c in free])
    rank = np.argsort(np.argsort(score, kind="stable"), kind="stable")
    best = int(np.argmin(exact))
    top = np.argsort(score, kind="stable")[:settings.screen]
    print(f"screening, step q = {q0} -> {q0 + 1}, {free.size} free positions: the exact best "
          f"is number {rank[best] + 1} by screening; best of the top {settings.screen} "
          f"screened / exact best = {exact[top].min() / exact[best]:.4f}; rank correlation "
          f"{np.corrcoef(rank, np.argsort(np.argsort(exact)))[0, 1]:.2f}")

    if not args.no_ablation:
        greedy = PlacementSettings.from_config(cfg, q_max=args.q_max, allowed=args.allowed,
                                               exchange_moves=0)
        t0 = time.perf_counter()
        g = place_sensors(model, greedy)
        gw = time.perf_counter() - t0
        gt = g.table[g.table.layout == "chosen"].set_index("q")["worst_sigma_N"]
        ok = np.isfinite(gt.to_numpy()) & np.isfinite(ch.to_numpy())
        ratio = ch.to_numpy()[ok] / gt.to_numpy()[ok]
        print(f"without exchange: {gw:.1f} s, {g.solves} solves; worst 1 sigma with / "
              f"without exchange: median {np.median(ratio):.3f}, best {ratio.min():.3f}, "
              f"worst {ratio.max():.3f} over q")
    print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
