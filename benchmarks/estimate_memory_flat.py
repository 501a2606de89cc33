"""Block-wise estimation keeps its memory flat over long records.

Run on demand: ``python benchmarks/estimate_memory_flat.py [MINUTES ...]`` (default 1 and
30). For each record length, a steady-running paper-preset record (8 sensors, 1 % noise,
1 kHz; the record itself is made first and held in memory) is estimated block by block
into a netCDF file (:func:`chaintension.observe.streaming.estimate_to_file`) while a thread
samples the process's resident memory every 0.5 s. Prints the resident memory after the
record was made, the peak during the estimate, and the growth from the first to the last
tenth of the run: flat means a growth of a few MiB whatever the length; then the largest
resident memory in each tenth of the run, in MiB (the profile over the record).
"""

from __future__ import annotations

import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from chaintension import build_model, load_preset
from chaintension.io.sensors import SensorData, layout_from_config
from chaintension.memory import avoid_hugepage_stalls
from chaintension.observe import design_observer
from chaintension.observe.streaming import estimate_to_file


def rss_mib() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def record(model, layout, minutes: float) -> SensorData:
    ss = model.steady_state()
    samples = int(minutes * 60 * layout.rate)
    rng = np.random.default_rng(0)
    t = np.arange(samples) / layout.rate
    ten = ss.tension[list(layout.points)] * (1 + 0.01 * rng.standard_normal((samples, layout.q)))
    spd = ss.sprocket_speed + 0.001 * rng.standard_normal((samples, 2))
    return SensorData(time=t, points=np.array(layout.points), tension=ten, speed=spd,
                      torque=np.tile(ss.torque, (samples, 1)))


def main(argv: list[str]) -> int:
    avoid_hugepage_stalls()
    cfg = load_preset("paper")
    model = build_model(cfg)
    layout = layout_from_config(cfg)
    design = design_observer(model, layout)
    print(f"{'minutes':>7s} {'samples':>9s} {'rss before MiB':>14s} {'peak MiB':>9s} "
          f"{'first tenth':>11s} {'last tenth':>10s} {'growth MiB':>10s} {'x realtime':>10s}")
    for minutes in [float(a) for a in argv] or [1.0, 30.0]:
        data = record(model, layout, minutes)
        before = rss_mib()
        trace: list[tuple[float, float]] = []
        done = threading.Event()

        def sample(trace=trace, done=done) -> None:
            while not done.is_set():
                trace.append((time.perf_counter(), rss_mib()))
                done.wait(0.5)

        th = threading.Thread(target=sample)
        th.start()
        with tempfile.TemporaryDirectory() as tmp:
            res = estimate_to_file(design, data, Path(tmp) / "e.nc")
        done.set()
        th.join()
        rss = np.array([r for _, r in trace])
        tenth = max(1, rss.size // 10)
        first, last = float(rss[:tenth].max()), float(rss[-tenth:].max())
        print(f"{minutes:7g} {data.time.size:9d} {before:14.0f} {rss.max():9.0f} "
              f"{first:11.0f} {last:10.0f} {last - first:10.1f} {res.realtime_factor:10.3g}")
        tenths = [float(part.max()) for part in np.array_split(rss, 10) if part.size]
        print("        rss by tenth of the run (MiB): "
              + " ".join(f"{r:.0f}" for r in tenths), flush=True)
        del data
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
