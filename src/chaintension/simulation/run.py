"""Run a plant with an integrator and package the result (netCDF via xarray).

The netCDF layout is the project's result format (simulations and, later, estimates):

- ``tension(time, contact_point)`` N, ``velocity(time, element)`` m/s,
  ``speed(time, drive)`` rad/s, ``torque(time, drive)`` N m per strand,
  with ``drive = ["head", "tail"]``;
- coordinates ``time`` (s), ``contact_point`` (0..n-1) with ``position`` (m along the loop)
  and ``strand`` on it, ``element`` (0..n-1) with ``element_position`` and ``element_kind``;
- ``tension_max(contact_point)``, ``tension_min(contact_point)`` N: the envelope over
  the run;
- attributes ``config`` (the whole configuration as TOML, so a file is self-describing),
  ``plant``, ``solver``, ``I0``, ``wall_time_s`` and the package version.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr

from ..config import config_from_toml, config_to_toml
from ..errors import DataError, SimulationError
from ..io.ncappend import write_netcdf
from ..model.chain import ChainModel
from ..model.drives import DRIVES
from .integrate import integrate
from .plants import PlantOutputs, TorqueSchedule, make_plant

__all__ = ["PAPER_STEADY_WINDOW", "SimulationResult", "simulate", "read_result", "open_result",
           "run_windows", "sample_times", "result_dataset"]

#: The paper's steady window, s (its conveyor's drives end their ramp at 1 s).
PAPER_STEADY_WINDOW = (1.0, 4.1)


def sample_times(duration: float, sample_rate: float) -> np.ndarray:
    """Sample times ``0, 1/rate, ..., duration`` (s); ``duration`` is rounded to the grid."""
    if not (np.isfinite(duration) and duration > 0):
        raise SimulationError(f"duration = {duration!r}: expected a number of seconds > 0")
    if not (np.isfinite(sample_rate) and sample_rate > 0):
        raise SimulationError(f"sample rate = {sample_rate!r}: expected a number of Hz > 0")
    count = int(round(duration * sample_rate))
    if count < 1:
        raise SimulationError(f"duration = {duration!r} s is shorter than one sample at "
                              f"{sample_rate:g} Hz")
    return np.arange(count + 1) / sample_rate


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """A simulated run, time-major.

    Attributes
    ----------
    model : ChainModel
    time : ndarray, shape (T,), s
    outputs : PlantOutputs
        ``tension (T, n)`` N, ``velocity (T, n)`` m/s, ``speed (T, 2)`` rad/s,
        ``torque (T, 2)`` N m per strand.
    states : ndarray, shape (T, 2n)
        ``[s; v]`` at each sample (see :mod:`chaintension.model.statespace`).
    plant, solver : str
    wall_time : float, s
    extras : dict
        Plant-specific ``(time, joint)`` outputs (the prototype's chain path and contact
        forces), ``name -> (array, units)``; empty for the element plants.
    """

    model: ChainModel
    time: np.ndarray
    outputs: PlantOutputs
    states: np.ndarray
    plant: str
    solver: str
    wall_time: float
    extras: dict = field(default_factory=dict)

    def to_xarray(self) -> xr.Dataset:
        """The result as an :class:`xarray.Dataset` in the layout of the module docstring."""
        return result_dataset(self.model, self.time, self.outputs, self.extras,
                              plant=self.plant, solver=self.solver,
                              wall_time=self.wall_time)

    def write(self, path: str | Path) -> Path:
        """Write the result as netCDF-4 (compressed, atomically:
        :func:`chaintension.io.ncappend.write_netcdf`) and return the path."""
        return write_netcdf(self.to_xarray(), path)


def result_dataset(model: ChainModel, time: np.ndarray, outputs: PlantOutputs,
                   extras: dict, *, plant: str, solver: str,
                   wall_time: float) -> xr.Dataset:
    """Sampled outputs as an :class:`xarray.Dataset` in the layout of the module docstring.

    Also the first block of a streamed file (:mod:`chaintension.simulation.blocks`).
    ``tension_max`` and ``tension_min`` (contact_point), N, are the envelope over the
    samples given (NaN when there are none).
    """
    from .._version import __version__

    t = model.table
    o = outputs
    n = t.n
    coords = {
        "time": ("time", time, {"units": "s"}),
        "contact_point": ("contact_point", np.arange(n)),
        "position": ("contact_point", t.contact_position,
                     {"units": "m", "long_name": "distance along the loop from the head"}),
        "strand": ("contact_point", t.contact_strand.astype(str)),
        "element": ("element", np.arange(n)),
        "element_position": ("element", t.element_position, {"units": "m"}),
        "element_kind": ("element", t.kind.astype(str)),
        "drive": ("drive", list(DRIVES)),
    }
    if t.I0 != 1:
        coords["contact_origin"] = ("contact_point", t.contact_origin)
    empty = o.tension.shape[0] == 0
    data = {
        "tension": (("time", "contact_point"), o.tension,
                    {"units": "N", "long_name": "link tension"}),
        "velocity": (("time", "element"), o.velocity, {"units": "m/s"}),
        "speed": (("time", "drive"), o.speed, {"units": "rad/s",
                                               "long_name": "sprocket speed"}),
        "torque": (("time", "drive"), o.torque, {"units": "N m",
                                                 "long_name": "drive torque per strand"}),
        "tension_max": ("contact_point",
                        np.full(n, np.nan) if empty else o.tension.max(axis=0),
                        {"units": "N", "long_name": "highest link tension of the run"}),
        "tension_min": ("contact_point",
                        np.full(n, np.nan) if empty else o.tension.min(axis=0),
                        {"units": "N", "long_name": "lowest link tension of the run"}),
    }
    attrs = {
        "title": "chaintension simulation",
        "plant": plant,
        "solver": solver,
        "I0": int(t.I0),
        "pretension_N": float(t.pretension),
        "wall_time_s": float(wall_time),
        "chaintension_version": __version__,
    }
    if model.config is not None:
        attrs["config"] = config_to_toml(model.config)
    for name, (values, units) in extras.items():
        data[name] = (("time", "joint"), values, {"units": units})
    return xr.Dataset(data, coords=coords, attrs=attrs)


def read_result(path: str | Path) -> xr.Dataset:
    """Open a result file (simulation or estimate) into memory.

    Raises
    ------
    DataError
        If the file is missing or not a chaintension result.
    """
    with open_result(path) as ds:
        return ds.load()


def open_result(path: str | Path) -> xr.Dataset:
    """Open a result file without reading its data (close it after use, or use ``with``).

    Values are read when indexed (``ds["tension"][a:b, cols].values``): memory is what the
    caller takes, not the file's size.

    Raises
    ------
    DataError
        If the file is missing or not a chaintension result.
    """
    p = Path(path)
    if not p.exists():
        raise DataError(f"result file not found: {str(p)!r}")
    try:
        ds = xr.open_dataset(p, engine="netcdf4", cache=False)
    except (OSError, ValueError) as exc:
        raise DataError(f"cannot read {str(p)!r} as netCDF: {exc}".splitlines()[0]) from None
    if "tension" not in ds or "contact_point" not in ds.dims:
        ds.close()
        raise DataError(f"{str(p)!r} is not a chaintension result: no tension(time, contact_point)")
    return ds


def simulate(model: ChainModel, *, duration: float, plant: str = "lumped",
             solver: str | None = None, sample_rate: float = 1000.0,
             step: float | None = None, torque: TorqueSchedule | None = None,
             z0: np.ndarray | None = None, rtol: float = 1e-6,
             progress: bool = False) -> SimulationResult:
    """Simulate a plant built on ``model`` from rest (or ``z0``) for ``duration`` seconds.

    Keeps every sample in memory: ``3 n`` numbers each (states and tensions), 0.38 GB per
    simulated second for 16,000 elements at 1 kHz. For long runs of long loops use
    :func:`chaintension.simulation.blocks.simulate_blocks` or
    :func:`~chaintension.simulation.blocks.simulate_to_file`, whose memory is one block's.

    Parameters
    ----------
    model : ChainModel
    duration : float, s
    plant : str
        A key of :data:`chaintension.simulation.plants.PLANTS`: ``"linear"`` (the observer's
        own linear model), ``"lumped"`` (tension-only links, regularised friction, droop
        drives; the default) or ``"prototype"`` (the planar multibody chain on toothed
        sprockets).
    solver : str, optional
        A key of :data:`chaintension.simulation.integrate.INTEGRATORS`; default ``"rk4"``.
    sample_rate : float, Hz
        Output samples per second.
    step : float, optional, s
        Integrator step (see :func:`chaintension.simulation.integrate.integrate`).
    torque : callable, optional
        Prescribed torques per strand ``torque(t) -> (2,)`` N m, overriding the drives.
    z0 : ndarray, shape (2n,), optional
    rtol : float
    progress : bool

    Returns
    -------
    SimulationResult
    """
    p = make_plant(plant, model, torque=torque)
    solver = solver or "rk4"
    times = sample_times(duration, sample_rate)
    t0 = _time.perf_counter()
    states = integrate(p, times, solver=solver, z0=z0, step=step, rtol=rtol, progress=progress)
    outputs = p.outputs(times, states)
    extras = p.extra_outputs(times, states) if hasattr(p, "extra_outputs") else {}
    wall = _time.perf_counter() - t0
    return SimulationResult(model=model, time=times, outputs=outputs, states=states,
                            plant=plant, solver=solver, wall_time=wall, extras=extras)


def run_windows(result: xr.Dataset) -> dict[str, tuple[float, float]]:
    """The start-up and steady-running windows of a result, s, from its configuration.

    Start-up runs from the first sample to the end of the configured drive ramp
    (``drive.ramp_time`` of the configuration in ``result.attrs["config"]``, the time at
    which the drives reach their set speed); steady running from there to the last sample.
    A result without a configuration gets the paper's steady window, 1 s to 4.1 s
    (clipped to the record).

    Returns
    -------
    dict
        ``{"start-up": (t0, t_ramp), "steady": (t_ramp, t_end)}``; a window the record does
        not cover is left out.
    """
    t = result["time"].values
    t0, t1 = float(t[0]), float(t[-1])
    text = result.attrs.get("config")
    if not text:
        a, b = max(PAPER_STEADY_WINDOW[0], t0), min(PAPER_STEADY_WINDOW[1], t1)
        return {"steady": (a, b)} if b > a else {}
    ramp = float(config_from_toml(text, source="the result's config").drive.ramp_time)
    out = {}
    if ramp > t0:
        out["start-up"] = (t0, min(ramp, t1))
    if t1 > max(ramp, t0):
        out["steady"] = (max(ramp, t0), t1)
    return out
