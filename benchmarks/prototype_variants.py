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
per-strand uniform random walk, :class:`chaintension.observe.ObserverNoise`), and for the
``calibrated`` estimator (:mod:`chaintension.observe.calibration`: the baseline plus a
model-error correction fitted on 7 virtual-prototype runs made from the *observer's*
configuration, fitted once per observer configuration and reused across the cases that
share it). Beside the overall figures: the lowest and highest 2-sigma coverage over the
contact points, and whether the issue's bars hold (RMS <= 1 %, every point <= 2 %, no point
worse than the baseline, RMS <= 0.5 x baseline, coverage 90-99 % at every point).

Which cases test what: where the truth's configuration equals the observer's (``paper``,
``pockets-*``, ``pretension-*``, ``centre-*``, ``speed-0.75``) the calibration's virtual
runs include the truth's own conveyor (its sensor noise differs); the ``*-off`` cases
(coal 0.7 x, pretension 0.8 x, speed 0.85 x, and all three moved at once the other way)
are truths the configuration does not describe, outside the calibration's design points;
the last two (``pockets-9-coal+30%-off``, ``centre-15.2m-pretension-15%-off``) were added
after the calibration's features had been chosen on the others.

The plants: ``--truth-plant`` (``prototype`` by default, or ``multibody``, the rigid-link
plant) makes the truths; ``--calibration-plants`` (comma-separated, default ``prototype``)
the virtual runs each calibration is fitted on, one calibration per plant and observer
configuration. A calibration on the other plant than the truth's is the cross-family
(robustness) figure. Each calibrated row gives the coverage of its band three ways: the
default (``fit+bias``: the in-sample band with the held-out runs' mean error, widened by
the record's held-out-sensor check, whose ratio it prints), the same band without the
check, and the in-sample fit band alone.

Errors are judged against the truth low-pass filtered at 20 Hz, zero-phase
(:mod:`chaintension.simulation.band`); what the truth has above 20 Hz is printed apart for
each case: its peak at the sprockets' contact points (the two each side of each wheel),
the estimate's 2 sigma there, the share of the *raw* truth's samples inside the estimate's
2-sigma band, and the over-tension warning's margin (``monitor.over_tension_warning``
times the breaking force, less the highest estimated tension).

The calibrated estimator's sensor check (:mod:`chaintension.observe.sensor_check`): each
calibrated row prints the sensors it flags on the healthy record (false flags) and, for a
2 kN bias added to each tension sensor in turn from 2 s, whether that sensor was flagged,
after how long, and any other sensor flagged.

Run ``python benchmarks/prototype_variants.py [--cases paper,pockets-6] [--duration 5]
[--estimators default,structured,calibrated] [--truth-plant multibody]
[--calibration-plants prototype,multibody] [--band operating-point]`` (about 20 s per
case on one core, plus about 30 s per calibration).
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
from chaintension.config import config_to_toml
from chaintension.memory import avoid_hugepage_stalls
from chaintension.observe import CalibrationSettings, ObserverNoise, fit_calibration
from chaintension.observe.pipeline import record_layout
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
    out["pretension-20%-off"] = (with_(base, "conveyor",
                                       pretension=0.8 * base.conveyor.pretension), base)
    out["speed-15%-off"] = (with_(base, "drive", speed=0.85 * base.drive.speed), base)
    both = with_(with_(with_(base, "load", coal_per_metre=1.2 * base.load.coal_per_metre),
                       "conveyor", pretension=1.15 * base.conveyor.pretension),
                 "drive", speed=0.9 * base.drive.speed)
    out["all-off"] = (both, base)
    # Two truths off their configuration on other conveyors, added after the calibration's
    # features were chosen (not looked at while choosing them).
    z9 = out["pockets-9"][0]
    out["pockets-9-coal+30%-off"] = (with_(z9, "load",
                                           coal_per_metre=1.3 * z9.load.coal_per_metre), z9)
    long_ = out["centre-15.2m"][0]
    out["centre-15.2m-pretension-15%-off"] = (
        with_(long_, "conveyor", pretension=0.85 * long_.conveyor.pretension), long_)
    return out


