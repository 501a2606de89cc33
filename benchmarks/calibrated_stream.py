"""The calibrated estimator over a stream (the live service's) against the same estimator
over the whole record, on truths the configuration does not describe.

The paper preset, 8 sensors; the 7 virtual runs of the default calibration and two truths
of 5 s, 30 % less coal and 20 % less pretension than configured (as
``calibrated_reduced.py``, whose ``--cache`` file this reads and writes). For each truth:

- ``batch``: :meth:`Calibration.apply` on the whole record (``estimate --observer
  calibrated``);
- ``stream``: :class:`chaintension.observe.calibration_stream.CalibratedStream` in blocks
  of ``--block`` s (the live service's 20 ms), judged over the steady window (after the
  1 s ramp) and over the part of it where the stream's pocket phase is known (after two
  pocket periods of running: 1.7 s on the paper conveyor);
- the stream's compute time per block, p50 / p99 / max (ms), and the real-time factor;
- ``monitor``: the live service itself (:class:`chaintension.live.Monitor` replaying the
  record as fast as it goes, its history files judged), without and with the calibration
  (``monitor --calibration``), its sensor flags and raised alarms.

Errors are judged as ``evaluate`` judges them (the truth low-pass filtered at 20 Hz); RMS
and worst point in % of the mean tension, the 2-sigma coverage overall and its range over
the 146 contact points. ``--plant multibody`` uses the rigid-link plant for both the truths
and the virtual runs.

Run ``python benchmarks/calibrated_stream.py [--plant prototype] [--cache runs.pkl]
[--block 0.02]`` (without a cache the runs and truths cost 2-8 minutes).
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import tempfile
import time

import numpy as np
import xarray as xr
from calibrated_reduced import _runs_and_truths  # run from benchmarks/

from chaintension import build_model, layout_from_config, load_preset
from chaintension.live import Monitor, ReplaySource, history_files
from chaintension.memory import avoid_hugepage_stalls
from chaintension.observe import CalibrationSettings, fit_calibration
from chaintension.observe.calibration_stream import PHASE_SETTLE_PERIODS, CalibratedStream
from chaintension.observe.pipeline import record_layout
from chaintension.study.evaluate import rms_error


def _monitor(cfg, model, data, cal):
    """The live service over the record (as fast as it goes): its history and itself."""
    with tempfile.TemporaryDirectory() as tmp:
        mon = Monitor(cfg, ReplaySource(data, speed=1e6, block=cfg.monitor.block),
                      model=model, history=tmp, calibration=cal)
        asyncio.run(mon.run())
        with xr.open_dataset(history_files(tmp)[0]) as ds:
            return ds.load(), mon


def _row(label, res, truth, window):
    e = rms_error(res if isinstance(res, xr.Dataset) else res.to_xarray(), truth,
                  window=window)
    cp = e.coverage_points
    return (f"| {label} | {window[0]:.2f}-{window[1]:.2f} | {100 * e.rms_relative:.3f} | "
            f"{100 * e.max_rms / e.mean_tension:.3f} | {e.coverage_2sigma:.3f} "
            f"({cp.min():.3f}-{cp.max():.3f}) |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="prototype", choices=("prototype", "multibody"))
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--q", type=int, default=8)
    ap.add_argument("--block", type=float, default=0.02, help="block length, s")
    ap.add_argument("--cache", default=None)
    args = ap.parse_args()
    avoid_hugepage_stalls()
    cfg = load_preset("paper")
    model = build_model(cfg)
    layout = layout_from_config(cfg, q=args.q)
    settings = CalibrationSettings(plant=args.plant)
    runs, truths = _runs_and_truths(cfg, layout, settings, args)
    ramp = float(cfg.drive.ramp_time)
    z = min(cfg.sprocket_head.pockets, cfg.sprocket_tail.pockets)
    known = ramp + PHASE_SETTLE_PERIODS * 2 * np.pi / (z * cfg.drive.speed)
    print(f"# {args.plant} plant, paper conveyor, q = {args.q}, blocks of {args.block:g} s; "
          f"the stream's phase known from {known:.2f} s")
    print("| truth: estimate | window, s | RMS % | worst point % | 2-sigma coverage "
          "(min-max over points) |")
    print("|---|---|---|---|---|")
    for name, (truth, data) in truths.items():
        rlayout = record_layout(model, data)
        cal = fit_calibration(model, rlayout, settings=settings, runs=runs)
        batch = cal.apply(model, data, rlayout)
        stream = CalibratedStream(cal, model, rlayout)
        n = max(1, int(round(args.block * cfg.sensors.rate)))
        outs, cost = [], []
        for blk in (data.rows(i, i + n) for i in range(0, data.time.size, n)):
            t0 = time.perf_counter()
            outs.append(stream.step(blk))
            cost.append(time.perf_counter() - t0)
        live = dataclasses.replace(batch, tension=np.vstack([o.tension for o in outs]),
                                   tension_std=np.vstack([o.tension_std for o in outs]))
        end = float(data.time[-1])
        print(_row(f"{name}: batch", batch, truth, (ramp, end)))
        print(_row(f"{name}: stream", live, truth, (ramp, end)))
        print(_row(f"{name}: batch", batch, truth, (known, end)))
        print(_row(f"{name}: stream", live, truth, (known, end)))
        for label, c_ in (("monitor, Kalman", None), ("monitor, calibrated", cal)):
            hist, mon = _monitor(cfg, model, data, c_)
            print(_row(f"{name}: {label}", hist, truth, (known, end)))
            raised = [a.name for a in mon.alarms.states.values() if a.state != "NORMAL"]
            print(f"#   {name}, {label}: sensors flagged "
                  f"{int((~mon.snapshot().sensor_ok).sum())}, alarms raised "
                  f"{', '.join(raised) or 'none'}", flush=True)
        c = np.array(cost) * 1e3
        print(f"#   {name}: the stream's compute per {args.block * 1e3:g} ms block p50 "
              f"{np.percentile(c, 50):.2f} ms, p99 {np.percentile(c, 99):.2f} ms, max "
              f"{c.max():.2f} ms; {end / c.sum() * 1e3:.1f}x real time; flagged "
              f"{outs[-1].attrs['calibration_flagged']} (batch "
              f"{batch.attrs['calibration_flagged']}); operating step "
              f"{outs[-1].attrs.get('calibration_operating_step')} (batch "
              f"{batch.attrs.get('calibration_operating_step')})", flush=True)


if __name__ == "__main__":
    main()
