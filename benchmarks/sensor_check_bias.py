"""The calibrated estimator's sensor check against a 2 kN bias on every tension sensor.

For each case of :func:`prototype_variants._cases` the truth (``--plant``, ``multibody`` by
default) is simulated for ``--duration`` s (5) from the truth's configuration and sampled
with the *observer's* configured layout (``q`` equal-interval sensors, 1 % noise, seed 1),
as ``prototype_variants.py`` does; the calibration is fitted once per observer
configuration on virtual runs of the same plant (:func:`fit_calibration`, default
settings). Prints, per case:

- the sensors flagged on the healthy record (false flags), and its largest test
  statistic in sigmas (found by bisection on the rule's threshold; it flags above 5);
- for a ``--bias`` N (2 kN) bias added to each tension sensor in turn from each of
  ``--starts`` s (2 and 3): found or missed, the delay (s) from the bias's start to the
  flag, and any other sensor flagged;
- each sensor's reference scales (the RMS over the virtual runs, held out by run, of its
  residual's moving mean over each of the check's windows, N).

The virtual runs and the records are cached (pickle) under ``--cache`` (``out/scheck``),
so a rerun costs the calibrations' fits from the cached runs (75-135 s each on the shared
2-core machine) and the checks (about 20 s a case and rule).

Run from the repository root: ``python benchmarks/sensor_check_bias.py [--cases
paper,coal-30%-off] [--plant prototype] [--starts 2,3] [--old]`` (``--old``: also the
0.1 s window alone, the rule before the long window; ``--prepare``: only the records and
runs). The first time a multibody calibration's seven runs take 2.5-3.5 min, a truth
15-50 s; the runs' cache is about 270 MB a configuration.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import pickle
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from prototype_variants import _cases  # noqa: E402

from chaintension import (  # noqa: E402
    build_model,
    layout_from_config,
    load_preset,
    simulate,
    synthesize,
)
from chaintension.config import config_to_toml  # noqa: E402
from chaintension.memory import avoid_hugepage_stalls  # noqa: E402
from chaintension.observe import CalibrationSettings, fit_calibration  # noqa: E402
from chaintension.observe.calibration_runs import calibration_key, virtual_runs  # noqa: E402
from chaintension.observe.pipeline import record_layout  # noqa: E402
from chaintension.observe.sensor_check import (  # noqa: E402
    FLAG_SIGMA,
    FLAG_WINDOW,
    LONG_WINDOW,
)

#: The tuned-on cases (the paper conveyor) and the held-out ones.
TUNED = ("paper", "coal-30%-off", "pretension-20%-off", "speed-15%-off")
HELD_OUT = ("pockets-9-coal+30%-off", "centre-15.2m-pretension-15%-off", "pockets-6",
            "all-off")


def _cached(path: str, make):
    """``make()``, pickled at ``path`` the first time and read from it after."""
    if os.path.exists(path):
        with open(path, "rb") as f:
            return pickle.load(f)
    value = make()
    with open(path + ".part", "wb") as f:
        pickle.dump(value, f, protocol=pickle.HIGHEST_PROTOCOL)
    os.replace(path + ".part", path)
    return value


def _record(cache: str, name: str, truth_cfg, obs_cfg, plant: str, duration: float, q: int):
    """The case's sensor record (SensorData), cached."""
    def make():
        t0 = time.perf_counter()
        truth = simulate(build_model(truth_cfg), duration=duration, plant=plant,
                         solver="rk4", sample_rate=truth_cfg.sensors.rate).to_xarray()
        data = synthesize(truth, layout_from_config(obs_cfg, q=q),
                          rng=np.random.default_rng(1))
        print(f"# truth {name} ({plant}): {time.perf_counter() - t0:.0f} s wall", flush=True)
        return data
    return _cached(os.path.join(cache, f"record-{name}-{plant}-{duration:g}s-q{q}.pkl"), make)


def _runs(cache: str, obs_cfg, layout, settings: CalibrationSettings):
    """The calibration's virtual runs for ``obs_cfg`` and ``layout``, cached."""
    key = calibration_key(obs_cfg)[:12]
    def make():
        t0 = time.perf_counter()
        runs = virtual_runs(obs_cfg, layout, settings,
                            say=lambda s: print(f"#   {s}", flush=True))
        print(f"# virtual runs {key} ({settings.plant}): {time.perf_counter() - t0:.0f} s "
              "wall", flush=True)
        return runs
    return _cached(os.path.join(cache, f"runs-{key}-{settings.plant}-q{len(layout.points)}"
                                       ".pkl"), make)


