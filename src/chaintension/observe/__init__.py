"""Observers and estimation: design -> state -> step, then runs over records.

Layer 4. :func:`design_observer` (:mod:`.design`) builds the estimation model
(:mod:`.system`, or the large-scale :mod:`.modal` one) and a gain (:mod:`.gains`) chosen by
name from :data:`OBSERVERS`; :mod:`.filter` steps it; :class:`Estimator` and
:func:`estimate` (:mod:`.estimator`) run it over data, with the fault monitor
(:mod:`.faults`) and missing samples (:mod:`.availability`); :func:`estimate_from_data`
(:mod:`.pipeline`) designs for a record and runs; :mod:`.streaming` runs block by block into
a file; :mod:`.tuning` fits the process noise; :mod:`.observability` and :mod:`.resolution`
(lumped estimates carried to every link) complete it.

===============  ===========================================================================
name             what
===============  ===========================================================================
``kalman``       steady-state discrete Kalman filter (Riccati) in scaled coordinates; the
                 default. Missing samples: the subset update from the steady prior, and a
                 design without a sensor missing for long (:mod:`.availability`)
``kalman-tv``    time-varying Kalman filter (covariance propagated every step, ``O(N**3)``);
                 chosen automatically when whole rows of a record are absent
``luenberger``   the paper's observer: gain by pole placement, for small (lumped) models;
                 refuses, with the reason, when placement is ill-conditioned
``interpolate``  no model: the steady profile plus straight-line interpolation of the
                 readings' deviation between neighbouring sensors (:mod:`.baseline`), the
                 baseline every observer must beat
``calibrated``   the baseline plus a static linear model-error correction fitted on
                 virtual-prototype runs made from the configuration (:mod:`.calibration`)
===============  ===========================================================================
"""
from .band_regimes import BandSettings, RegimeBand, fit_regime_band
from .baseline import BASELINES, BaselineResult, interpolate_estimate
from .calibration import Calibration, calibrated_estimate, fit_calibration
from .calibration_file import read_calibration, write_calibration
from .calibration_runs import CalibrationSettings, calibration_configs
from .design import OBSERVERS, ObserverDesign, design_observer
from .estimator import EstimateResult, EstimateSample, Estimator, estimate
from .faults import FaultMonitor, FaultSettings
from .gains import Gain, ObserverError
from .pbh import ObservabilityReport, observability, q_min
from .pipeline import (
    AUTO_MODAL_STATES,
    ESTIMATORS,
    READING_CHECKS,
    auto_modes,
    checked_record,
    design_for_data,
    estimate_from_data,
)
from .resolution import to_full_resolution
from .streaming import estimate_blocks, estimate_to_file
from .system import ObserverNoise, ObserverSystem
from .tuning import NoiseTuning, tune_force_noise

__all__ = ["AUTO_MODAL_STATES", "BASELINES", "BandSettings", "BaselineResult", "Calibration",
           "CalibrationSettings", "ESTIMATORS", "EstimateResult", "EstimateSample", "Estimator",
           "FaultMonitor", "FaultSettings", "Gain", "NoiseTuning", "OBSERVERS",
           "ObservabilityReport", "ObserverDesign", "ObserverError", "ObserverNoise",
           "ObserverSystem", "READING_CHECKS", "RegimeBand", "auto_modes", "calibrated_estimate",
           "calibration_configs", "checked_record", "design_for_data", "design_observer",
           "estimate", "estimate_blocks", "estimate_from_data", "estimate_to_file",
           "fit_calibration", "fit_regime_band", "interpolate_estimate", "observability", "q_min",
           "read_calibration", "to_full_resolution", "tune_force_noise", "write_calibration"]
