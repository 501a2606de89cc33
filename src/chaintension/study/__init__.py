"""Studies over the library: judging estimates, the paper's study, its report, benchmarks.

Layer 6 (over :mod:`chaintension.plot`, which the report draws with). :func:`rms_error`
judges an estimate against a truth run (:mod:`.evaluate`); :func:`run_study` is the
paper's dimension-minimized study (:mod:`.paper`) and :func:`write_report` its report;
:func:`run_bench` the whole-face benchmark (:mod:`.bench`); :func:`place_sensors` chooses
tension sensor layouts (:mod:`.placement`), :func:`check_placement` sets their predicted
1 sigma against simulated truths (:mod:`.placement_check`) and :func:`write_placement`
writes the files of ``chaintension design`` (:mod:`.placement_report`); :func:`run_sweep`
runs a sweep file (:func:`load_sweep`, :mod:`.sweep_spec`) cell by cell
(:mod:`.sweep_cell`) on Dask, resumably (:mod:`.sweep`); :func:`fault_row` a sensor fault
injected and judged (:mod:`.fault_table`).
"""

from .bench import bench_table, run_bench, scaling
from .evaluate import (
    STEADY_WINDOW,
    BaselineComparison,
    ErrorSummary,
    baseline_estimate,
    compare_to_baseline,
    rms_error,
    run_windows,
)
from .fault_table import FAULTS, FaultRow, fault_row
from .paper import StudyResult, StudySettings, run_study
from .placement import PlacementError, PlacementResult, PlacementSettings, place_sensors
from .placement_check import check_placement
from .placement_report import write_placement
from .report import write_report
from .sweep import run_sweep, sweep_dataset
from .sweep_spec import SweepError, SweepSpec, load_sweep, sweep_from_toml

__all__ = ["FAULTS", "STEADY_WINDOW", "BaselineComparison", "ErrorSummary", "FaultRow",
           "PlacementError", "PlacementResult", "PlacementSettings", "StudyResult",
           "StudySettings", "SweepError", "SweepSpec", "baseline_estimate", "bench_table",
           "check_placement", "compare_to_baseline", "fault_row", "load_sweep", "place_sensors",
           "rms_error", "run_bench", "run_study", "run_sweep", "run_windows", "scaling",
           "sweep_dataset", "sweep_from_toml", "write_placement", "write_report"]
