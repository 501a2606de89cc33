"""Does the predicted 1 sigma of a chosen layout hold? Against simulated truths.

:func:`check_placement` simulates each truth plant once (from rest, through the start-up
ramp), synthesises the chosen layout's sensors with their configured noise for a few
``q``, runs the estimator the record gets (:func:`chaintension.observe.estimate_from_data`,
the same observer the placement designed on) and sets the predicted steady 1 sigma beside
the RMS error measured over a window after the ramp. The predicted numbers are only as
good as the process noise of the estimation model (:class:`ObserverNoise`): against a
plant that the linear model matches well the measured RMS is far under the prediction.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd

from ..io.layout import SensorLayout
from ..io.sensors import synthesize
from ..model.chain import ChainModel
from ..observe.pipeline import estimate_from_data
from ..observe.system import ObserverNoise
from ..simulation.plants import PLANTS
from ..simulation.run import simulate
from .evaluate import rms_error
from .placement import PlacementError, PlacementResult

__all__ = ["CHECK_COLUMNS", "check_placement"]

#: Columns of the check table.
CHECK_COLUMNS = ["plant", "q", "points", "predicted_worst_sigma_N", "measured_worst_rms_N",
                 "measured_worst_point", "predicted_rms_sigma_N", "measured_rms_N",
                 "coverage_2sigma"]


def check_placement(model: ChainModel, result: PlacementResult, *, qs: Sequence[int],
                    plants: Sequence[str] = ("lumped", "prototype"), duration: float = 3.0,
                    window: tuple[float, float] = (1.5, 3.0), seed: int = 0,
                    noise: ObserverNoise | None = None, rate: float = 1000.0,
                    tension_noise: float = 0.01, speed_noise: float = 0.001,
                    truth_model: ChainModel | None = None,
                    progress: Callable[[str], None] | None = None) -> pd.DataFrame:
    """Predicted 1 sigma against the RMS error measured on simulated truths.

    Parameters
    ----------
    model : ChainModel
        The model the placement was made on.
    result : PlacementResult
    qs : sequence of int
        Which chosen layouts to check.
    plants : sequence of str
        Keys of :data:`chaintension.simulation.plants.PLANTS`.
    duration : float, s
    window : (float, float), s
        Where the error is measured (after the start-up ramp, once the filter has settled).
    seed : int
        Sensor-noise seed (one generator per plant and ``q``).
    noise : ObserverNoise, optional
        The process noise the placement used.
    rate, tension_noise, speed_noise : float
        The sensors' rate (Hz) and noise (relative; rad/s), as in the placement.
    truth_model : ChainModel, optional
        The model the truth is simulated on, when ``model`` is lumped: the full one.
        Default ``model``.
    progress : callable, optional

    Returns
    -------
    pandas.DataFrame
        :data:`CHECK_COLUMNS`, one row per plant and ``q``. ``predicted_rms_sigma_N`` is
        ``sqrt(mean_i sigma_i**2)``, the prediction of ``measured_rms_N`` (the RMS over all
        points and times).

    Raises
    ------
    PlacementError
        On an unknown plant, a ``q`` outside the result, or a window outside the run.
    """
    for plant in plants:
        if plant not in PLANTS:
            raise PlacementError(f"unknown truth plant {plant!r}; expected one of: "
                                 f"{', '.join(PLANTS)}")
    q_max = len(result.chosen)
    for q in qs:
        if not 1 <= q <= q_max or not result.chosen[q - 1]:
            raise PlacementError(f"check q = {q}: the placement has layouts for q = 1..{q_max}"
                                 " (detectable ones only)")
    if not 0 <= window[0] < window[1] <= duration:
        raise PlacementError(f"check window {window[0]:g}-{window[1]:g} s: expected inside "
                             f"the run (0-{duration:g} s)")
    modes = result.modes
    rows = []
    for plant in plants:
        t0 = time.perf_counter()
        truth = simulate(truth_model or model, duration=duration, plant=plant).to_xarray()
        if progress is not None:
            progress(f"check: {plant} truth simulated in {time.perf_counter() - t0:.1f} s")
        for q in qs:
            pts = result.chosen[q - 1]
            layout = SensorLayout(points=pts, rate=rate, tension_noise=tension_noise,
                                  speed_noise=speed_noise)
            rng = np.random.default_rng([seed, q, len(rows)])
            data = synthesize(truth, layout, rng=rng)
            # synthesized from this configuration: nothing to check against it
            est = estimate_from_data(model, data, sensors=layout, noise=noise, modes=modes,
                                     reading_check="off")
            summary = rms_error(est.to_xarray(), truth, window=window)
            sig = result.sigma[0, q - 1]
            rows.append({"plant": plant, "q": q, "points": " ".join(map(str, pts)),
                         "predicted_worst_sigma_N": float(np.max(sig)),
                         "measured_worst_rms_N": summary.max_rms,
                         "measured_worst_point": summary.as_dict()["max_rms_point"],
                         "predicted_rms_sigma_N": float(np.sqrt(np.mean(sig**2))),
                         "measured_rms_N": summary.rms_overall,
                         "coverage_2sigma": summary.coverage_2sigma})
            if progress is not None:
                progress(f"check: {plant} q = {q}: predicted worst 1 sigma "
                         f"{rows[-1]['predicted_worst_sigma_N']:.0f} N, measured worst RMS "
                         f"{summary.max_rms:.0f} N")
    return pd.DataFrame(rows, columns=CHECK_COLUMNS)
