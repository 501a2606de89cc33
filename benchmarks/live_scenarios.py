"""The scenario table: is each event detected, after how long, located how well; false
alarms over a healthy replay; for the lumped and the prototype truth.

Each case is a truth run of the preset (``--plants``) with one ``[[scenario]]`` event,
sampled by the configured sensors and replayed to :class:`chaintension.live.Monitor` as
fast as it takes it (alarm times are stream times, so the pace does not change them), with
the preset's ``[monitor]`` settings. Delay: from the event to the expected alarm's raise.
Location error: from the event's place (the broken contact point, the jam's element, the
heap's stretch: 0 inside it) along the loop, the shorter way round. The events come at
``--at`` (6.5 s: after the ramp, ``settle_time`` and ``heap_window``, when the heap and
load-sharing alarms are armed); the pretension-loss case starts once the band's
reference is learned (ramp + ``settle_time`` + ``pretension_window``) and runs
``--pretension-after`` s (5 % per second: the estimate follows with a lag). The
estimate's error is the RMS of estimate minus truth over the contact points in the last
0.5 s, as a share of the mean truth tension.

The healthy replay: ``--record`` s of steady running (after the start-up) looped for
``--healthy`` minutes of stream, every pass after the last and with fresh sensor noise
(seeded); every alarm it raises is a false alarm. The joins of the loop are measured (the
largest tension step between a pass's end and the next's start, against the noise): the
lumped plant runs steadily, so they are seamless; the prototype's chordal ripple is not
periodic in the record, so its joins step.

    python benchmarks/live_scenarios.py                                 # the issue's table
    python benchmarks/live_scenarios.py --plants lumped --healthy 1     # a quicker look
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import time

import numpy as np

from chaintension.config import ScenarioSpec, load_preset
from chaintension.io.sensors import SensorData, layout_from_config, synthesize
from chaintension.live import Monitor, ReplaySource, service
from chaintension.live.sources import SourceBlock, SourceStats
from chaintension.model.chain import build_model
from chaintension.observe.estimator import run_rows
from chaintension.simulation.run import simulate


def truth_run(cfg, plant: str, duration: float):
    return simulate(build_model(cfg), duration=duration, plant=plant,
                    sample_rate=cfg.sensors.rate).to_xarray()


def monitor(cfg, model, source, keep: float = 0.0):
    """Run the service; with ``keep``, its estimate over the last ``keep`` s of stream
    (``mon.kept``: time, tension)."""
    mon = Monitor(cfg, source, model=model)
    kept: list = []
    if keep > 0:
        process = mon._process

        def capture(blk):
            snap = process(blk)
            kept.append(mon.last_block)
            while kept and kept[-1][0][-1] - kept[0][0][-1] > keep:
                kept.pop(0)
            return snap

        def run_rows_kept(est, data, a, b):
            res = run_rows(est, data, a, b)
            mon.last_block = (res.time, res.tension)
            return res

        mon._process = capture
        service.run_rows = run_rows_kept
    asyncio.run(mon.run())
    service.run_rows = run_rows
    if kept:
        mon.kept = (np.concatenate([k[0] for k in kept]), np.vstack([k[1] for k in kept]))
    return mon


class LoopSource:
    """A steady record played again and again for ``seconds``, fresh noise every pass."""

    def __init__(self, truth, layout, seconds: float, block: float) -> None:
        self.truth, self.layout, self.seconds, self.block = truth, layout, seconds, block
        self.name, self.stats = "loop", SourceStats()
        self.points = tuple(int(p) for p in layout.points)
        t = truth["time"].values
        self.dt = float(t[1] - t[0])
        self.rate = 1.0 / self.dt
        self.span = float(t[-1] - t[0]) + self.dt

    async def blocks(self):
        k = 0
        t0 = float(self.truth["time"].values[0])
        while k * self.span < self.seconds:
            data = synthesize(self.truth, self.layout, rng=np.random.default_rng(100 + k))
            shifted = SensorData(time=data.time - t0 + k * self.span, points=data.points,
                                 tension=data.tension, speed=data.speed, torque=data.torque)
            async for blk in ReplaySource(shifted, speed=1e12, block=self.block).blocks():
                self.stats.samples += blk.data.time.size
                yield SourceBlock(data=blk.data, wall=np.full(blk.wall.size, time.time()))
            k += 1

    async def close(self) -> None:
        pass


def loop_distance(a: float, b: float, loop: float) -> float:
    d = abs(a - b) % loop
    return min(d, loop - d)


def cases(base, args, model):
    """(event, expected alarm, place (start, end) m or None)."""
    t = model.table
    pos, epos = t.contact_position, t.element_position
    n = t.n
    brk, jam = args.links[-1] % n, args.links[0] % n
    # the pretension band needs its reference: learned over pretension_window once the
    # alarms arm, settle_time after the ramp
    mon = base.monitor
    late = max(args.at, base.drive.ramp_time + mon.settle_time + mon.pretension_window + 0.5)
    heap_link = args.links[-1] % n
    return [
        (ScenarioSpec("chain_break", args.at, brk), "chain_break", (pos[brk], pos[brk])),
        (ScenarioSpec("jam", args.at, jam, factor=1000.0), "jam", (epos[jam], epos[jam])),
        (ScenarioSpec("coal_heap", args.at, heap_link, factor=5.0, length=2.0), "coal_heap",
         (pos[heap_link], pos[heap_link] + 2.0)),
        (ScenarioSpec("pretension_loss", late, rate=0.05), "pretension_low", None),
        (ScenarioSpec("unequal_speeds", args.at, factor=1.01), "load_imbalance", None),
        # the same coal, lying from the head's end to the tail's (twice the mean at the tail)
        (ScenarioSpec("load_profile", args.at, profile=(
            (0.0, 0.0), (base.conveyor.centre_distance, 2 * base.load.coal_per_metre))),
         "-", None),
    ]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="paper")
    p.add_argument("--plants", nargs="+", default=["lumped", "prototype"])
    p.add_argument("--links", type=int, nargs="+", default=[20, 100],
                   help="jam at the first, break and heap at the last")
    p.add_argument("--at", type=float, default=6.5,
                   help="event time, s (after the ramp, settle_time and heap_window)")
    p.add_argument("--after", type=float, default=1.0, help="s of run after the event")
    p.add_argument("--pretension-after", type=float, default=5.0,
                   help="s of run after the (slow) pretension loss")
    p.add_argument("--healthy", type=float, default=10.0, help="minutes of healthy replay")
    p.add_argument("--record", type=float, default=4.0, help="s of steady truth looped")
    p.add_argument("--no-cases", action="store_true", help="only the healthy replay")
    p.add_argument("--no-healthy", action="store_true", help="only the event cases")
    args = p.parse_args()
    base = load_preset(args.preset)
    model = build_model(base)
    loop = float(model.table.loop_length)
    print("| plant | scenario | expected alarm | detected | delay ms | located m | error m | "
          "estimate error % | alarms raised after the event |")
    print("|---|---|---|---|---|---|---|---|---|", flush=True)
    for plant in args.plants if not args.no_cases else ():
        for event, expected, place in cases(base, args, model):
            cfg = dataclasses.replace(base, scenarios=(event,))
            t0 = time.perf_counter()
            after = args.pretension_after if event.kind == "pretension_loss" else args.after
            truth = truth_run(cfg, plant, event.time + after)
            data = synthesize(truth, layout_from_config(cfg), rng=np.random.default_rng(0))
            mon = monitor(cfg, model, ReplaySource(data, speed=1e12, block=cfg.monitor.block),
                          keep=0.5)
            raised = [e for e in mon.alarms.events
                      if e.after == "UNACK" and e.time >= event.time]
            first = {}
            for e in raised:
                first.setdefault(e.name, e.state)
            st = first.get(expected)
            hit = st is not None
            err = np.nan
            if hit and place is not None and np.isfinite(st.position):
                a, b = place
                inside = a <= st.position <= b
                err = 0.0 if inside else min(loop_distance(st.position, a, loop),
                                             loop_distance(st.position, b, loop))
            et, etension = mon.kept
            tt = truth["tension"].sel(time=et, method="nearest").values
            rms = float(np.sqrt(np.mean((etension - tt) ** 2)) / np.mean(tt))
            names = sorted(first)
            print(f"| {plant} | {event.kind} at {event.time:g} s | {expected} | "
                  f"{'yes' if hit else ('-' if expected == '-' else 'NO')} | "
                  f"{1e3 * (st.time - event.time) if hit else float('nan'):.0f} | "
                  f"{st.position if hit else float('nan'):.2f} | {err:.2f} | "
                  f"{100 * rms:.1f} | {', '.join(names) or '-'} |  "
                  f"<!-- {time.perf_counter() - t0:.0f} s -->", flush=True)
    for plant in args.plants if not args.no_healthy else ():
        t0 = time.perf_counter()
        run = truth_run(base, plant, 2.0 + args.record)
        steady = run.sel(time=slice(2.0, None))
        ten = steady["tension"].values
        sig = base.sensors.tension_noise * float(np.mean(ten))
        join = float(np.max(np.abs(ten[0] - ten[-1])))
        src = LoopSource(steady, layout_from_config(base), 60 * args.healthy,
                         base.monitor.block)
        mon = monitor(base, model, src)
        raised = [e for e in mon.alarms.events if e.after == "UNACK"]
        kinds = sorted({e.name for e in raised})
        span = mon.report.stream_end - mon.report.stream_start
        print(f"\n{plant}: healthy replay {span / 60:.1f} min ({args.record:g} s looped, "
              f"largest tension step at a join {join:.0f} N = {join / sig:.1f} noise "
              f"levels): {len(raised)} alarms raised"
              + (f" ({', '.join(f'{e.name} at {e.time:.2f} s' for e in raised[:10])})"
                 if raised else "") + (f"; kinds {kinds}" if kinds else "")
              + f"  [{time.perf_counter() - t0:.0f} s]", flush=True)


if __name__ == "__main__":
    main()
