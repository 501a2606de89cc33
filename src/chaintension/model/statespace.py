"""Linear state-space form of the chain model, in elongation-tension / velocity coordinates.

State ``z = [s; v]`` (shape ``(2 n,)``) with ``s_i = k_i delta_i`` the elastic part of the
tension deviation in contact ``i`` (N) and ``v_i`` the element velocity (m/s):

.. math::

    \\dot s = \\operatorname{diag}(k) D v, \\qquad
    M \\dot v = -D^T (s + \\operatorname{diag}(c) D v) - d_{drive} \\circ v + B_u \\tau
                - W_{ret} w_{ret} - W_{car} w_{car},

    T = P + s + \\operatorname{diag}(c) D v .

Tensions depend only on differences of positions, so the uniform shift of all positions is
not a state at all here: it cannot be observed and need not be. Two marginal modes remain:
the loop's momentum (a uniform velocity) and the total elongation
``e = sum(s_i / k_i)``, which the fixed take-up holds constant (zero when the pretension is
as configured; an observer may estimate it to track a drifting pretension).

Inputs (``u``, shape ``(4,)``):

- ``"torque"``: ``[tau_head, tau_tail, w_return, w_carrying]``: drive torques per strand
  (N m) and multipliers of the nominal Coulomb resistance of each strand (1 = nominal,
  forward motion).
- ``"droop"``: ``[omega_sync_head, omega_sync_tail, w_return, w_carrying]``: the droop
  drives' synchronous speeds (rad/s); their speed feedback is part of ``A`` and their
  torque is an output.

Outputs (``y = C z + D u + y_offset``): the tension at the requested contact points (N),
the sprocket speeds (rad/s), and in droop form the drive torques (N m per strand).

:meth:`StateSpace.scaled` gives energy-normalised coordinates
``z_hat = [s / sqrt(k); v sqrt(m)]`` (both in sqrt(J)), in which ``A`` is a skew-symmetric
wave operator plus damping: the scaling to use before Riccati solves and matrix
exponentials.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from ..errors import ModelError, plain
from .chain import ChainModel

__all__ = ["StateSpace", "state_space", "INPUT_FORMS"]

#: Input forms of :func:`state_space` and their input names.
INPUT_FORMS = {
    "torque": ("torque_head", "torque_tail", "resistance_return", "resistance_carrying"),
    "droop": ("sync_speed_head", "sync_speed_tail", "resistance_return", "resistance_carrying"),
}


@dataclass(frozen=True, eq=False)
class StateSpace:
    """A continuous-time linear system ``z' = A z + B u``, ``y = C z + D u + y_offset``.

    Attributes
    ----------
    A : scipy.sparse.csr_array, shape (2n, 2n)
    B : scipy.sparse.csr_array, shape (2n, 4)
    C : scipy.sparse.csr_array, shape (p, 2n)
    D : ndarray, shape (p, 4)
    y_offset : ndarray, shape (p,)
        Constant output offset (the pretension on tension outputs).
    input_names, output_names : tuple of str
    state_scale : ndarray, shape (2n,)
        ``z = state_scale * z_hat``: the energy normalisation (ones once scaled).
    """

    A: sp.csr_array
    B: sp.csr_array
    C: sp.csr_array
    D: np.ndarray
    y_offset: np.ndarray
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    state_scale: np.ndarray

    @property
    def n_states(self) -> int:
        return int(self.A.shape[0])

    def scaled(self) -> StateSpace:
        """The same system in energy-normalised state coordinates (see module docstring)."""
        s = sp.diags_array(self.state_scale)
        si = sp.diags_array(1.0 / self.state_scale)
        return replace(self, A=(si @ self.A @ s).tocsr(), B=(si @ self.B).tocsr(),
                       C=(self.C @ s).tocsr(), state_scale=np.ones(self.n_states))

    def to_dense(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(A, B, C, D)`` as dense arrays. Builds ``(2n)**2`` numbers: small models only."""
        return self.A.toarray(), self.B.toarray(), self.C.toarray(), np.array(self.D)

    def to_control(self, *, max_states: int = 2000):
        """A :class:`control.StateSpace` (dense) for cross-checks; needs python-control.

        Raises
        ------
        ModelError
            If the system has more than ``max_states`` states (dense would be too big).
        """
        if self.n_states > max_states:
            raise ModelError(f"to_control: {self.n_states} states > max_states = {max_states}; "
                             "a dense python-control system of that size is not sensible")
        import control  # optional dependency, imported only here

        return control.ss(*self.to_dense())