def _bars(c) -> str:
    """The issue's bars on one comparison: which fail ('ok' if none)."""
    e, b = c.estimate, c.baseline
    miss = []
    if e.rms_relative > 0.01:
        miss.append("rms>1%")
    if e.max_rms_relative > 0.02:
        miss.append("point>2%")
    if c.baseline_wins.size:
        miss.append("baseline-wins")
    if e.rms_overall > 0.5 * b.rms_overall:
        miss.append(">0.5xbase")
    cp = e.coverage_points
    if cp is not None and (cp.min() < 0.90 or cp.max() > 0.99):
        miss.append("coverage")
    return ",".join(miss) or "ok"


def _sensor_check(cal, model, data, bias: float = 2e3, start: float = 2.0) -> str:
    """The sensor check on the healthy record and with ``bias`` N on each sensor from
    ``start`` s (one line)."""
    healthy = np.flatnonzero(cal.faulty_sensors(model, data) >= 0)
    parts = [f"healthy record flags {[int(data.points[j]) for j in healthy] or 'none'}"]
    delays, wrong, missed = [], [], []
    for j in range(data.points.size):
        ten = data.tension.copy()
        ten[data.time >= start, j] += bias
        flag = cal.faulty_sensors(model, dataclasses.replace(data, tension=ten))
        if flag[j] >= 0:
            delays.append(float(data.time[flag[j]] - start))
        else:
            missed.append(int(data.points[j]))
        wrong += [int(data.points[i]) for i in np.flatnonzero(flag >= 0) if i != j]
    d = (f"delay {min(delays):.3f}-{max(delays):.3f} s" if delays else "no delay")
    parts.append(f"{bias / 1e3:g} kN bias found on {len(delays)}/{data.points.size} sensors "
                 f"({d}), missed at {missed or 'none'}, others flagged {wrong or 'none'}")
    return "; ".join(parts)


