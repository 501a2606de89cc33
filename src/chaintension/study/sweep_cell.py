"""One cell of a sweep: simulate the truth, synthesise the sensors, estimate, evaluate.

:func:`run_cell` is what a Dask worker runs. It only calls the library's main path
(:func:`chaintension.simulation.simulate`, :func:`chaintension.io.synthesize`,
:func:`chaintension.observe.estimate_from_data`, :func:`chaintension.study.rms_error`)
and returns plain numbers, so its result pickles small. A cell whose observer cannot be
designed (a Luenberger placement that is ill-conditioned, an undetectable layout) is a
result too: its ``error`` says why and its numbers are NaN.
"""

from __future__ import annotations

import time

import numpy as np
from threadpoolctl import threadpool_limits

from ..config import config_from_dict
from ..errors import ChaintensionError
from ..io.layout import SensorLayout, equal_interval_layout
from ..io.sensors import synthesize
from ..model.chain import build_model
from ..observe.pipeline import estimate_from_data
from ..observe.system import ObserverNoise
from ..simulation.run import simulate
from .evaluate import rms_error
from .sweep_spec import CellSpec

__all__ = ["CELL_RESULTS", "run_cell"]

#: The numbers every cell returns (float; NaN when the cell failed), with their units.
CELL_RESULTS: dict[str, str] = {
    "rms_N": "N", "rms_relative": "1", "max_rms_N": "N", "max_rms_point": "1",
    "max_error_N": "N", "coverage_2sigma": "1", "mean_tension_N": "N",
    "n_states": "1", "design_s": "s", "estimate_s": "s", "simulate_s": "s", "cell_s": "s",
}


def run_cell(cell: CellSpec) -> dict:
    """Run one cell; return :data:`CELL_RESULTS` and ``error`` (``""`` when it ran).

    BLAS runs on one thread: the sweep's parallelism is one cell per worker process.

    Parameters
    ----------
    cell : CellSpec

    Returns
    -------
    dict
        ``cell_id``, the results (floats), ``error`` (str).
    """
    with threadpool_limits(limits=1, user_api="blas"):
        return _run(cell)


def _run(cell: CellSpec) -> dict:
    t_cell = time.perf_counter()
    out = {k: float("nan") for k in CELL_RESULTS}
    out.update(cell_id=cell.cell_id, error="")
    opts = cell.options
    try:
        cfg = config_from_dict(cell.config)
        model = build_model(cfg)
        t0 = time.perf_counter()
        solver = None if opts["truth.solver"] == "auto" else opts["truth.solver"]
        truth = simulate(model, duration=cell.duration, plant=opts["truth.plant"],
                         solver=solver, sample_rate=cfg.sensors.rate).to_xarray()
        out["simulate_s"] = time.perf_counter() - t0
        obs_model = model if opts["estimate.I0"] == 1 else build_model(cfg,
                                                                      I0=opts["estimate.I0"])
        spec = cfg.sensors
        if isinstance(spec.tension_points, int):
            layout = equal_interval_layout(obs_model, spec.tension_points, spec)
        else:
            layout = SensorLayout(points=spec.tension_points, rate=spec.rate,
                                  tension_noise=spec.tension_noise,
                                  speed_noise=spec.speed_noise)
        rng = np.random.default_rng([cell.seed, int(cell.cell_id[:8], 16)])
        data = synthesize(truth, layout, rng=rng, torque_noise=opts["data.torque_noise"])
        if opts["data.drop"] > 0:  # missing samples, as `chaintension sensors --drop`
            data.tension[rng.random(data.tension.shape) < opts["data.drop"]] = np.nan
            data.speed[rng.random(data.speed.shape) < opts["data.drop"]] = np.nan
        modes = {"auto": "auto", "none": None}.get(opts["estimate.modes"],
                                                   opts["estimate.modes"])
        t0 = time.perf_counter()
        est = estimate_from_data(obs_model, data, method=opts["estimate.observer"],
                                 noise=ObserverNoise(force=opts["estimate.force_noise"]),
                                 modes=modes, tune_noise=opts["estimate.tune_noise"],
                                 reading_check="off")  # synthesized from the cell's conveyor
        out["estimate_s"] = time.perf_counter() - t0
        out["design_s"] = float(est.design.design_s)
        out["n_states"] = float(est.design.system.n_states)
        summary = rms_error(est.to_xarray(), truth, window=cell.window)
        d = summary.as_dict()
        for k in ("rms_N", "rms_relative", "max_rms_N", "max_rms_point", "max_error_N",
                  "coverage_2sigma", "mean_tension_N"):
            out[k] = float(d[k])
    except ChaintensionError as exc:
        out["error"] = str(exc)
    out["cell_s"] = time.perf_counter() - t_cell
    return out