def _as_points(points, n: int) -> np.ndarray:
    if points is None:
        return np.arange(n)
    p = np.atleast_1d(np.asarray(points))
    if p.size == 0:
        return np.zeros(0, dtype=int)
    if p.ndim != 1 or not np.issubdtype(p.dtype, np.integer):
        raise ModelError(f"contact points = {plain(points)}: expected a 1-D sequence of integers")
    bad = p[(p < 0) | (p >= n)]
    if bad.size:
        raise ModelError(f"contact point {int(bad[0])} is outside the loop (0..{n - 1})")
    return p.astype(int)


def state_space(model: ChainModel, *, inputs: str = "torque", points=None) -> StateSpace:
    """Linear state-space form of a chain model (see the module docstring).

    Parameters
    ----------
    model : ChainModel
    inputs : {"torque", "droop"}
        Whether the drive inputs are torques or the droop drives' synchronous speeds.
    points : sequence of int, optional
        Contact points whose tension is an output (default: all ``n``).

    Returns
    -------
    StateSpace
        ``2 n`` states, 4 inputs, ``len(points) + 2`` outputs (``+ 2`` torques for droop).

    Raises
    ------
    ModelError
        On an unknown input form or a contact point outside the loop.
    """
    if inputs not in INPUT_FORMS:
        raise ModelError(f"inputs = {inputs!r}: expected one of {', '.join(INPUT_FORMS)}")
    t = model.table
    n = t.n
    pts = _as_points(points, n)
    d = model.difference()
    minv = sp.diags_array(1.0 / t.mass)
    kd = sp.diags_array(t.stiffness) @ d
    cd = sp.diags_array(t.damping) @ d
    spr = model.sprocket_rows()
    vv = -(minv @ (d.T @ cd))
    bu = model.drive_input_matrix()
    w = model.strand_resistance()
    droop = inputs == "droop"
    if droop:
        vv = vv - sp.csr_array((model.drive_damping() / t.mass[spr], (spr, spr)), shape=(n, n))
        # force per unit synchronous speed: gain / R
        b_drive = bu @ sp.diags_array(model.drive.gain)
    else:
        b_drive = bu
    A = sp.block_array([[None, kd], [-(minv @ d.T), vv]], format="csr")
    B = sp.block_array([[sp.csr_array((n, 4))],
                        [minv @ sp.hstack([b_drive, sp.csr_array(-w)])]], format="csr")

    sel = sp.csr_array((np.ones(pts.size), (np.arange(pts.size), pts)), shape=(pts.size, n))
    c_tension = sp.hstack([sel, sel @ cd])
    r = t.radii
    c_speed = sp.csr_array((1.0 / r, ([0, 1], n + spr)), shape=(2, 2 * n))
    blocks = [c_tension, c_speed]
    names = [f"tension_{p}" for p in pts] + ["speed_head", "speed_tail"]
    dmat = np.zeros((pts.size + 2, 4))
    offset = np.concatenate([np.full(pts.size, t.pretension), np.zeros(2)])
    if droop:
        g = model.drive.gain
        blocks.append(sp.csr_array((-g / r, ([0, 1], n + spr)), shape=(2, 2 * n)))
        names += ["torque_head", "torque_tail"]
        dmat = np.vstack([dmat, np.hstack([np.diag(g), np.zeros((2, 2))])])
        offset = np.concatenate([offset, np.zeros(2)])
    C = sp.vstack(blocks, format="csr")
    scale = np.concatenate([np.sqrt(t.stiffness), 1.0 / np.sqrt(t.mass)])
    return StateSpace(A=A, B=B, C=C, D=dmat, y_offset=offset, input_names=INPUT_FORMS[inputs],
                      output_names=tuple(names), state_scale=scale)