def _above_band(c, est, cfg, win) -> str:
    """What the truth has above the band at the sprockets, against the estimate's band and
    the over-tension warning's margin (one line)."""
    e = c.estimate
    n = e.contact_point.size
    ns = (n - 2) // 2
    wheels = {"head": [n - 1, 0], "tail": [ns, ns + 1]}
    sel = est["time"].sel(time=slice(*win))
    std = est["tension_std"].sel(time=sel).values
    peak_all = est["tension"].sel(time=sel).values.max()
    parts = []
    for name, pts in wheels.items():
        j = [int(np.flatnonzero(e.contact_point == p)[0]) for p in pts]
        parts.append(f"{name} peak {e.above_band_peak[j].max() / 1e3:.2f} kN, "
                     f"2 sigma {2 * np.median(std[:, j]) / 1e3:.2f} kN")
    margin = cfg.monitor.over_tension_warning * cfg.chain.breaking_force - peak_all
    return (f"{'; '.join(parts)}; raw truth within 2 sigma {e.coverage_raw:.3f}; "
            f"over-tension warning margin {margin / 1e3:.0f} kN")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=None, help="comma-separated case names (default all)")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--q", type=int, default=8)
    ap.add_argument("--estimators", default="default,structured,calibrated",
                    help="comma-separated: default, structured, calibrated")
    ap.add_argument("--truth-plant", default="prototype", choices=("prototype", "multibody"))
    ap.add_argument("--calibration-plants", default="prototype",
                    help="comma-separated plants to fit calibrations on")
    ap.add_argument("--band", default=CalibrationSettings.band,
                    help="the calibration's band (CalibrationSettings.band; default "
                         f"{CalibrationSettings.band})")
    args = ap.parse_args()
    which = args.estimators.split(",")
    if "calibrated" in which:
        i = which.index("calibrated")
        which[i:i + 1] = [f"calibrated/{p}" for p in args.calibration_plants.split(",")]
    calibrations = {}
    avoid_hugepage_stalls()
    cases = _cases(load_preset("paper"))
    names = args.cases.split(",") if args.cases else list(cases)
    print(f"# truth plant {args.truth_plant}; {time.strftime('%Y-%m-%d %H:%M')}")
    print("case | estimator | RMS % | worst % | cover 2s (min-max over points) | "
          "baseline RMS % | skill | baseline wins | bars | calibrated: check ratio, "
          "cover band without the check, cover fit band")
    for name in names:
        truth_cfg, obs_cfg = cases[name]
        t0 = time.perf_counter()
        truth = simulate(build_model(truth_cfg), duration=args.duration, plant=args.truth_plant,
                         solver="rk4", sample_rate=truth_cfg.sensors.rate).to_xarray()
        sim_s = time.perf_counter() - t0
        model = build_model(obs_cfg)
        data = synthesize(truth, layout_from_config(obs_cfg, q=args.q),
                          rng=np.random.default_rng(1))
        base = estimate_from_data(model, data, method="interpolate").to_xarray()
        for label in which:
            extra = ""
            if label.startswith("calibrated/"):
                plant = label.split("/")[1]
                key = (config_to_toml(obs_cfg), plant)
                layout = record_layout(model, data)
                if key not in calibrations:
                    calibrations[key] = fit_calibration(
                        model, layout,
                        settings=CalibrationSettings(plant=plant, band=args.band))
                    print(f"# {plant} calibration for {name}'s configuration: "
                          f"{calibrations[key].fit_s:.0f} s wall", flush=True)
                cal = calibrations[key]
                res = cal.apply(model, data, layout)
                est = res.to_xarray()
                other = []
                for sigma, band in ((cal.sigma, cal.settings.band), (cal.sigma_fit, "fit")):
                    alt = dataclasses.replace(cal, sigma=sigma, settings=dataclasses.replace(
                        cal.settings, check=False, band=band)).apply(model, data,
                                                                      layout).to_xarray()
                    a = compare_to_baseline(alt, base, truth, window=run_windows(alt)["steady"])
                    cpa = a.estimate.coverage_points
                    other.append(f"{a.estimate.coverage_2sigma:.3f} ({cpa.min():.3f}-"
                                 f"{cpa.max():.3f})")
                extra = (f" | {res.attrs.get('calibration_check_ratio', float('nan')):.2f}, "
                         f"{other[0]}, {other[1]}")
                checks = _sensor_check(cal, model, data)
            else:
                est = estimate_from_data(model, data, noise=NOISES[label]).to_xarray()
            win = run_windows(est)["steady"]
            c = compare_to_baseline(est, base, truth, window=win)
            e, b = c.estimate, c.baseline
            above = _above_band(c, est, obs_cfg, win)
            cp = e.coverage_points
            print(f"{name} | {label} | {100 * e.rms_relative:.2f} | "
                  f"{100 * e.max_rms_relative:.2f} (pt {e.as_dict()['max_rms_point']}) | "
                  f"{e.coverage_2sigma:.3f} ({cp.min():.3f} pt {e.contact_point[cp.argmin()]}-"
                  f"{cp.max():.3f} pt {e.contact_point[cp.argmax()]}) | "
                  f"{100 * b.rms_relative:.2f} | {c.skill:.3f} | "
                  f"{c.baseline_wins.size}/{e.contact_point.size} | {_bars(c)}{extra}",
                  flush=True)
            print(f"#   above {e.band:g} Hz: {above}", flush=True)
            if label.startswith("calibrated/"):
                print(f"#   sensor check: {checks}", flush=True)
        print(f"# {name}: truth {sim_s:.0f} s wall, window {win[0]:g}-{win[1]:g} s",
              flush=True)


if __name__ == "__main__":
    main()
