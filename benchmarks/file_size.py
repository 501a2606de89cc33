"""Result-file size and speed: the compressed, chunked layout of
``chaintension.io.ncappend.nc_encoding`` against the uncompressed one it replaced.

Simulates a preset (default: face-300, lumped plant) block by block, writes the same
blocks through the streamed writer (``ResultWriter``) with the old encoding and with the
new one (zlib, the default, and lz4), then reads each file the two ways an engineer does:
one link over the whole run and the whole face at one time. Prints sizes, write times
and read latencies (p50/p99 over repeated reads at random links/times), and the ratios
new/old measured in this run.

    python benchmarks/file_size.py --preset face-300 --duration 8
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import netCDF4
import numpy as np

import chaintension.io.ncappend as nca
from chaintension.config import load_preset
from chaintension.model.chain import build_model
from chaintension.simulation.blocks import ResultWriter, simulate_blocks


def _old_encoding(ds, *, dtypes=None, unlimited=False, compression=None):
    """The encoding before issue 16: no compression; chunks of one block's rows by up to
    2048 columns (time 512)."""
    rows = max(1, ds.sizes.get("time", 1))
    enc = {"time": {"chunksizes": (max(rows, 512),)}}
    for name, var in ds.variables.items():
        if var.dims and var.dims[0] == "time" and name != "time":
            enc[name] = {"chunksizes": (rows, *(min(s, 2048) for s in var.shape[1:]))}
            if dtypes and name in dtypes:
                enc[name]["dtype"] = dtypes[name]
    return enc


def _write(path: Path, model, blocks, encoding) -> float:
    real = nca.nc_encoding
    nca.nc_encoding = encoding
    try:
        t0 = time.perf_counter()
        w = ResultWriter(path, model, plant="lumped", solver="rk4")
        for b in blocks:
            w.append(b)
        w.close()
        return time.perf_counter() - t0
    finally:
        nca.nc_encoding = real


def _reads(path: Path, rng, count: int) -> tuple[np.ndarray, np.ndarray]:
    link, face = [], []
    with netCDF4.Dataset(path) as nc:
        v = nc.variables["tension"]
        n_t, n = v.shape
        for _ in range(count):
            k = int(rng.integers(n))
            t0 = time.perf_counter()
            v[:, k]
            link.append(time.perf_counter() - t0)
            j = int(rng.integers(n_t))
            t0 = time.perf_counter()
            v[j, :]
            face.append(time.perf_counter() - t0)
    return np.array(link), np.array(face)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="face-300")
    ap.add_argument("--duration", type=float, default=8.0)
    ap.add_argument("--reads", type=int, default=30)
    args = ap.parse_args()
    model = build_model(load_preset(args.preset))
    t0 = time.perf_counter()
    blocks = []
    for b in simulate_blocks(model, duration=args.duration, plant="lumped"):
        blocks.append(b)  # kept: both layouts write the same samples
    sim_s = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    out = {}
    with tempfile.TemporaryDirectory() as d:
        real = nca.nc_encoding
        layouts = [("old", _old_encoding)] + [
            (c, lambda ds, c=c, **kw: real(ds, **{**kw, "compression": c}))
            for c in ("zlib", "lz4")]
        for label, enc in layouts:
            p = Path(d) / f"{label}.nc"
            wall = _write(p, model, blocks, enc)
            link, face = _reads(p, rng, args.reads)
            out[label] = dict(size=p.stat().st_size, write=wall, link=link, face=face)
    print(f"{args.preset}, n = {model.n}, {args.duration:g} s at 1 kHz "
          f"({sum(b.time.size for b in blocks)} samples), simulation {sim_s:.1f} s")
    print(f"{'layout':8} {'size MB':>9} {'write s':>8} {'link p50 ms':>12} {'link p99 ms':>12}"
          f" {'face p50 ms':>12} {'face p99 ms':>12}")
    for label, r in out.items():
        print(f"{label:8} {r['size'] / 1e6:9.1f} {r['write']:8.2f} "
              f"{1e3 * np.percentile(r['link'], 50):12.2f} "
              f"{1e3 * np.percentile(r['link'], 99):12.2f} "
              f"{1e3 * np.percentile(r['face'], 50):12.3f} "
              f"{1e3 * np.percentile(r['face'], 99):12.3f}")
    o = out["old"]
    for label in ("zlib", "lz4"):
        n = out[label]
        print(f"ratios {label}/old: size {n['size'] / o['size']:.3f}, write "
              f"{n['write'] / o['write']:.2f}, link p50 "
              f"{np.median(n['link']) / np.median(o['link']):.3f}, face p50 "
              f"{np.median(n['face']) / np.median(o['face']):.3f}")


if __name__ == "__main__":
    main()
