"""Design sweeps on Dask: every cell simulated, estimated and judged, resumably.

:func:`run_sweep` sends the cells of a :class:`~chaintension.study.sweep_spec.SweepSpec`
that have no stored result to a Dask distributed cluster, one task per cell
(:func:`chaintension.study.sweep_cell.run_cell`), and stores each result as it arrives:
one small JSON file per cell in ``OUT.cells/``, named by the cell's hash and written
atomically (a temporary file in the same folder, then :func:`os.replace`), so an
interrupted sweep loses at most the cells in flight and a rerun computes only the
missing ones. The driver, not the workers, writes the files, so a remote cluster needs
no shared file system. When every cell is in, the results become one
:class:`xarray.Dataset` (one dimension per swept key for a grid, ``cell`` for a list),
written to ``OUT`` (netCDF, atomically too).

The cluster is a :class:`dask.distributed.LocalCluster` on this machine (worker
processes with one thread each; every port, the HTTP one included, a free one on
127.0.0.1) unless an address is given (``scheduler=`` or the ``CHAINTENSION_SCHEDULER``
environment variable). When a worker dies, Dask's scheduler runs its tasks again elsewhere; a cell's
result is stored once whichever run delivers it, so none is lost or written twice.
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from .sweep_cell import CELL_RESULTS, run_cell
from .sweep_spec import CellSpec, SweepError, SweepSpec

__all__ = ["SCHEDULER_ENV", "CellStore", "SweepRun", "run_sweep", "sweep_dataset"]

#: Environment variable naming an existing Dask scheduler (``tcp://HOST:8786``).
SCHEDULER_ENV = "CHAINTENSION_SCHEDULER"


class CellStore:
    """The folder of finished cells: one JSON file per cell, written atomically.

    Parameters
    ----------
    folder : path
        Created when missing.
    """

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)

    def path(self, cell_id: str) -> Path:
        return self.folder / f"{cell_id}.json"

    def has(self, cell_id: str) -> bool:
        return self.path(cell_id).is_file()

    def read(self, cell_id: str) -> dict:
        try:
            return json.loads(self.path(cell_id).read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise SweepError(f"stored cell {str(self.path(cell_id))!r} is unreadable ({exc}); "
                             "delete it to compute the cell again") from None

    def write(self, cell: CellSpec, result: dict) -> Path:
        """Store ``result`` of ``cell`` (with the cell's values) atomically."""
        record = {"cell_id": cell.cell_id, "values": cell.values, "result": result}
        fd, tmp = tempfile.mkstemp(dir=self.folder, prefix=f".{cell.cell_id}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                json.dump(record, f, default=float)
            os.replace(tmp, self.path(cell.cell_id))
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return self.path(cell.cell_id)


@dataclass(frozen=True)
class SweepRun:
    """What a sweep did.

    Attributes
    ----------
    dataset : xarray.Dataset
    computed, reused : int
        Cells computed and stored in this run (one write each) and found stored before.
    wall_s : float
        Wall time of the run, s (cluster start included); ``connect_s`` of that.
    cell_s : float
        Sum of the computed cells' own wall times, s.
    workers : int
        Workers of the cluster when the run started.
    scheduler : str
        The scheduler's address.
    """

    dataset: xr.Dataset
    computed: int
    reused: int
    wall_s: float
    connect_s: float
    cell_s: float
    workers: int
    scheduler: str


def _coordinate(values) -> np.ndarray:
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return np.asarray(values, float if any(isinstance(v, float) for v in values) else int)
    if all(isinstance(v, str) for v in values):
        return np.asarray(values, str)
    return np.asarray([json.dumps(v) for v in values], str)


def sweep_dataset(spec: SweepSpec, results: dict[str, dict]) -> xr.Dataset:
    """The sweep's results as a Dataset: one dimension per swept key (grid) or ``cell``.

    Variables: every name of :data:`chaintension.study.sweep_cell.CELL_RESULTS` (float,
    NaN where the cell failed), ``error`` (``""`` where it ran) and ``cell_id``.
    """
    shape = spec.shape
    dims = spec.keys if spec.mode == "grid" else ("cell",)
    data = {k: np.full(shape, np.nan) for k in CELL_RESULTS}
    error = np.full(shape, "", dtype=object)
    ids = np.full(shape, "", dtype=object)
    for cell in spec.cells:
        r = results[cell.cell_id]
        for k in CELL_RESULTS:
            data[k][cell.index] = float(r.get(k, np.nan))
        error[cell.index] = r.get("error", "")
        ids[cell.index] = cell.cell_id
    ds = xr.Dataset({k: (dims, v, {"units": CELL_RESULTS[k]}) for k, v in data.items()})
    ds["error"] = (dims, error.astype(str))
    ds["cell_id"] = (dims, ids.astype(str))
    if spec.mode == "grid":
        for k, v in zip(spec.keys, spec.values):
            ds = ds.assign_coords({k: _coordinate(v)})
    else:
        ds = ds.assign_coords(cell=np.arange(len(spec.cells)))
        for k, v in zip(spec.keys, spec.values):
            ds = ds.assign_coords({k: ("cell", _coordinate(v))})
    ds.attrs.update({"sweep_mode": spec.mode, "swept_keys": " ".join(spec.keys)})
    return ds


def _client(scheduler: str | None, n_workers: int | None):
    from dask.distributed import Client, LocalCluster

    address = scheduler or os.environ.get(SCHEDULER_ENV) or None
    if address:
        try:
            return Client(address, timeout="20s"), None
        except (OSError, TimeoutError) as exc:
            raise SweepError(f"cannot reach the Dask scheduler {address!r}: {exc}") from None
    workers = n_workers or max(1, min(os.cpu_count() or 1, 8))
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address="127.0.0.1:0",
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


def run_sweep(spec: SweepSpec, out: str | Path, *, scheduler: str | None = None,
              n_workers: int | None = None, progress: bool = True,
              say: Callable[[str], None] | None = None) -> SweepRun:
    """Run the missing cells of ``spec`` on Dask, store each, and write the Dataset.

    Parameters
    ----------
    spec : SweepSpec
    out : path
        The netCDF file; finished cells go to ``OUT.cells/``.
    scheduler : str, optional
        Address of an existing Dask scheduler (default: ``$CHAINTENSION_SCHEDULER``, else a
        local cluster on this machine).
    n_workers : int, optional
        Workers of the local cluster (default: the CPU count, at most 8).
    progress : bool
        A progress bar on stderr.
    say : callable, optional
        Called with a line of text (what is reused, where it runs).

    Returns
    -------
    SweepRun

    Raises
    ------
    SweepError
        If the scheduler cannot be reached or a cell raises an unexpected error.
    """
    t_start = time.perf_counter()
    out = Path(out)
    store = CellStore(out.with_name(out.name + ".cells"))
    todo = [c for c in spec.cells if not store.has(c.cell_id)]
    reused = len(spec.cells) - len(todo)
    if say is not None and reused:
        say(f"sweep: {reused} of {len(spec.cells)} cells already stored in {store.folder}")
    cell_s = 0.0
    connect_s = 0.0
    workers = 0
    written = 0
    address = ""
    if todo:
        from dask.distributed import as_completed
        from tqdm import tqdm

        client, cluster = _client(scheduler, n_workers)
        try:
            connect_s = time.perf_counter() - t_start
            address = str(client.scheduler.address)
            workers = len(client.scheduler_info().get("workers", {}))
            if say is not None:
                say(f"sweep: {len(todo)} cells on {address} ({workers} workers)")
            by_key = {}
            futures = []
            for c in todo:
                f = client.submit(run_cell, c, key=f"chaintension-cell-{c.cell_id}",
                                  pure=False)
                by_key[f.key] = c
                futures.append(f)
            with tqdm(total=len(todo), desc="sweep", unit="cell", disable=not progress) as bar:
                for fut in as_completed(futures):
                    cell = by_key[fut.key]
                    try:
                        result = fut.result()
                    except Exception as exc:  # a bug in a cell, not a bad input
                        raise SweepError(f"cell {cell.values} raised {type(exc).__name__}: "
                                         f"{exc}") from None
                    store.write(cell, result)
                    written += 1
                    cell_s += float(result.get("cell_s", 0.0))
                    bar.update(1)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    results = {}
    for c in spec.cells:
        rec = store.read(c.cell_id)
        results[c.cell_id] = rec["result"]
    ds = sweep_dataset(spec, results)
    wall = time.perf_counter() - t_start
    ds.attrs.update({"cells_computed": written, "cells_reused": reused,
                     "wall_s": wall, "workers": workers})
    out.parent.mkdir(parents=True, exist_ok=True)
    part = out.with_name(out.name + ".partial")
    ds.to_netcdf(part)
    os.replace(part, out)
    return SweepRun(dataset=ds, computed=written, reused=reused, wall_s=wall,
                    connect_s=connect_s, cell_s=cell_s, workers=workers, scheduler=address)
