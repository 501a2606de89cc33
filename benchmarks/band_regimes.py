"""The Kalman observer's 2-sigma coverage before and after the regime band
(:mod:`chaintension.observe.band_regimes`), start-up and steady running apart.

For each conveyor (``face-300`` with 16 sensors, ``paper`` with 8) the band is fitted once,
on a virtual run of the *configured* conveyor (:func:`fit_regime_band`: the lumped plant
through the drive ramp and 2 s beyond, noise seed 2000), for the observer the record gets
by default (:func:`chaintension.observe.design_for_data`). It is then judged on lumped
truths of 9 s (face-300) and 4 s (paper), sampled with the configured 1 % noise (seed 1):

* ``<preset>``: the configured conveyor (the virtual run's own truth: only the sensor
  noise differs, so this is the tuned case);
* ``<preset> coal-30%-off``: 0.7 x the configured coal, and ``<preset> pretension-20%-off``:
  0.8 x the configured pretension; truths the configuration does not describe (held out).

Each row gives, in a window of :func:`chaintension.study.run_windows` (``start-up`` until
the configured ramp ends, ``steady`` after it) and in the record's own break-away (the
band's :meth:`RegimeBand.regime`), the share of samples within 2 sigma overall and its
lowest and highest value over the contact points, before (the steady covariance's 1 sigma)
and after: the factor profile alone (``widen=False``) and with the record's widening
(:meth:`RegimeBand.widening`); ``bar`` says for each whether every point's coverage is
within 90-99 %.

Run ``python benchmarks/band_regimes.py [--presets face-300,paper] [--work DIR]`` (truths are
kept in ``DIR``, ``out/band_regimes`` by default, and reused; about 5 min on two shared
cores with the truths kept, 10 min without).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
import xarray as xr

import chaintension as ct
from chaintension.observe.band_regimes import BandSettings, regime_band_from_run
from chaintension.observe.pipeline import design_for_data
from chaintension.study.evaluate import rms_error, run_windows

SETUP = {"face-300": (16, 9.0), "paper": (8, 4.0)}
VARIANTS = {"": None, " coal-30%-off": ("load", "coal_per_metre", 0.7),
            " pretension-20%-off": ("conveyor", "pretension", 0.8)}


def _variant(cfg, change):
    if change is None:
        return cfg
    section, field, f = change
    part = getattr(cfg, section)
    return cfg.replace(**{section: dataclasses.replace(part, **{field: f * getattr(part, field)})})


def _truth(work: Path, name: str, cfg, duration: float):
    path = work / f"truth-{name.replace(' ', '_')}.nc"
    if not path.exists():
        t0 = time.perf_counter()
        ct.simulate(ct.build_model(cfg), duration=duration,
                    plant="lumped").to_xarray().to_netcdf(path)
        print(f"  truth {name}: {duration:g} s simulated in {time.perf_counter() - t0:.0f} s")
    return xr.open_dataset(path).load()


def _fit(cfg, design):
    """The default band and the profile alone (``widen=False``, fitted without widening),
    both on one virtual run: :func:`fit_regime_band`'s steps, the run made once."""
    s = BandSettings()
    layout = design.system.layout
    duration = float(cfg.drive.ramp_time) + s.steady_s
    t0 = time.perf_counter()
    truth = ct.simulate(ct.build_model(cfg), duration=duration, plant=s.plant,
                        sample_rate=layout.rate).to_xarray()
    res = ct.estimate(design, ct.synthesize(truth, layout, rng=np.random.default_rng(s.seed)))
    run_s = time.perf_counter() - t0
    bands = {w: regime_band_from_run(res, truth, settings=dataclasses.replace(s, widen=w),
                                     fit_s=run_s) for w in (False, True)}
    b = bands[True]
    print(f"  band: {duration:g} s virtual run and its estimate {run_s:.1f} s, the fits "
          f"{bands[True].fit_s - run_s:.1f} s; break-away until {b.breakaway_s:.3g} s "
          f"({b.angle:.3g} rad turned)")
    for w, band in bands.items():
        f = band.factor
        print(f"    widen={w}: factor break-away {f[0].min():.2f}-{f[0].max():.2f} (median "
              f"{np.median(f[0]):.2f}), running {f[1].min():.2f}-{f[1].max():.2f} (median "
              f"{np.median(f[1]):.2f})")
    return bands[False], bands[True]


def _cover(ds, truth, window) -> tuple[float, float, float]:
    e = rms_error(ds, truth, window=window)
    return e.coverage_2sigma, float(e.coverage_points.min()), float(e.coverage_points.max())


def _fmt(c) -> str:
    return f"{100 * c[0]:5.1f} [{100 * c[1]:5.1f}, {100 * c[2]:5.1f}]"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="face-300,paper")
    ap.add_argument("--work", default="out/band_regimes")
    args = ap.parse_args(argv)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    for preset in args.presets.split(","):
        q, duration = SETUP[preset]
        cfg = ct.load_preset(preset)
        model = ct.build_model(cfg)
        layout = ct.layout_from_config(cfg, q=q)
        band = plain = design = None
        for suffix, change in VARIANTS.items():
            name = preset + suffix
            truth = _truth(work, name, _variant(cfg, change), duration)
            data = ct.synthesize(truth, layout, rng=np.random.default_rng(1))
            if design is None:  # the observer of the configured conveyor, for every case
                design, _ = design_for_data(model, data, sensors=cfg.sensors)
                plain, band = _fit(cfg, design)
            res = ct.estimate(design, data)
            before = res.to_xarray()
            after, widened = plain.apply(res).to_xarray(), band.apply(res).to_xarray()
            wide = band.widening(res).max(axis=1)
            print(f"  {name}: the record's widening up to {wide[0]:.3g}x (break-away), "
                  f"{wide[1]:.3g}x (running)")
            windows = run_windows(before)
            brk = band.regime(res)
            if brk.any():
                windows = {"break-away": (float(res.time[0]), float(res.time[brk][-1])),
                           **windows}
            for w, win in windows.items():
                b, a = _cover(before, truth, win), _cover(after, truth, win)
                c = _cover(widened, truth, win)
                ok = "/".join("yes" if x[1] >= 0.9 and x[2] <= 0.99 else "no" for x in (a, c))
                rows.append((name, f"{w} {win[0]:g}-{win[1]:.3g} s", _fmt(b), _fmt(a), _fmt(c),
                             ok))
                print(f"  {name}: {w} before {_fmt(b)} after {_fmt(a)} widened {_fmt(c)}",
                      flush=True)
            del before, after, widened, res, truth, data
    head = ("case", "window", "before: all [min, max] %", "profile: all [min, max] %",
            "profile + widening", "bar")
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    print()
    for r in [head, tuple("-" * w for w in widths), *rows]:
        print("| " + " | ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
