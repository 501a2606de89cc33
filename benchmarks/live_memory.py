"""Memory of the live service over a long accelerated replay: does the RSS stay flat?

A short record of steady running (``--record`` s of lumped truth after ``--settle`` s,
the start-up ramp and a little more) is looped, each pass shifted in time after the
previous one so that the stream is continuous and with fresh sensor noise (the same noise
every pass made each channel's largest reading recur once a pass, and the fault monitor's
saturation rule flagged every sensor after 24 passes, 96 s of stream: the rest of the
hour was a monitor without measurements), and fed to :class:`chaintension.live.Monitor`
as fast as it takes it, with the alarms and, with ``--history``, rolling history files;
the resident set size is sampled every ``--every`` s of wall time. The sensors flagged by
the end are printed (none is expected). Reported: RSS after the first
``--warm`` minutes of stream and at the end, and the growth per hour of stream between.

    python benchmarks/live_memory.py --preset face-300 --hours 1      # the issue's check
    python benchmarks/live_memory.py --preset paper --hours 0.2       # a quicker look
    python benchmarks/live_memory.py --wall 3600 --log rss.csv        # what an hour of
                                                                      # wall time gives

The slope is a least-squares fit over the samples after the warm-up, with its standard
error from the residuals (samples taken every ``--every`` s are correlated, so the error
is a lower bound: the fit over the first and the second half of the samples is printed
too, for a sense of its spread). ``--tracemalloc N`` lists the N source lines whose
Python allocations grew most from the end of the warm-up to the end (slow: a diagnosis,
not the figure).
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import resource
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from chaintension.config import load_preset
from chaintension.io.sensors import SensorData, layout_from_config, synthesize
from chaintension.live import Monitor, ReplaySource
from chaintension.live.sources import SourceBlock, SourceStats
from chaintension.memory import avoid_hugepage_stalls
from chaintension.model.chain import build_model
from chaintension.simulation.run import simulate


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 1e6


class LoopSource:
    """``truth`` sampled by ``layout`` again and again, each pass after the last and with
    fresh noise, until ``seconds`` of stream (or ``wall`` s of wall time)."""

    def __init__(self, truth, layout, seconds: float, block: float,
                 wall: float = float("inf"), seed: int = 0) -> None:
        self.truth, self.layout, self.seconds, self.block = truth, layout, seconds, block
        self.deadline = time.time() + wall
        self.rng = np.random.default_rng(seed)
        self.name, self.stats = "loop", SourceStats()
        t = truth["time"].values
        self.t0, self.dt = float(t[0]), float(t[1] - t[0])
        self.span = float(t[-1] - t[0]) + self.dt
        self.points, self.rate = tuple(int(p) for p in layout.points), 1.0 / self.dt

    async def blocks(self):
        k = 0
        while k * self.span < self.seconds and time.time() < self.deadline:
            data = synthesize(self.truth, self.layout, rng=self.rng)
            shifted = SensorData(time=data.time - self.t0 + k * self.span, points=data.points,
                                 tension=data.tension, speed=data.speed, torque=data.torque)
            async for blk in ReplaySource(shifted, speed=1e12, block=self.block).blocks():
                self.stats.samples += blk.data.time.size
                yield SourceBlock(data=blk.data, wall=np.full(blk.wall.size, time.time()))
            k += 1

    async def close(self) -> None:
        pass


def fit(s: np.ndarray) -> tuple[float, float]:
    """Slope of RSS (MB) over stream time (h) and its standard error, MB/h."""
    x, y = s[:, 0] / 3600, s[:, 1]
    (slope, icept), cov = np.polyfit(x, y, 1, cov=True) if len(s) > 3 else \
        (np.polyfit(x, y, 1), np.full((2, 2), np.nan))
    return float(slope), float(np.sqrt(cov[0, 0]))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="face-300")
    p.add_argument("--hours", type=float, default=1.0, help="hours of stream")
    p.add_argument("--record", type=float, default=4.0,
                   help="s of truth to loop (made a whole number of sprocket pockets)")
    p.add_argument("--settle", type=float, default=None,
                   help="s of truth left out before the record (default: the start-up "
                        "ramp + 2 s)")
    p.add_argument("--warm", type=float, default=2.0, help="minutes of stream before the "
                                                           "baseline RSS")
    p.add_argument("--every", type=float, default=5.0, help="RSS sample period, s of wall")
    p.add_argument("--history", action="store_true", help="write rolling history files")
    p.add_argument("--history-rate", type=float, default=None, metavar="HZ",
                   help="[monitor] history_rate for this run (default: the preset's; 0: "
                        "every sample)")
    p.add_argument("--wall", type=float, default=float("inf"),
                   help="stop after this many s of wall time (at the end of a pass)")
    p.add_argument("--log", default="", help="write (stream s, RSS MB) to this CSV as it goes")
    p.add_argument("--tracemalloc", type=int, default=0, metavar="N",
                   help="list the N lines whose allocations grew most after the warm-up")
    args = p.parse_args()
    avoid_hugepage_stalls()
    cfg = load_preset(args.preset)
    if args.history_rate is not None:
        cfg = cfg.replace(monitor=dataclasses.replace(cfg.monitor,
                                                      history_rate=args.history_rate))
    model = build_model(cfg)
    settle = cfg.drive.ramp_time + 2.0 if args.settle is None else args.settle
    truth = simulate(model, duration=settle + args.record + 1.0, plant="lumped",
                     sample_rate=cfg.sensors.rate).to_xarray()
    # a whole number of pockets of the head sprocket's rotation (the polygon action's
    # period) at the record's own speed, so that each pass joins the next without a step:
    # a step at one sensor is a jump the fault monitor rejects until the channel is
    # flagged (4.0 s on face-300 flagged a sensor at the first join)
    t = truth["time"].values
    omega = float(np.mean(np.abs(truth["speed"].values[t >= settle])))
    pocket = 2 * np.pi / cfg.sprocket_head.pockets / omega
    record = max(1, round(args.record / pocket)) * pocket
    steady = truth.sel(time=slice(settle, settle + record - 0.5 / cfg.sensors.rate)).copy(
        deep=True)
    del truth  # the settling part is not looped: its memory is not the service's
    samples: list[tuple[float, float]] = []
    with tempfile.TemporaryDirectory() as tmp:
        mon = Monitor(cfg, LoopSource(steady, layout_from_config(cfg), 3600 * args.hours,
                                      cfg.monitor.block, wall=args.wall),
                      model=model, history=tmp if args.history else None)
        log = open(args.log, "w") if args.log else None  # noqa: SIM115 - closed below
        if args.tracemalloc:
            tracemalloc.start(8)
        snaps = {}

        async def run():
            task = asyncio.create_task(mon.run())
            t0 = time.time()
            while not task.done():
                stream = mon.report.stream_end - mon.report.stream_start
                samples.append((stream, rss_mb()))
                if log is not None:
                    log.write(f"{time.time() - t0:.1f},{stream:.3f},{samples[-1][1]:.2f}\n")
                    log.flush()
                if args.tracemalloc and "warm" not in snaps and stream >= 60 * args.warm:
                    snaps["warm"] = tracemalloc.take_snapshot()
                await asyncio.wait({task}, timeout=args.every)
            return task.result(), time.time() - t0


        report, wall = asyncio.run(run())
        if args.tracemalloc and "warm" in snaps:
            end = tracemalloc.take_snapshot()
            print(f"grown most after the warm-up (tracemalloc, top {args.tracemalloc}):")
            for stat in end.compare_to(snaps["warm"], "traceback")[:args.tracemalloc]:
                print(f"  {stat.size_diff / 1e6:+.3f} MB in {stat.count_diff:+d} blocks")
                for line in stat.traceback.format()[-6:]:
                    print("   ", line)
        if log is not None:
            log.close()
        written = sum(f.stat().st_size for f in Path(tmp).iterdir()) if args.history else 0
    samples.append((report.stream_end - report.stream_start, rss_mb()))
    s = np.array([x for x in samples if np.isfinite(x[0])])
    warm = s[s[:, 0] >= 60 * args.warm]
    print(f"{args.preset}: {report.samples} samples = {s[-1, 0] / 3600:.3f} h of stream in "
          f"{wall:.0f} s of wall ({s[-1, 0] / wall:.2f}x real time); sensors flagged: "
          f"{[n for n, f in zip(mon.design.system.names, mon._estimator.flagged) if f]}")
    if args.history:
        span = s[-1, 0]
        print(f"history at {cfg.monitor.history_rate:g} Hz (0: every sample): "
              f"{written / 1e6:.0f} MB for {span:.0f} s of stream, {written / span / 1e6:.2f} "
              f"MB a second of stream, {written / span * 3600 / 1e9:.2f} GB an hour")
    if len(warm) >= 6:
        slope, err = fit(warm)
        half = len(warm) // 2
        first, second = fit(warm[:half])[0], fit(warm[half:])[0]
        print(f"RSS after {args.warm:g} min of stream {warm[0, 1]:.0f} MB, at the end "
              f"{warm[-1, 1]:.0f} MB, peak {s[:, 1].max():.0f} MB; growth "
              f"{slope:.1f} +- {err:.1f} MB per hour of stream (fit over {len(warm)} "
              f"samples, {(warm[-1, 0] - warm[0, 0]) / 60:.1f} min of stream; first half "
              f"{first:.1f}, second half {second:.1f} MB/h)")
    else:
        print(f"too short for a trend: RSS {s[0, 1]:.0f} -> {s[-1, 1]:.0f} MB")


if __name__ == "__main__":
    main()
