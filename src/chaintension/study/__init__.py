"""Studies over the library: judging estimates, the paper's study, its report, benchmarks.

Layer 5 (over :mod:`chaintension.plot`, which the report draws with). :func:`rms_error`
judges an estimate against a truth run (:mod:`.evaluate`); :func:`run_study` is the
paper's dimension-minimized study (:mod:`.paper`) and :func:`write_report` its report;
:func:`run_bench` the whole-face benchmark (:mod:`.bench`); :func:`fault_row` a sensor
fault injected and judged (:mod:`.fault_table`).
"""

from .bench import bench_table, run_bench, scaling
from .evaluate import STEADY_WINDOW, ErrorSummary, rms_error
from .fault_table import FAULTS, FaultRow, fault_row
from .paper import StudyResult, StudySettings, run_study
from .report import write_report

__all__ = ["FAULTS", "STEADY_WINDOW", "ErrorSummary", "FaultRow", "StudyResult",
           "StudySettings", "bench_table", "fault_row", "rms_error", "run_bench", "run_study",
           "scaling", "write_report"]
