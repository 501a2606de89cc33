"""From a reduced observer's contact points to every link of the full model.

A lumped observer estimates the tension at every ``I0``-th contact point. Between two of
them the tension of the full model is, in steady running, the full model's steady-state
profile (a straight rise by ``W`` per link along each strand); what the observer adds is
the deviation from it. So at an original contact point ``i`` between retained points ``a``
and ``b`` of the same strand:

.. math::

    \\hat T_i = T^{ss}_i + \\frac{b - i}{b - a} (\\hat T_a - T^{ss}_a)
                         + \\frac{i - a}{b - a} (\\hat T_b - T^{ss}_b),

the steady slope plus linear interpolation of the deviation. Both ends of each strand are
retained points, so no interpolation crosses a sprocket (where the tension jumps). The
1-sigma is interpolated linearly (an upper bound when the two errors are positively
correlated, which neighbours are).

:class:`FullResolution` does it on arrays (the calibrated estimator lifts a reduced base
estimate to every link before its correction, :mod:`.calibration`);
:func:`to_full_resolution` on an estimate's dataset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import xarray as xr

from ..errors import ModelError
from ..model.chain import ChainModel, build_model

__all__ = ["FullResolution", "interpolation_matrix", "to_full_resolution"]


def interpolation_matrix(full: ChainModel, retained: np.ndarray) -> sp.csr_array:
    """Weights ``(n_full, m)`` that interpolate along each strand between retained points.

    Raises
    ------
    ModelError
        If a strand's end points are not both retained.
    """
    n = full.n
    ns = full.table.links_per_strand
    retained = np.asarray(retained, dtype=int)
    rows, cols, vals = [], [], []
    for lo, hi in ((0, ns), (ns + 1, n - 1)):
        sel = np.flatnonzero((retained >= lo) & (retained <= hi))
        pts = retained[sel]
        if pts.size < 2 or pts[0] != lo or pts[-1] != hi:
            raise ModelError(f"interpolation needs both ends of the strand {lo}..{hi} retained")
        for i in range(lo, hi + 1):
            j = int(np.searchsorted(pts, i, side="right")) - 1
            j = min(j, pts.size - 2)
            a, b = pts[j], pts[j + 1]
            f = (i - a) / (b - a)
            rows += [i, i]
            cols += [sel[j], sel[j + 1]]
            vals += [1 - f, f]
    return sp.csr_array((vals, (rows, cols)), shape=(n, retained.size))


@dataclass(frozen=True, eq=False)
class FullResolution:
    """From a reduced model's contact points to every contact point of the full model.

    Attributes
    ----------
    full : ChainModel
        The full model (``I0 = 1``).
    retained : ndarray of int, (m,)
        The reduced model's contact points (full numbering).
    weights : scipy.sparse.csr_array, (n, m)
        :func:`interpolation_matrix`: two entries a row.
    steady : ndarray, (n,), N
        The full model's steady tension.
    """

    full: ChainModel
    retained: np.ndarray
    weights: sp.csr_array
    steady: np.ndarray

    @classmethod
    def of(cls, model: ChainModel, full: ChainModel | None = None) -> FullResolution:
        """The lift of ``model``'s contact points (``full``: built from its configuration
        when not given).

        Raises
        ------
        ModelError
            Without ``full`` and without a configuration to build it from.
        """
        if full is None:
            if model.config is None:
                raise ModelError("carrying an estimate to every link needs the full model "
                                 "or the configuration (build_model(cfg))")
            full = build_model(model.config)
        retained = np.asarray(model.table.contact_origin, dtype=int)
        return cls(full=full, retained=retained,
                   weights=interpolation_matrix(full, retained),
                   steady=full.steady_state().tension)

    def tension(self, values: np.ndarray) -> np.ndarray:
        """Tension at every link, ``(T, n)`` N, from ``(T, m)`` at the retained points:
        the steady slope plus the interpolated deviation (module docstring)."""
        dev = np.asarray(values, dtype=float) - self.steady[self.retained]
        return self.steady + (self.weights @ dev.T).T

    def std(self, values: np.ndarray) -> np.ndarray:
        """A 1 sigma at every link, ``(T, n)`` N, interpolated from ``(T, m)``."""
        return np.asarray((self.weights @ np.asarray(values, dtype=float).T).T)


def to_full_resolution(estimate: xr.Dataset, full: ChainModel) -> xr.Dataset:
    """An estimate at every contact point of ``full`` (see the module docstring).

    Returns ``estimate`` itself when it already has every contact point.
    """
    pts = estimate["contact_point"].values.astype(int)
    n = full.n
    if pts.size == n and np.array_equal(pts, np.arange(n)):
        return estimate
    w = interpolation_matrix(full, pts)
    lift = FullResolution(full=full, retained=pts, weights=w,
                          steady=full.steady_state().tension)
    tension = lift.tension(estimate["tension"].values)
    std = lift.std(estimate["tension_std"].values)
    t = full.table
    out = estimate.drop_vars(["tension", "tension_std", "contact_point", "position", "strand"])
    out = out.assign_coords(contact_point=("contact_point", np.arange(n)),
                            position=("contact_point", t.contact_position, {"units": "m"}),
                            strand=("contact_point", t.contact_strand.astype(str)),
                            retained=("contact_point", np.isin(np.arange(n), pts).astype(np.int8)))
    out["tension"] = (("time", "contact_point"), tension,
                      {"units": "N", "long_name": "estimated link tension (interpolated "
                                                  "between retained points on the steady slope)"})
    out["tension_std"] = (("time", "contact_point"), std, {"units": "N"})
    return out
