"""Sweep engine: the same 16-cell sweep on a local Dask cluster of one and of two workers.

In one run: the sweep (a grid of pretension x coal load, lumped truth, Kalman estimate,
about a second or two of work per cell on a short conveyor) with one worker, then with
two, each from an empty cell store. Prints wall seconds (cluster start separate), the
speed-up (target >= 1.7) and the engine's overhead per cell: the one-worker run's wall
time after the cluster is up, less the cells' own compute time, per cell.

Usage::

    python benchmarks/bench_sweep.py                 # 16 cells, 1 and 2 workers
    python benchmarks/bench_sweep.py --cells 24 --duration 2.0

The speed-up needs two idle cores: the load average is printed before and after. On a
shared Linux machine with the scheduler's autogroups (``/proc/sys/kernel/sched_autogroup_
enabled`` = 1) CPU time is shared between sessions, not processes: a local cluster's
workers all live in the caller's session and, on a busy machine, share its one slice.
``--external`` starts a ``dask scheduler`` and the workers as processes of their own
sessions (as workers on their own machines would be), bound to 127.0.0.1, and runs the
same sweep through ``--scheduler``; every process it starts is stopped at the end.
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path

from chaintension.study.sweep import run_sweep
from chaintension.study.sweep_spec import sweep_from_toml


def sweep_text(cells: int, duration: float) -> str:
    half = cells // 2
    pre = ", ".join(f"{40e3 + 2e3 * k:.0f}.0" for k in range(half))
    return f"""
[sweep]
preset = "paper"
duration = {duration}
window = [{duration * 0.75}, {duration}]

[fixed]
"conveyor.centre_distance" = 3.648
"truth.solver" = "bdf"

[grid]
"conveyor.pretension" = [{pre}]
"load.coal_per_metre" = [100.0, 200.0]
"""


@contextmanager
def external_cluster(workers: int):
    """A ``dask scheduler`` and ``workers`` ``dask worker`` processes on 127.0.0.1, each
    in its own session; stopped on exit."""
    from distributed import Client

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    exe = str(Path(sys.executable).with_name("dask"))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                 start_new_session=True)
    procs = [subprocess.Popen([exe, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--dashboard-address", "127.0.0.1:0"], **quiet)]
    try:
        for k in range(workers):
            procs.append(subprocess.Popen([exe, "worker", address, "--host", "127.0.0.1",
                                           "--nthreads", "1", "--no-nanny", "--no-dashboard",
                                           "--dashboard-address", "127.0.0.1:0",
                                           "--name", f"bench{k}"], **quiet))
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(workers, timeout=120)
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=16)
    ap.add_argument("--duration", type=float, default=1.5, help="s of truth per cell")
    ap.add_argument("--external", action="store_true",
                    help="workers as processes of their own sessions, through --scheduler")
    args = ap.parse_args()
    spec = sweep_from_toml(sweep_text(args.cells, args.duration))
    print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; "
          f"{len(spec.cells)} cells; "
          f"{'external workers (own sessions)' if args.external else 'local cluster'}")
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            out = Path(tmp) / f"w{workers}.nc"
            if args.external:
                with external_cluster(workers) as address:
                    run = run_sweep(spec, out, scheduler=address, progress=False)
            else:
                run = run_sweep(spec, out, n_workers=workers, progress=False)
            runs[workers] = run
            compute = run.wall_s - run.connect_s
            print(f"{workers} worker(s): {run.wall_s:.1f} s wall, cluster start "
                  f"{run.connect_s:.1f} s, cells {compute:.1f} s, sum of cell times "
                  f"{run.cell_s:.1f} s ({run.cell_s / run.computed:.2f} s a cell)")
    one, two = runs[1], runs[2]
    speedup = (one.wall_s - one.connect_s) / (two.wall_s - two.connect_s)
    overhead = ((one.wall_s - one.connect_s) - one.cell_s) / one.computed
    print(f"speed-up two workers / one (cluster start excluded): {speedup:.2f} "
          f"(target 1.7); with the start: {one.wall_s / two.wall_s:.2f}")
    print(f"engine overhead per cell (one worker, after start): {overhead * 1e3:.0f} ms "
          f"({overhead / (one.cell_s / one.computed) * 100:.1f} % of a cell)")
    print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
