"""Linear simulator at n = 16,000 elements: wall time per simulated second, repeated.

Run on demand: ``python benchmarks/bench_linear_16k.py [--repeats 3] [--rate 1000] [--json]``.

The face-300 chain lengthened to Ns = 7999 (n = 16,000 elements; a 1.2 km face that
exists only as a benchmark, pretension, rated torque and sprocket inertia scaled with the
length so that its steady state has no slack), ``linear`` plant,
``modal`` integrator, output at ``--rate``. Every repeat times, in this order:

- ``blocks``: :func:`chaintension.simulation.blocks.simulate_blocks`, every element's state and
  every link's tension at every sample, reduced as it goes to the envelope (highest and lowest
  tension of each link): the simulator itself, memory bounded by the block;
- ``file``: :func:`chaintension.simulation.blocks.simulate_to_file`, the same run written to a
  netCDF file in a temporary folder (what ``chaintension simulate`` does): simulator plus
  storage, 16,000 x 2 float64 per sample;
- ``in_memory``: :func:`chaintension.simulation.run.simulate`, the whole run kept in memory
  (states and outputs, 0.38 GB per simulated second at 1 kHz).

Set-up (modes, discretisation) is included in every timing. The baseline of the same run
is ``rk4`` on the same plant, timed once over ``--rk4-window`` simulated seconds, set-up
included; the ratios are ``rk4 / method``.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from chaintension import build_model, load_preset
from chaintension.memory import avoid_hugepage_stalls
from chaintension.simulation.blocks import simulate_blocks, simulate_to_file
from chaintension.simulation.run import simulate
from chaintension.study.bench import lengthened


def _blocks(model, duration, rate):
    hi = lo = None
    for blk in simulate_blocks(model, duration=duration, plant="linear", solver="modal",
                               sample_rate=rate):
        t = blk.outputs.tension
        bh, bl = t.max(axis=0), t.min(axis=0)
        hi = bh if hi is None else np.maximum(hi, bh)
        lo = bl if lo is None else np.minimum(lo, bl)
    return hi, lo


def main(argv=None) -> int:
    avoid_hugepage_stalls()  # see chaintension.memory
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rate", type=float, default=1000.0, help="output samples per s")
    ap.add_argument("--duration", type=float, default=5.0, help="simulated s per repeat")
    ap.add_argument("--rk4-window", type=float, default=0.05, help="simulated s for rk4")
    ap.add_argument("--methods", default="blocks,file,in_memory",
                    help="comma-separated subset of blocks,file,in_memory (in_memory needs "
                         "0.38 GB per simulated s)")
    ap.add_argument("--precision", choices=["double", "single"], default="double",
                    help="storage of the file method's time series")
    ap.add_argument("--json", action="store_true", help="print the report as JSON")
    args = ap.parse_args(argv)
    model = build_model(lengthened(load_preset("face-300"), 16000, scale_loads=True))
    steady = model.steady_state().tension
    t0 = time.perf_counter()
    simulate(model, duration=args.rk4_window, plant="linear", solver="rk4",
             sample_rate=args.rate)
    rk4 = (time.perf_counter() - t0) / args.rk4_window
    methods = args.methods.split(",")
    unknown = set(methods) - {"blocks", "file", "in_memory"}
    if unknown or not methods:
        ap.error(f"--methods: unknown {sorted(unknown)}")
    costs = {m: [] for m in methods}
    file_mb = rss_streamed = None
    hi = lo = None
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeats):
            if "blocks" in costs:
                t0 = time.perf_counter()
                hi, lo = _blocks(model, args.duration, args.rate)
                costs["blocks"].append((time.perf_counter() - t0) / args.duration)
            if "file" in costs:
                t0 = time.perf_counter()
                summary = simulate_to_file(model, Path(tmp) / "run.nc",
                                           duration=args.duration, plant="linear",
                                           solver="modal", sample_rate=args.rate,
                                           precision=args.precision)
                costs["file"].append((time.perf_counter() - t0) / args.duration)
                file_mb = summary.path.stat().st_size / 1e6
                summary.path.unlink()
                hi, lo = summary.tension_max, summary.tension_min
            if rss_streamed is None:
                rss_streamed = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            if "in_memory" in costs:
                t0 = time.perf_counter()
                res = simulate(model, duration=args.duration, plant="linear",
                               solver="modal", sample_rate=args.rate)
                costs["in_memory"].append((time.perf_counter() - t0) / args.duration)
                if hi is not None:  # the three ways give the same run
                    assert np.array_equal(res.outputs.tension.max(axis=0), hi)
                hi, lo = res.outputs.tension.max(axis=0), res.outputs.tension.min(axis=0)
                del res
    report = {
        "n_elements": model.n, "output_rate_hz": args.rate,
        "duration_s": args.duration, "repeats": args.repeats,
        "rk4_s_per_sim_s": rk4, "file_mb_per_repeat": file_mb,
        "file_precision": args.precision,
        "peak_rss_mib_before_in_memory": rss_streamed,
        "tension_range_kN": [float(lo.min() / 1e3), float(hi.max() / 1e3)],
        "steady_tension_range_kN": [float(steady.min() / 1e3), float(steady.max() / 1e3)],
        "methods": {
            name: {"s_per_sim_s": c, "median": statistics.median(c), "worst": max(c),
                   "worst_realtime_factor": 1 / max(c),
                   "rk4_over_median": rk4 / statistics.median(c)}
            for name, c in costs.items()},
    }
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"n = {model.n}, output {args.rate:g} Hz, {args.duration:g} s simulated per repeat, "
          f"tension {report['tension_range_kN'][0]:.1f} to "
          f"{report['tension_range_kN'][1]:.1f} kN over the run (steady state: "
          f"{report['steady_tension_range_kN'][0]:.1f} to "
          f"{report['steady_tension_range_kN'][1]:.1f} kN)")
    print(f"baseline rk4 ({args.rk4_window:g} s window, set-up included): "
          f"{rk4:.1f} s per simulated s")
    print(f"{'method':10s} {'wall s per simulated s, each repeat':40s} {'median':>7s} "
          f"{'worst':>6s} {'worst x real time':>18s} {'rk4/median':>11s}")
    for name, m in report["methods"].items():
        each = ", ".join(f"{c:.2f}" for c in m["s_per_sim_s"])
        print(f"{name:10s} {each:40s} {m['median']:7.3f} {m['worst']:6.3f} "
              f"{m['worst_realtime_factor']:18.2f} {m['rk4_over_median']:11.1f}")
    if file_mb is not None:
        print(f"file: {file_mb:.0f} MB per repeat ({args.precision} precision)")
    print(f"peak RSS of the process before any in_memory run: {rss_streamed:.0f} MiB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
