"""Simulation: the truth plants, the integrators, a run and its result, block-wise runs.

Layer 3. A plant (:mod:`.plants`: ``linear``, ``lumped``, ``prototype``, ``multibody``) is
stepped by an
integrator (:mod:`.integrate`: ``rk4``, ``exact``, ``bdf``, ``radau``, ``modal``);
:func:`simulate` keeps a whole run in memory (:class:`SimulationResult`, netCDF layout in
:func:`result_dataset`), :func:`simulate_blocks` / :func:`simulate_to_file` run block by
block with memory bounded by the block (:mod:`.blocks`); :func:`simulation_cost` counts a
run's work before it starts (:mod:`.cost`).
"""

from .blocks import (
    PRECISIONS,
    ResultWriter,
    SimulationBlock,
    StreamSummary,
    simulate_blocks,
    simulate_to_file,
)
from .cost import SimulationCost, check_cost, simulation_cost
from .integrate import INTEGRATORS, integrate_blocks
from .plants import PLANTS, Plant, PlantOutputs, make_plant
from .run import (
    PAPER_STEADY_WINDOW,
    SimulationResult,
    open_result,
    read_result,
    result_dataset,
    run_windows,
    sample_times,
    simulate,
)

__all__ = ["INTEGRATORS", "PAPER_STEADY_WINDOW", "PLANTS", "PRECISIONS", "Plant",
           "PlantOutputs", "ResultWriter", "SimulationBlock", "SimulationCost", "SimulationResult",
           "StreamSummary", "check_cost", "integrate_blocks", "make_plant", "open_result",
           "read_result", "result_dataset", "run_windows", "sample_times", "simulate",
           "simulate_blocks", "simulate_to_file", "simulation_cost"]
