"""Many clients on the live page for minutes: the server's memory must not grow.

Starts ``chaintension page --history DIR --play 0,END`` (a real server, in its own process,
playing an estimate into the live views in a loop), connects ``--clients`` WebSocket
clients (``--slow`` of them read one frame every ``--slow-every`` s, as a stalled screen
would), and samples the server's resident memory every ``--every`` s for ``--minutes``.
Prints a table (time, server RSS, frames per second of the fast clients, frames of the
slow ones, clients still connected) and the RSS growth from the end of the first minute to
the end: with bounded queues per client it stays within noise.

    python benchmarks/page_clients.py --minutes 5 --clients 20 --slow 4
"""

from __future__ import annotations

import argparse
import asyncio
import json
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import websockets

import chaintension as ct


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def make_history(folder: Path, preset: str, duration: float) -> float:
    cfg = ct.load_preset(preset)
    model = ct.build_model(cfg)
    truth = ct.simulate(model, duration=duration, plant="linear" if preset != "paper"
                        else "lumped", solver="modal" if preset != "paper" else None)
    truth = truth.to_xarray()
    data = ct.synthesize(truth, ct.layout_from_config(cfg), rng=np.random.default_rng(0))
    ct.estimate_from_data(model, data).to_xarray().to_netcdf(folder / "estimate-000.nc")
    return float(truth["time"].values[-1])


async def client(port: int, counts: list, k: int, delay: float, stop: asyncio.Event,
                 alive: list) -> None:
    async with websockets.connect(f"ws://127.0.0.1:{port}/ws", max_size=2**24) as ws:
        alive[k] = True
        try:
            while not stop.is_set():
                msg = await asyncio.wait_for(ws.recv(), timeout=30)
                if json.loads(msg).get("type") == "frame":
                    counts[k] += 1
                if delay:
                    await asyncio.sleep(delay)
        except (TimeoutError, websockets.ConnectionClosed):
            pass
        finally:
            alive[k] = False


async def main(args) -> int:
    work = Path(tempfile.mkdtemp(prefix="page-clients-"))
    end = make_history(work, args.preset, args.duration)
    port = free_port()
    server = subprocess.Popen([sys.executable, "-m", "chaintension.cli", "page", "--history",
                               str(work), "--http", f"127.0.0.1:{port}", "--play",
                               f"0,{end}"], stderr=subprocess.PIPE, text=True)
    try:
        for _ in range(200):
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                    break
            except OSError:
                await asyncio.sleep(0.1)
        stop = asyncio.Event()
        n = args.clients
        counts, alive = [0] * n, [False] * n
        delays = [args.slow_every if k < args.slow else 0.0 for k in range(n)]
        tasks = [asyncio.create_task(client(port, counts, k, delays[k], stop, alive))
                 for k in range(n)]
        print(f"{n} clients ({args.slow} slow: one frame per {args.slow_every:g} s), "
              f"{args.preset}, server pid {server.pid}")
        print(f"{'t, s':>6} {'server RSS, MiB':>16} {'fast frames/s':>14} "
              f"{'slow frames':>12} {'connected':>10}")
        t0 = time.monotonic()
        last, last_t, rows = list(counts), t0, []
        while time.monotonic() - t0 < 60 * args.minutes:
            await asyncio.sleep(args.every)
            now = time.monotonic()
            fast = [(counts[k] - last[k]) / (now - last_t) for k in range(args.slow, n)]
            rows.append((now - t0, rss_mib(server.pid)))
            print(f"{now - t0:6.0f} {rows[-1][1]:16.1f} {np.median(fast) if fast else 0:14.1f} "
                  f"{sum(counts[:args.slow]):12d} {sum(alive):10d}", flush=True)
            last, last_t = list(counts), now
        stop.set()
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        after_1min = [r for t, r in rows if t >= 60] or [rows[0][1]]
        growth = rows[-1][1] - after_1min[0]
        print(f"server RSS: {after_1min[0]:.1f} MiB after the first minute, {rows[-1][1]:.1f} "
              f"MiB at the end: growth {growth:+.1f} MiB over {rows[-1][0] - 60:.0f} s")
        return 0 if growth < args.max_growth_mib else 1
    finally:
        server.terminate()
        server.wait(10)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=5.0)
    ap.add_argument("--clients", type=int, default=20)
    ap.add_argument("--slow", type=int, default=4, help="clients that read slowly")
    ap.add_argument("--slow-every", type=float, default=2.0, help="s between a slow read")
    ap.add_argument("--every", type=float, default=10.0, help="s between samples")
    ap.add_argument("--preset", default="paper", choices=["paper", "face-300"])
    ap.add_argument("--duration", type=float, default=10.0, help="s of history played")
    ap.add_argument("--max-growth-mib", type=float, default=20.0)
    sys.exit(asyncio.run(main(ap.parse_args())))
