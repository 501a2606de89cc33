"""The estimation model: the chain model, augmented, discretised and scaled for observers.

State ``x = [s; v; w_ret; w_car]`` (``N = 2 n + 2``): the chain's elongation tensions and
velocities (:mod:`chaintension.model.statespace`) and the two strands' resistance multipliers,
unknown constants modelled as random walks (real coal load and friction differ from the
configuration by tens of percent). The pretension needs no state of its own: a uniform
shift of all ``s_i`` is an exact invariant of the chain equations (the take-up's total
elongation), so a drifting pretension is a random walk along that direction.

Continuous model, with measured drive torques ``tau`` as inputs:

.. math::

    \\dot x = A x + B \\tau + G \\eta, \\qquad y_k = H x_k + y_0 + \\epsilon_k,

with ``eta`` white: force noise on every element (unmodelled forces), pretension drift and
resistance drift (:class:`ObserverNoise`); ``epsilon`` the sensor noise (tension as a
fraction of the reading, encoders in rad/s). It is discretised exactly at the sensor
interval (``Phi = expm(A dt)``, ``Gamma`` by zero-order hold, ``Q_d`` by Van Loan's
method [1]_) in energy-normalised coordinates ``x_hat = x / scale``
(``scale = [sqrt(k); 1 / sqrt(m); 1; 1]``), with outputs divided by their noise levels, so
that the Riccati solves see commensurate numbers. The matrices here are dense
``N x N``: this path is for models up to a few hundred elements (the paper's 146, lumped
ones); :mod:`chaintension.observe` says what scales further.

References
----------
.. [1] C. F. Van Loan, "Computing integrals involving the matrix exponential",
   IEEE Trans. Automatic Control 23(3), 395-404, 1978.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from ..errors import ModelError, plain
from ..io.layout import SensorLayout
from ..model.chain import ChainModel
from ..model.statespace import state_space

__all__ = ["ObserverNoise", "ObserverSystem", "observer_system", "sensor_rows", "assemble",
           "DENSE_OBSERVER_LIMIT"]

#: Largest state dimension for which the dense estimation model is built.
DENSE_OBSERVER_LIMIT = 2500


@dataclass(frozen=True)
class ObserverNoise:
    """Process-noise intensities of the estimation model.

    Attributes
    ----------
    force : float, N / sqrt(Hz)
        White force noise on every element: unmodelled forces (friction near rest,
        polygonal action, load surges), per element of the full model (it is scaled by
        ``sqrt(I0)`` on lumped elements).
    pretension : float, N / sqrt(s)
        Random-walk intensity of the pretension (take-up drift, wear).
    resistance : float, 1 / sqrt(s)
        Random-walk intensity of each strand's resistance multiplier.
    strand : float, N / sqrt(s)
        Random-walk intensity of a uniform change of the elongation tension along each
        strand, independently per strand (nodal observers only).
    """

    force: float = 20.0
    pretension: float = 200.0
    resistance: float = 0.05
    strand: float = 0.0

    def __post_init__(self) -> None:
        for name in ("force", "pretension", "resistance", "strand"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ModelError(f"ObserverNoise.{name} = {plain(v)}: expected a number >= 0")


def sensor_rows(model: ChainModel, layout: SensorLayout) -> np.ndarray:
    """The observer model's contact index of every tension sensor (full-model numbering).

    A lumped model keeps every ``I0``-th original contact point and both ends of each
    strand. A sensor at a point it does not keep sits inside a merged element; it is
    mapped to the nearest kept contact point along its strand (at most ``I0 / 2`` links
    away; both strand ends are kept, so the nearest is on the same strand), whose tension
    the element's model carries. What that leaves out is the tension's change over those
    links: the steady slope (the trough resistance of at most ``I0 / 2`` links) and the
    part of the ripple that differs between neighbouring links.

    Raises
    ------
    ModelError
        If a sensor lies outside the loop.
    """
    origin = np.asarray(model.table.contact_origin, dtype=int)
    n_full = int(model.table.element_group.size)
    rows = []
    for p in layout.points:
        p = int(p)
        if not 0 <= p < n_full:
            raise ModelError(f"tension sensor at contact point {p} is outside the loop "
                             f"(0..{n_full - 1})")
        rows.append(int(np.argmin(np.abs(origin - p))))
    return np.array(rows, dtype=int)


@dataclass(frozen=True, eq=False)
class ObserverSystem:
    """Discretised, augmented, scaled estimation model (see the module docstring).

    Attributes
    ----------
    model : ChainModel
        The observer's model (full or lumped).
    layout : SensorLayout
    dt : float, s
    Phi : ndarray, (N, N)
    Gamma : ndarray, (N, 2)
        Response to the drive torques per strand (N m), zero-order hold.
    H : ndarray, (p, N)
        Measurements in units of their noise (``p = q + 2``: tensions, then speeds).
    y_offset : ndarray, (p,)
        In the same units (pretension over the noise level on tension rows).
    y_sigma : ndarray, (p,)
        1-sigma noise of each measurement, N or rad/s; ``y = y_sigma * (H x + y_offset)``.
    Qd : ndarray, (N, N)
    tension_rows : scipy.sparse.csr_array, (n_obs, N)
        Tension deviation at every contact point of the observer model, N.
    scale : ndarray, (N,)
        ``x = scale * x_hat``.
    x0 : ndarray, (N,)
        Initial scaled state: at rest, nominal pretension and resistance.
    names : tuple of str
        Measurement names (``tension_<i>``, ``speed_head``, ``speed_tail``).
    noise : ObserverNoise
    Du : ndarray, (p, 2)
        Feedthrough of the torques into the (noise-scaled) measurements (static correction of
        a modal model; zero for nodal ones).
    tension_u : ndarray, (n_obs, 2)
        Feedthrough of the torques into the contact tensions, N per N m.
    pretension_row : ndarray, (N,)
        Pretension deviation (N) as a row on the scaled state.
    kind : str
        ``"nodal"`` (full or lumped element model) or ``"modal"`` (truncated modes).
    """

    model: ChainModel
    layout: SensorLayout
    dt: float
    Phi: np.ndarray
    Gamma: np.ndarray
    H: np.ndarray
    y_offset: np.ndarray
    y_sigma: np.ndarray
    Qd: np.ndarray
    tension_rows: sp.csr_array
    scale: np.ndarray
    x0: np.ndarray
    names: tuple[str, ...]
    noise: ObserverNoise
    Du: np.ndarray
    tension_u: np.ndarray
    pretension_row: np.ndarray
    kind: str = "nodal"

    @property
    def n_states(self) -> int:
        return int(self.Phi.shape[0])

    @property
    def n_outputs(self) -> int:
        return int(self.H.shape[0])

    def pretension(self, x_hat: np.ndarray) -> np.ndarray:
        """Estimated pretension (N) from scaled states ``(..., N)``: the configured one plus the
        compliance-weighted mean elongation tension (the take-up's total elongation)."""
        return self.model.table.pretension + x_hat @ self.pretension_row

    def resistance(self, x_hat: np.ndarray) -> np.ndarray:
        """Estimated resistance multipliers ``[return, carrying]`` from states ``(..., N)``."""
        return x_hat[..., -2:] * self.scale[-2:]


def _measurement_sigma(model: ChainModel, layout: SensorLayout, rows: np.ndarray) -> np.ndarray:
    t = model.table
    ss_tension = model.steady_state().tension[rows]
    typical = np.maximum(np.abs(ss_tension), 0.1 * t.pretension)
    sig_t = np.maximum(layout.tension_noise * typical, 1e-6 * t.pretension)
    sig_w = max(layout.speed_noise, 1e-6)
    return np.concatenate([sig_t, [sig_w, sig_w]])


def observer_system(model: ChainModel, layout: SensorLayout, *,
                    noise: ObserverNoise | None = None) -> ObserverSystem:
    """Build the discretised estimation model for ``model`` measured by ``layout``.

    Parameters
    ----------
    model : ChainModel
        The observer's model; may be lumped (a sensor at a point it does not keep is
        mapped to the nearest kept one, :func:`sensor_rows`).
    layout : SensorLayout
        Tension sensor points (full-model numbering), sample rate and noise levels.
    noise : ObserverNoise, optional

    Returns
    -------
    ObserverSystem

    Raises
    ------
    ModelError
        If a sensor is outside the loop, or the model is too large for the dense path
        (``2 n + 2 > DENSE_OBSERVER_LIMIT``).
    """
    noise = noise or ObserverNoise()
    t = model.table
    n = t.n
    big_n = 2 * n + 2
    if big_n > DENSE_OBSERVER_LIMIT:
        raise ModelError(f"observer model has {big_n} states > {DENSE_OBSERVER_LIMIT}: the dense "
                         "estimation path is for small models; lump it (--I0)")
    layout.check_loop(t.element_group.size)
    rows = sensor_rows(model, layout)
    ss = state_space(model, inputs="torque", points=rows)
    a = sp.block_array([[ss.A, ss.B[:, 2:4]], [sp.csr_array((2, 2 * n)), None]],
                       format="csr").toarray()
    b = np.vstack([ss.B[:, 0:2].toarray(), np.zeros((2, 2))])
    c = np.hstack([ss.C.toarray(), ss.D[:, 2:4]])
    scale = np.concatenate([ss.state_scale, [1.0, 1.0]])
    sigma = _measurement_sigma(model, layout, rows)

    a_hat = a * (scale[None, :] / scale[:, None])
    b_hat = b / scale[:, None]
    c_hat = c * scale[None, :]

    # process noise (continuous, scaled): force on each element, pretension, resistance
    qc = np.zeros((big_n, big_n))
    f_var = noise.force**2 * t.I0  # lumping I0 elements adds I0 independent forces
    iv = np.arange(n, 2 * n)
    qc[iv, iv] = f_var / t.mass**2 / scale[iv] ** 2
    g_p = np.zeros(big_n)
    g_p[:n] = 1.0 / scale[:n]
    qc += noise.pretension**2 * np.outer(g_p, g_p)
    if noise.strand > 0:
        for sel_s in (t.contact_strand == "return", t.contact_strand == "carrying"):
            g_s = np.zeros(big_n)
            g_s[:n][sel_s] = 1.0 / scale[:n][sel_s]
            qc += noise.strand**2 * np.outer(g_s, g_s)
    qc[-2, -2] = qc[-1, -1] = noise.resistance**2

    sel = sp.eye_array(n, format="csr")
    d = model.difference()
    t_rows = sp.hstack([sel, sp.diags_array(t.damping) @ d, sp.csr_array((n, 2))], format="csr")
    t_rows = (t_rows @ sp.diags_array(scale)).tocsr()
    comp = 1.0 / t.stiffness
    p_row = np.zeros(big_n)
    p_row[:n] = comp / comp.sum() * scale[:n]
    return assemble(model, layout, a_hat=a_hat, b_hat=b_hat, c_hat=c_hat,
                    du=np.zeros((rows.size + 2, 2)), qc_hat=qc, scale=scale, sigma=sigma,
                    y_offset=ss.y_offset, tension_rows=t_rows, tension_u=np.zeros((n, 2)),
                    pretension_row=p_row, noise=noise, kind="nodal")


def assemble(model: ChainModel, layout: SensorLayout, *, a_hat: np.ndarray, b_hat: np.ndarray,
             c_hat: np.ndarray, du: np.ndarray, qc_hat: np.ndarray, scale: np.ndarray,
             sigma: np.ndarray, y_offset: np.ndarray, tension_rows: sp.csr_array,
             tension_u: np.ndarray, pretension_row: np.ndarray, noise: ObserverNoise,
             kind: str) -> ObserverSystem:
    """Discretise a scaled continuous estimation model (shared by nodal and modal builds).

    The last two states must be the resistance multipliers (initial value 1).

    Parameters
    ----------
    a_hat, b_hat, c_hat, qc_hat : ndarray
        ``A``, ``B`` (torques), ``C`` (raw output units) and the process-noise intensity, all
        on the scaled state; shapes (N, N), (N, 2), (p, N), (N, N).
    du : ndarray, (p, 2)
        Torque feedthrough in raw output units.
    sigma : ndarray, (p,)
        Measurement noise, raw units; outputs are divided by it.
    """
    big_n = a_hat.shape[0]
    dt = 1.0 / layout.rate
    # Van Loan: Phi and Qd from one exponential; Gamma from another
    vl = sla.expm(np.block([[-a_hat, qc_hat], [np.zeros_like(a_hat), a_hat.T]]) * dt)
    phi = vl[big_n:, big_n:].T
    qd = phi @ vl[:big_n, big_n:]
    qd = (qd + qd.T) / 2
    zb = sla.expm(np.block([[a_hat, b_hat], [np.zeros((2, big_n + 2))]]) * dt)
    gamma = zb[:big_n, big_n:]
    x0 = np.zeros(big_n)
    x0[-2:] = 1.0 / scale[-2:]
    names = tuple([f"tension_{p}" for p in layout.points] + ["speed_head", "speed_tail"])
    return ObserverSystem(model=model, layout=layout, dt=dt, Phi=phi, Gamma=gamma,
                          H=c_hat / sigma[:, None], y_offset=y_offset / sigma, y_sigma=sigma,
                          Qd=qd, tension_rows=tension_rows, scale=scale, x0=x0, names=names,
                          noise=noise, Du=du / sigma[:, None], tension_u=tension_u,
                          pretension_row=pretension_row, kind=kind)
