"""Studies over the library: judging estimates, the paper's study, its report, benchmarks.

Layer 5 (over :mod:`chaintension.plot`, which the report draws with). :func:`rms_error`
judges an estimate against a truth run (:mod:`.evaluate`); :func:`run_study` is the
paper's dimension-minimized study (:mod:`.paper`) and :func:`write_report` its report;
:func:`run_bench` the whole-face benchmark (:mod:`.bench`).
"""

from .bench import run_bench, scaling
from .evaluate import (
    STEADY_WINDOW,
    BaselineComparison,
    ErrorSummary,
    baseline_estimate,
    compare_to_baseline,
    rms_error,
    run_windows,
)
from .paper import StudyResult, StudySettings, run_study
from .report import write_report

__all__ = ["STEADY_WINDOW", "BaselineComparison", "ErrorSummary", "StudyResult",
           "StudySettings", "baseline_estimate", "compare_to_baseline", "rms_error",
           "run_bench", "run_study", "run_windows", "scaling", "write_report"]
