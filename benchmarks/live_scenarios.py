"""Alarm scenarios: is each event detected, after how long, located how well; false alarms
over a healthy replay.

Each case is a lumped truth run of the preset with one ``[[scenario]]`` event (chain
breaks at ``--links``, a jam, a coal heap, a pretension loss), sampled by the configured
sensors and replayed as fast as the monitor takes it (the alarm times are stream times,
so the pace does not change them). The healthy case is the same run without the event:
every alarm it raises is a false alarm. Location error is along the loop (m), the shorter way round.

    python benchmarks/live_scenarios.py                         # paper, 5 events
    python benchmarks/live_scenarios.py --links 20 100 --healthy 60
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses

import numpy as np

from chaintension.config import ScenarioSpec, load_preset
from chaintension.io.sensors import layout_from_config, synthesize
from chaintension.live import Monitor, ReplaySource
from chaintension.model.chain import build_model
from chaintension.simulation.run import simulate


def replay(cfg, model, duration: float, seed: int = 0):
    truth = simulate(model, duration=duration, plant="lumped",
                     sample_rate=cfg.sensors.rate).to_xarray()
    data = synthesize(truth, layout_from_config(cfg), rng=np.random.default_rng(seed))
    mon = Monitor(cfg, ReplaySource(data, speed=1e9, block=cfg.monitor.block), model=model)
    asyncio.run(mon.run())
    return mon


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="paper")
    p.add_argument("--links", type=int, nargs="+", default=[20, 100])
    p.add_argument("--at", type=float, default=2.5, help="event time, s")
    p.add_argument("--after", type=float, default=1.0, help="s of run after the event")
    p.add_argument("--healthy", type=float, default=30.0, help="s of healthy replay")
    args = p.parse_args()
    base = load_preset(args.preset)
    model = build_model(base)
    pos = model.table.contact_position
    loop = float(pos[-1] + (pos[1] - pos[0]))
    print("| scenario | at | position m | expected alarm | detected | delay ms | located m | "
          "error m | alarms raised after the event |")
    print("|---|---|---|---|---|---|---|---|---|")
    cases = [(ScenarioSpec("chain_break", args.at, link), "chain_break") for link in args.links]
    cases += [(ScenarioSpec("jam", args.at, args.links[0], factor=200.0), "jam"),
              (ScenarioSpec("coal_heap", args.at, args.links[-1], factor=5.0, length=2.0),
               "over_tension_warning"),
              (ScenarioSpec("pretension_loss", args.at, rate=0.5), "slack_chain")]
    for event, expected in cases:
        cfg = dataclasses.replace(base, scenarios=(event,))
        mon = replay(cfg, build_model(cfg), args.at + args.after)
        st = mon.alarms.states[expected]
        hit = np.isfinite(st.time) and st.time >= args.at
        placed = event.kind != "pretension_loss"
        err = abs(st.position - pos[event.link]) if hit and placed else np.nan
        err = min(err, loop - err) if np.isfinite(err) else np.nan
        after = sorted({e.name for e in mon.alarms.events
                        if e.after == "UNACK" and e.time >= args.at})
        print(f"| {event.kind} | {'link ' + str(event.link) if placed else '-'} | "
              f"{pos[event.link] if placed else float('nan'):.2f} | {expected} | "
              f"{'yes' if hit else 'NO'} | "
              f"{1e3 * (st.time - args.at) if hit else float('nan'):.0f} | "
              f"{st.position if hit else float('nan'):.2f} | {err:.2f} | "
              f"{', '.join(after) or '-'} |", flush=True)
    mon = replay(base, model, args.healthy, seed=1)
    raised = [e for e in mon.alarms.events if e.after == "UNACK"]
    names = sorted({e.name for e in raised})
    print(f"\nhealthy replay, {args.healthy:g} s: {len(raised)} alarms raised"
          + (f" ({', '.join(f'{n} at {e.time:.2f} s' for n, e in ((e.name, e) for e in raised))})"
             if raised else "") + (f"; kinds {names}" if names else ""))


if __name__ == "__main__":
    main()
