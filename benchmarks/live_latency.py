"""Live latency: from a sample's time stamp to its estimate being published, p50 / p99.

For each preset a lumped truth run is sampled by the configured sensors (1 kHz) and
replayed at real time (``--speed``) through :class:`chaintension.live.Monitor` (the
estimator in blocks of ``[monitor] block``, the alarms, the history files when
``--history``); the lag of every sample, from when it was due to when its block's
snapshot was made, is recorded by the monitor (:class:`chaintension.live.LatencyStats`).
The baseline, measured in the same run on the same data, is the batch estimator's cost
per sample (:func:`chaintension.observe.estimate`, streaming path, one BLAS thread as the
service runs it); the table gives the live throughput headroom against it.

    python benchmarks/live_latency.py                       # paper and face-300, 20 s each
    python benchmarks/live_latency.py --presets paper --seconds 10 --history /tmp/h
    python benchmarks/live_latency.py --presets paper --calibration CAL.nc

With ``--calibration`` (a calibration of the preset's conveyor, ``chaintension calibrate``)
each preset runs twice in the same process, without it and with it (``monitor
--calibration``: the calibrated estimator over the stream beside the Kalman observer).
"""

from __future__ import annotations

import argparse
import asyncio
import tempfile
import time

import numpy as np
from threadpoolctl import threadpool_limits

from chaintension.config import load_preset
from chaintension.io.sensors import layout_from_config, synthesize
from chaintension.live import Monitor, ReplaySource
from chaintension.memory import avoid_hugepage_stalls
from chaintension.model.chain import build_model
from chaintension.observe.estimator import Estimator, run_rows
from chaintension.simulation.run import simulate


def case(preset: str, seconds: float, speed: float, history: str | None,
         calibration=None) -> dict:
    cfg = load_preset(preset)
    model = build_model(cfg)
    t0 = time.perf_counter()
    truth = simulate(model, duration=seconds, plant="lumped",
                     sample_rate=cfg.sensors.rate).to_xarray()
    sim_s = time.perf_counter() - t0
    data = synthesize(truth, layout_from_config(cfg), rng=np.random.default_rng(0))
    src = ReplaySource(data, speed=speed, block=cfg.monitor.block)
    mon = Monitor(cfg, src, model=model, history=history, calibration=calibration)
    t0 = time.perf_counter()
    report = asyncio.run(mon.run())
    live_s = time.perf_counter() - t0
    # baseline: the same estimator over the same rows, no pacing, no alarms, no history,
    # with one BLAS thread as the service holds it (two threads spin on each other on two
    # busy cores: 1.1 ms a sample on face-300 against the service's 0.5)
    est = Estimator(mon.design)
    block = max(1, int(round(cfg.monitor.block * cfg.sensors.rate)))
    with threadpool_limits(limits=1, user_api="blas"):
        t0 = time.perf_counter()
        for a in range(0, data.time.size, block):
            run_rows(est, data, a, min(a + block, data.time.size))
        batch_s = time.perf_counter() - t0
    per_sample_batch = batch_s / data.time.size
    return {"preset": preset, "points": model.n, "states": mon.design.system.n_states,
            "observer": f"{mon.design.name}/{mon.design.system.kind}"
                        + ("" if calibration is None else " + calibrated"),
            "samples": report.samples, "sim_s": sim_s, "live_s": live_s,
            "p50_ms": 1e3 * report.lag_p50, "p99_ms": 1e3 * report.lag_p99,
            "max_ms": 1e3 * report.lag_max, "queue_max": report.queue_max,
            "batch_us_per_sample": 1e6 * per_sample_batch,
            "headroom": (1.0 / cfg.sensors.rate) / per_sample_batch}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--presets", nargs="+", default=["paper", "face-300"])
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--speed", type=float, default=1.0)
    p.add_argument("--history", default=None, help="directory for history files")
    p.add_argument("--calibration", default=None, metavar="CAL.nc",
                   help="also run each preset with this calibration (its conveyor's)")
    args = p.parse_args()
    cal = None
    if args.calibration:
        from chaintension.observe.calibration_file import read_calibration

        cal = read_calibration(args.calibration)
    avoid_hugepage_stalls()
    rows = []
    variants = (None,) if cal is None else (None, cal)  # without the calibration first
    for preset, calibration in ((p_, c) for p_ in args.presets for c in variants):
        hist = args.history
        with tempfile.TemporaryDirectory() as tmp:
            r = case(preset, args.seconds, args.speed, None if hist is None else
                     f"{hist}/{preset}" if hist != "tmp" else tmp, calibration)
        rows.append(r)
        print(f"{r['preset']}: {r['points']} points, {r['states']} states "
              f"({r['observer']}), {r['samples']} samples at {args.speed:g}x real time: "
              f"lag p50 {r['p50_ms']:.1f} ms, p99 {r['p99_ms']:.1f} ms, max "
              f"{r['max_ms']:.1f} ms, queue peak {r['queue_max']}; baseline batch "
              f"{r['batch_us_per_sample']:.0f} us/sample = {r['headroom']:.2f}x the sample "
              f"interval's budget; p99 / 50 ms target = {r['p99_ms'] / 50:.2f}",
              flush=True)
    print("\n| preset | points | observer | p50 ms | p99 ms | max ms | batch us/sample | "
          "headroom | p99/target |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['preset']} | {r['points']} | {r['observer']} | {r['p50_ms']:.1f} | "
              f"{r['p99_ms']:.1f} | {r['max_ms']:.1f} | {r['batch_us_per_sample']:.0f} | "
              f"{r['headroom']:.2f}x | {r['p99_ms'] / 50:.2f} |")


if __name__ == "__main__":
    main()