def _largest_statistic(cal, model, data, residuals) -> float:
    """The threshold (sigmas) above which the check flags nothing on ``data``: the record's
    largest test statistic, found by bisection on the rule itself."""
    lo, hi = 0.0, 2.0 * FLAG_SIGMA
    while (_flags(cal, model, data, residuals, hi) >= 0).any():
        lo, hi = hi, 2.0 * hi
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if (_flags(cal, model, data, residuals, mid) >= 0).any() else (lo, mid)
    return hi


def _flags(cal, model, data, residuals, threshold):
    """:meth:`Calibration.faulty_sensors` at another threshold (the rule unchanged)."""
    return cal.faulty_sensors(model, data, residuals, threshold=threshold)


def _report(name: str, rule: str, cal, model, data, bias: float, starts) -> None:
    """The check's lines for one case and rule."""
    pts = [int(p) for p in data.points]
    residuals = cal.sensor_residuals(model, data)
    healthy = np.flatnonzero(cal.faulty_sensors(model, data, residuals) >= 0)
    top = _largest_statistic(cal, model, data, residuals)
    print(f"{name} | {rule} | healthy record flags {[pts[j] for j in healthy] or 'none'} | "
          f"largest statistic {top:.2f} sigma", flush=True)
    for start in starts:
        cells, found, worst, others = [], 0, 0.0, []
        for j in range(len(pts)):
            ten = np.array(data.tension, dtype=float)
            ten[data.time >= start, j] += bias
            flag = cal.faulty_sensors(model, dataclasses.replace(data, tension=ten))
            if flag[j] >= 0:
                delay = float(data.time[flag[j]] - start)
                found, worst = found + 1, max(worst, delay)
                cells.append(f"{pts[j]}:{delay:.3f}")
            else:
                cells.append(f"{pts[j]}:MISS")
            others += [f"{pts[i]}(bias on {pts[j]})" for i in np.flatnonzero(flag >= 0)
                       if i != j]
        print(f"{name} | {rule} | {bias / 1e3:g} kN from {start:g} s: found {found}/"
              f"{len(pts)}, worst delay {worst:.3f} s | {' '.join(cells)} | others flagged "
              f"{', '.join(others) or 'none'}", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=",".join(TUNED + HELD_OUT),
                    help="comma-separated case names of prototype_variants (default: the "
                         "tuned and the held-out ones)")
    ap.add_argument("--plant", default="multibody", choices=("multibody", "prototype"),
                    help="the truths' and the calibrations' plant")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--q", type=int, default=8)
    ap.add_argument("--bias", type=float, default=2e3, help="N")
    ap.add_argument("--starts", default="2,3", help="comma-separated bias starts, s")
    ap.add_argument("--old", action="store_true",
                    help="also the rule before the long window (the short window alone)")
    ap.add_argument("--cache", default=os.path.join("out", "scheck"))
    ap.add_argument("--prepare", action="store_true",
                    help="only make (and cache) the records and virtual runs")
    args = ap.parse_args(argv)
    os.makedirs(args.cache, exist_ok=True)
    avoid_hugepage_stalls()
    cases = _cases(load_preset("paper"))
    settings = CalibrationSettings(plant=args.plant)
    starts = [float(s) for s in args.starts.split(",")]
    calibrations = {}
    print(f"# {args.plant} truths and calibrations; {time.strftime('%Y-%m-%d %H:%M')}; "
          f"windows {FLAG_WINDOW:g} s and {LONG_WINDOW:g} s, {FLAG_SIGMA:g} sigma")
    for name in args.cases.split(","):
        truth_cfg, obs_cfg = cases[name]
        data = _record(args.cache, name, truth_cfg, obs_cfg, args.plant, args.duration, args.q)
        model = build_model(obs_cfg)
        layout = record_layout(model, data)
        runs = _runs(args.cache, obs_cfg, layout, settings)
        if args.prepare:
            continue
        key = config_to_toml(obs_cfg)
        if key not in calibrations:
            t0 = time.perf_counter()
            cal = fit_calibration(model, layout, settings=settings, runs=runs)
            calibrations[key] = cal
            print(f"# calibration for {name}'s configuration: {time.perf_counter() - t0:.0f} s"
                  " wall (from cached runs); moving-mean RMS per sensor (point: "
                  f"{FLAG_WINDOW:g} s / {LONG_WINDOW:g} s, N): " + " ".join(
                      f"{p}:{a:.0f}/{b:.0f}" for p, a, b in
                      zip(cal.points, cal.check_mean_rms, cal.check_long_rms, strict=True)),
                  flush=True)
        cal = calibrations[key]
        rules = [("two windows", cal)]
        if args.old:
            rules.append((f"{FLAG_WINDOW:g} s alone", dataclasses.replace(cal,
                                                                          check_long_rms=None)))
        for rule, c in rules:
            _report(name, rule, c, model, data, args.bias, starts)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
