"""The estimate a calibration's correction is fitted on top of, and what its state adds.

A correction (:mod:`.calibration`) is ``T_hat = T_base + W^T phi``. With the interpolation
baseline as ``T_base`` (the default) the features ``phi`` are the readings' and the
drives'. With an observer as the base (``CalibrationSettings.base``: the dimension-minimized
observers, lumped or modal) the observer's estimate is a filter's output: its error against
a chain with sprockets is mostly the filter's own dynamics (ripple that is not there, or in
the wrong phase), which no static map of the *current readings* can undo. On the multibody
plant's paper conveyor the modal observer of 17-73 modes plus the readings' correction came
out at 1.42-2.82 % RMS, against 0.80-0.89 % for the interpolation plus the same correction
(``benchmarks/calibrated_reduced.py``).

So the observer's **posterior state** is a feature too (``settings.base_state``
components). The estimate is a linear function of the state, ``T_base = C x + ...``, so a
map that also reads ``x`` can keep, reweigh or undo any part of it: the features then span
the interpolation-based correction as well (``interpolation - T_base`` is linear in the
readings and ``x``), and the fit picks what the state adds. The state is projected on its
leading principal directions over the virtual runs (:func:`fit_state_basis`), which bounds
the number of features whatever the observer's order (a nodal observer of the paper's
146 elements has 294 states).

What it gave (``benchmarks/calibrated_reduced.py``, the paper conveyor's truths with 30 %
less coal and 20 % less pretension than configured, I0 = 2..9, 64 components, set before
measuring and not tuned): on the multibody plant the modal observer plus the correction
0.70-0.82 % RMS (1.42-2.82 % from the readings alone), worst point 1.09-1.32 %; the
lumped observer plus the correction 0.74-0.83 %, worst 1.10-1.34 %; the interpolation
plus the correction 0.80-0.89 %. On the prototype plant (I0 = 2, 5, 9): 0.33-0.35 %,
0.34-0.41 % and 0.38-0.46 %.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..errors import DataError
from ..io.layout import SensorLayout
from ..io.sensor_table import SensorData
from ..model.chain import ChainModel
from .baseline import BaselineResult, interpolate_estimate
from .design import design_observer
from .estimator import estimate

__all__ = ["StateBasis", "base_and_state", "base_estimate", "fit_state_basis"]


@dataclass(frozen=True, eq=False)
class StateBasis:
    """The projection of an observer's posterior state onto its leading directions.

    Attributes
    ----------
    mean : ndarray, (N,)
        The state's mean over the virtual runs (scaled state units).
    basis : ndarray, (N, k)
        Orthonormal columns: the ``k`` leading principal directions.
    """

    mean: np.ndarray
    basis: np.ndarray

    @property
    def size(self) -> int:
        """The number of features it gives, ``k``."""
        return int(self.basis.shape[1])

    def features(self, state: np.ndarray) -> np.ndarray:
        """The state's components along the basis, ``(T, k)``, from ``state`` ``(T, N)``.

        Raises
        ------
        DataError
            A state of another observer (another ``N``).
        """
        x = np.asarray(state, dtype=float)
        if x.ndim != 2 or x.shape[1] != self.mean.size:
            raise DataError(f"the observer's state has {x.shape[-1]} components, the "
                            f"calibration's basis {self.mean.size}: another observer")
        return (x - self.mean) @ self.basis


def fit_state_basis(states: list[np.ndarray], k: int) -> StateBasis:
    """The ``k`` leading principal directions of the states pooled over runs (pure).

    Parameters
    ----------
    states : list of ndarray, each (S_r, N)
        The posterior states of each virtual run.
    k : int
        Components to keep (``>= 1``; at most ``N``).

    Returns
    -------
    StateBasis

    Notes
    -----
    The ``N x N`` covariance is dense: the observers whose state this reads are dense
    themselves (:data:`.system.DENSE_OBSERVER_LIMIT`), and the modal ones are small.
    """
    if k < 1:
        raise DataError(f"a state basis needs k >= 1 components, got {k}")
    x = np.vstack(states)
    mean = x.mean(axis=0)
    cov = np.cov(x - mean, rowvar=False)
    cov = np.atleast_2d(cov)
    vals, vecs = np.linalg.eigh(cov)
    order = np.argsort(vals)[::-1][:min(k, mean.size)]
    return StateBasis(mean=mean, basis=vecs[:, order])


def base_and_state(model: ChainModel, data: SensorData, layout: SensorLayout, base: str,
                   design=None, modes: int | None = None, keep_state: bool = False
                   ) -> tuple[BaselineResult, np.ndarray | None]:
    """The estimate a correction is fitted on top of (``CalibrationSettings.base``), and
    the base observer's posterior state when asked.

    ``"interpolate"``: the baseline (no state); an observer: its estimate (designed here
    for ``model`` and ``layout``, modal with ``modes`` flexible modes if given, unless
    ``design`` is given) in the baseline's result, whose residual and measured flags are
    the baseline's.

    Returns
    -------
    base : BaselineResult
    state : ndarray, (T, N), or None
        The observer's posterior scaled state (``keep_state`` with an observer base).
    """
    interp = interpolate_estimate(model, data, layout)
    if base == "interpolate":
        return interp, None
    design = design or design_observer(model, layout, method=base, modes=modes)
    res = estimate(design, data, keep_state=keep_state)
    out = dataclasses.replace(interp, tension=res.tension, tension_std=res.tension_std,
                              run_s=interp.run_s + res.run_s)
    return out, res.state


def base_estimate(model: ChainModel, data: SensorData, layout: SensorLayout, base: str,
                  design=None, modes: int | None = None) -> BaselineResult:
    """The estimate alone of :func:`base_and_state`."""
    return base_and_state(model, data, layout, base, design=design, modes=modes)[0]
