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
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import xarray as xr

from ..errors import ModelError
from ..model.chain import ChainModel

__all__ = ["interpolation_matrix", "to_full_resolution"]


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


def to_full_resolution(estimate: xr.Dataset, full: ChainModel) -> xr.Dataset:
    """An estimate at every contact point of ``full`` (see the module docstring).

    Returns ``estimate`` itself when it already has every contact point.
    """
    pts = estimate["contact_point"].values.astype(int)
    n = full.n
    if pts.size == n and np.array_equal(pts, np.arange(n)):
        return estimate
    w = interpolation_matrix(full, pts)
    ss = full.steady_state().tension
    dev = estimate["tension"].values - ss[pts]
    tension = ss + (w @ dev.T).T
    std = (w @ estimate["tension_std"].values.T).T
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
