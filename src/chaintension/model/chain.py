"""The discrete Kelvin-Voigt loop: sparse ``M``, ``C``, ``K`` and the steady state.

The equations of motion (MODEL.md section 4) are

.. math::

    T_i = P + k_i (x_{i+1} - x_i) + c_i (v_{i+1} - v_i), \\qquad
    m_i \\dot v_i = T_i - T_{i-1} - W_i + F_i,

or ``M x'' + C x' + K x = B_u u - W`` with ``K = D^T diag(k) D`` and
``C = D^T diag(c) D`` the weighted ring Laplacians, where ``D`` is the cyclic difference
operator ``(D v)_i = v_{i+1} - v_i``. Every matrix here is sparse (``O(n)`` non-zeros).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..config import ConveyorConfig
from .checks import check_runnable
from .drives import DriveModel, drive_model
from .elements import ElementTable, element_table, lump

__all__ = ["ChainModel", "SteadyState", "build_model", "difference_operator"]


def difference_operator(n: int) -> sp.csr_array:
    """Cyclic forward difference ``(D v)_i = v_{(i+1) mod n} - v_i``, sparse, shape (n, n)."""
    i = np.arange(n)
    rows = np.concatenate([i, i])
    cols = np.concatenate([(i + 1) % n, i])
    vals = np.concatenate([np.ones(n), -np.ones(n)])
    return sp.csr_array((vals, (rows, cols)), shape=(n, n))


@dataclass(frozen=True)
class SteadyState:
    """The constant-speed steady state of MODEL.md section 6.

    Attributes
    ----------
    tension : ndarray, shape (n,), N
        Tension at every contact point.
    chain_speed : float, m/s
    sprocket_speed : ndarray, shape (2,), rad/s
    torque : ndarray, shape (2,), N m per strand
    """

    tension: np.ndarray
    chain_speed: float
    sprocket_speed: np.ndarray
    torque: np.ndarray


@dataclass(frozen=True, eq=False)
class ChainModel:
    """A strand's loop: its element table and its drives.

    Build with :func:`build_model`; reduce with :meth:`lumped`.
    """

    table: ElementTable
    drive: DriveModel
    config: ConveyorConfig | None = None

    # ------------------------------------------------------------------ sizes
    @property
    def n(self) -> int:
        """Number of elements = number of contact points."""
        return self.table.n

    @property
    def n_states(self) -> int:
        """``2 n``: elongation tension ``s`` and velocity ``v`` of every element."""
        return 2 * self.table.n

    # ------------------------------------------------------------------ matrices
    def difference(self) -> sp.csr_array:
        """The cyclic difference operator ``D``, shape (n, n)."""
        return difference_operator(self.n)

    def mass_matrix(self) -> sp.csr_array:
        """``M = diag(m)``, kg, sparse (n, n)."""
        return sp.diags_array(self.table.mass).tocsr()

    def stiffness_matrix(self) -> sp.csr_array:
        """``K = D^T diag(k) D``, N/m, sparse (n, n), symmetric positive semi-definite."""
        d = self.difference()
        return (d.T @ sp.diags_array(self.table.stiffness) @ d).tocsr()

    def damping_matrix(self, *, include_drives: bool = False) -> sp.csr_array:
        """``C = D^T diag(c) D``, N s/m, sparse (n, n).

        With ``include_drives`` the droop drives' speed feedback ``gain / R**2`` is added on
        the sprocket elements.
        """
        d = self.difference()
        c = (d.T @ sp.diags_array(self.table.damping) @ d).tocsr()
        if include_drives and self.drive.mode == "droop":
            rows = self.sprocket_rows()
            c = c + sp.csr_array((self.drive_damping(), (rows, rows)), shape=c.shape)
        return c.tocsr()

    def sprocket_rows(self) -> np.ndarray:
        """Element indices of head and tail sprocket, shape (2,)."""
        return np.array(self.table.sprocket_indices)

    def drive_damping(self) -> np.ndarray:
        """Droop drives' equivalent damping on the sprocket elements, N s/m, shape (2,)."""
        return self.drive.gain / self.table.radii**2

    def drive_input_matrix(self) -> sp.csr_array:
        """``B_u``: force on every element per unit drive torque, 1/m, sparse (n, 2)."""
        rows = self.sprocket_rows()
        return sp.csr_array((1.0 / self.table.radii, (rows, [0, 1])), shape=(self.n, 2))

    def strand_resistance(self) -> np.ndarray:
        """Resistance split by strand, N, shape (n, 2): columns return, carrying."""
        w = self.table.resistance
        kind = self.table.kind
        return np.stack([np.where(kind == "return", w, 0.0),
                         np.where(kind == "carrying", w, 0.0)], axis=1)

    # ------------------------------------------------------------------ transforms
    def lumped(self, I0: int) -> ChainModel:
        """The model with ``I0`` adjacent links of each strand merged (MODEL.md §8).

        Returns ``self`` when ``I0 == 1``; the last element of each strand takes the
        remainder when ``I0`` does not divide ``Ns``. Raises
        :class:`~chaintension.errors.ModelError` when ``I0 > Ns``. See
        :func:`chaintension.model.elements.lump`.
        """
        table = lump(self.table, I0)
        return self if table is self.table else ChainModel(table=table, drive=self.drive,
                                                          config=self.config)

    # ------------------------------------------------------------------ closed forms
    def steady_state(self) -> SteadyState:
        """Constant-speed steady state (MODEL.md section 6), in closed form.

        All accelerations vanish: ``T_i - T_{i-1} = W_i - F_i``. Droop drives settle at the
        chain speed where ``F_head + F_tail = sum(W)``; torque drives apply their steady
        torque. The constant of integration follows from the fixed take-up,
        ``sum((T_i - P) / k_i) = 0``.
        """
        t = self.table
        r = t.radii
        total_w = float(t.resistance.sum())
        dm = self.drive
        if dm.mode == "droop":
            g = dm.gain
            # sum_j g_j (omega - v / R_j) / R_j = W  ->  v
            v = (float(np.sum(g * dm.speed * dm.driven / r)) - total_w) / float(np.sum(g / r**2))
            torque = g * (dm.speed * dm.driven - v / r)
        else:
            torque = dm.torque_steady * dm.driven
            v = dm.speed * float(r.mean())
        force = np.zeros(self.n)
        force[self.sprocket_rows()] = torque / r
        # T_i = T_{i-1} + W_i - F_i for i = 1..n-1, from T_0 (cyclic sum closes exactly)
        dt = t.resistance - force
        rel = np.concatenate([[0.0], np.cumsum(dt[1:])])
        comp = 1.0 / t.stiffness
        t0 = t.pretension - float(np.sum(rel * comp) / np.sum(comp))
        return SteadyState(tension=t0 + rel, chain_speed=v, sprocket_speed=v / r,
                           torque=torque)


def build_model(cfg: ConveyorConfig, *, I0: int = 1) -> ChainModel:
    """Build the chain model of one strand from a validated configuration.

    Parameters
    ----------
    cfg : ConveyorConfig
    I0 : int, optional
        Lump ``I0`` links per element (default 1: full link resolution).

    Returns
    -------
    ChainModel

    Raises
    ------
    ConfigError
        If the conveyor cannot run (:func:`chaintension.model.checks.check_runnable`:
        stalled drives, a steady tension at the breaking force, non-finite values).

    Examples
    --------
    >>> from chaintension.config import load_preset
    >>> model = build_model(load_preset("paper"))
    >>> model.n, model.lumped(4).n
    (146, 38)
    """
    # extreme values (allow_implausible) may overflow: check_runnable names the result
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        table = element_table(cfg)
        drive = drive_model(cfg, total_resistance=float(table.resistance.sum()),
                            total_mass=float(table.mass.sum()), radii=table.radii)
        full = ChainModel(table=table, drive=drive, config=cfg)
        check_runnable(full)
    return full.lumped(I0)
