"""Observer against the interpolation baseline on the multibody prototype, paper preset and
conveyor variants (issue 12's table).

For each case the ``prototype`` plant is simulated from the truth's configuration; the
observer is given the *configured* conveyor (for ``coal-30%-off`` the truth carries 0.7 x
the configured coal) and ``q`` equal-interval tension sensors with the configured 1 % noise
(seed 1), both encoders and the drive torques. Each case prints, over the steady window
(after the configured ramp to the end of the run), RMS over all contact points and at the
worst one (% of the mean tension), the 2-sigma coverage, the baseline's RMS, the skill
``1 - RMS / RMS_baseline`` and the contact points where the baseline is better, for every
process-noise setting in ``NOISES`` (the default and the structured one: a pretension and
per-strand uniform random walk, :class:`chaintension.observe.ObserverNoise`).

Run ``python benchmarks/prototype_variants.py [--cases paper,pockets-6] [--duration 5]``
(about 20 s per case on one core).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from chaintension import (
    build_model,
    estimate_from_data,
    layout_from_config,
    load_preset,
    simulate,
    synthesize,
)
from chaintension.memory import avoid_hugepage_stalls
from chaintension.observe import ObserverNoise
from chaintension.simulation.run import run_windows
from chaintension.study.evaluate import compare_to_baseline

NOISES = {"default": ObserverNoise(),
          "structured": ObserverNoise(pretension=2e4, strand=1e5)}


def _cases(base):
    """(name, truth configuration, observer configuration)."""
    def with_(cfg, section, **kw):
        return cfg.replace(**{section: dataclasses.replace(getattr(cfg, section), **kw)})

    spr = base.sprocket_head
    out = {"paper": (base, base)}
    for z in (6, 8, 9):
        c = base.replace(sprocket_head=dataclasses.replace(spr, pockets=z),
                         sprocket_tail=dataclasses.replace(base.sprocket_tail, pockets=z))
        out[f"pockets-{z}"] = (c, c)
    c = with_(base, "conveyor", pretension=35e3)
    out["pretension-35kN"] = (c, c)
    c = with_(base, "conveyor", pretension=60e3)
    out["pretension-60kN"] = (c, c)
    c = with_(base, "conveyor", centre_distance=100 * base.chain.pitch)
    out["centre-15.2m"] = (c, c)
    c = with_(base, "drive", speed=0.75 * base.drive.speed)
    out["speed-0.75"] = (c, c)
    truth = with_(base, "load", coal_per_metre=0.7 * base.load.coal_per_metre)
    out["coal-30%-off"] = (truth, base)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=None, help="comma-separated case names (default all)")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--q", type=int, default=8)
    args = ap.parse_args()
    avoid_hugepage_stalls()
    cases = _cases(load_preset("paper"))
    names = args.cases.split(",") if args.cases else list(cases)
    print("case | noise | RMS % | worst % | cover 2s | baseline RMS % | skill | "
          "baseline wins")
    for name in names:
        truth_cfg, obs_cfg = cases[name]
        t0 = time.perf_counter()
        truth = simulate(build_model(truth_cfg), duration=args.duration, plant="prototype",
                         solver="rk4", sample_rate=truth_cfg.sensors.rate).to_xarray()
        sim_s = time.perf_counter() - t0
        model = build_model(obs_cfg)
        data = synthesize(truth, layout_from_config(obs_cfg, q=args.q),
                          rng=np.random.default_rng(1))
        base = estimate_from_data(model, data, method="interpolate").to_xarray()
        for label, noise in NOISES.items():
            est = estimate_from_data(model, data, noise=noise).to_xarray()
            win = run_windows(est)["steady"]
            c = compare_to_baseline(est, base, truth, window=win)
            e, b = c.estimate, c.baseline
            print(f"{name} | {label} | {100 * e.rms_relative:.2f} | "
                  f"{100 * e.max_rms_relative:.2f} (pt {e.as_dict()['max_rms_point']}) | "
                  f"{e.coverage_2sigma:.3f} | {100 * b.rms_relative:.2f} | {c.skill:.3f} | "
                  f"{c.baseline_wins.size}/{e.contact_point.size}", flush=True)
        print(f"# {name}: truth {sim_s:.0f} s wall, window {win[0]:g}-{win[1]:g} s",
              flush=True)


if __name__ == "__main__":
    main()
