"""Peak memory of ``chaintension sensors`` against the run's length: block by block (now)
against the whole run loaded (``read_result`` + ``synthesize``, as before issue 16).

Writes face-300-sized result files of the given durations (random-walk tensions about the
steady state, uncompressed so that making them is quick), then runs each way in a fresh
process and prints its peak resident memory (``ru_maxrss``) and that of a process that
only imports the package (the baseline).

    python benchmarks/sensors_memory.py --durations 5,20
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from chaintension.config import load_preset
from chaintension.model.chain import build_model
from chaintension.simulation.blocks import ResultWriter, SimulationBlock
from chaintension.simulation.plants import PlantOutputs

PEAK = "import resource; print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)"
NEW = ("from chaintension.cli import main; import sys; "
       "assert main(['sensors', sys.argv[1], '--out', sys.argv[2]]) == 0; " + PEAK)
OLD = ("import sys, numpy as np; from chaintension.simulation.run import read_result; "
       "from chaintension.config import config_from_toml; "
       "from chaintension.io.sensors import layout_from_config, synthesize, "
       "write_sensor_table; ds = read_result(sys.argv[1]); "
       "cfg = config_from_toml(ds.attrs['config']); "
       "write_sensor_table(synthesize(ds, layout_from_config(cfg), "
       "rng=np.random.default_rng(0)), sys.argv[2]); " + PEAK)
BASE = "import chaintension.cli, chaintension.simulation.run, xarray, netCDF4; " + PEAK


def make_run(path: Path, duration: float) -> None:
    model = build_model(load_preset("face-300"))
    n, b = model.n, 500
    rng = np.random.default_rng(0)
    base = model.steady_state().tension
    count = int(duration * 1000) + 1
    with ResultWriter(path, model, plant="lumped", solver="rk4", compression="none") as w:
        for a in range(0, count, b):
            m = min(b, count - a)
            o = PlantOutputs(tension=base + rng.normal(0, 1e3, (m, n)),
                             velocity=rng.normal(1.3, 0.01, (m, n)),
                             speed=np.full((m, 2), 2.51), torque=np.full((m, 2), 9.6e4))
            w.append(SimulationBlock(start=a, time=(a + np.arange(m)) / 1e3, outputs=o,
                                     states=np.zeros((m, 1))))


def peak_mb(code: str, *args) -> float:
    out = subprocess.run([sys.executable, "-c", code, *map(str, args)], check=True,
                         capture_output=True, text=True).stdout.split()[-1]
    return int(out) / 1024


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", default="5,20", help="seconds of record, comma-separated")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        print(f"baseline (imports only): {peak_mb(BASE):.0f} MB")
        print(f"{'run s':>6} {'file MB':>8} {'block-wise MB':>14} {'whole run MB':>13}")
        for dur in (float(x) for x in args.durations.split(",")):
            run = Path(d) / f"run{dur:g}.nc"
            make_run(run, dur)
            new = peak_mb(NEW, run, Path(d) / "new.csv")
            old = peak_mb(OLD, run, Path(d) / "old.csv")
            print(f"{dur:6g} {run.stat().st_size / 1e6:8.0f} {new:14.0f} {old:13.0f}")
            run.unlink()


if __name__ == "__main__":
    main()
