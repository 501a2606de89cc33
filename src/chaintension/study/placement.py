"""Sensor placement: where ``q`` tension sensors make the worst 1 sigma along the loop least.

For a layout ``S`` (a set of contact points with a tension sensor, plus the two sprocket
encoders) the steady Kalman filter of :mod:`chaintension.observe` has the prior covariance
``P(S)``, the stabilising solution of its Riccati equation, and the posterior

.. math::

    P^+(S) = P - P H_S^T (H_S P H_S^T + I)^{-1} H_S P, \\qquad
    \\sigma_i(S)^2 = t_i\\, P^+(S)\\, t_i^T ,

with ``t_i`` the tension row of contact ``i`` (scaled units, as in
:class:`~chaintension.observe.system.ObserverSystem`). ``sigma_i`` is the 1 sigma the
estimator reports at contact ``i`` once it has settled. The criterion is the worst point,
``J(S) = max_i sigma_i(S)`` (the mean is the tie-break): a mine wants every link known to
a stated accuracy, and the worst point is where a chain fails unnoticed.

The search, for ``q = 1 .. q_max``:

1. **Greedy with screening.** From the current layout's steady posterior ``P^+``, adding
   a sensor with row ``h`` and processing it in the same step gives the one-step posterior
   ``P^+ - P^+ h^T h P^+ / (h P^+ h^T + 1)``, whose tension variances for *every*
   candidate at once cost two matrix products (``n x N`` by ``N x c``), no Riccati solve.
   That is a lower bound on what the sensor buys (the steady filter accumulates it over
   many steps), good enough to rank: the ``screen`` best-ranked candidates then get the
   exact Riccati solve and the best exact one is added. The first sensor has no
   detectable layout to screen from (the pretension is invisible to the encoders), so it
   is chosen by exact solves on an even subsample of the candidates.
   Two more starts are the equal-interval layout snapped to the nearest allowed
   positions, as it is and rotated by half its interval; the best start goes on.
2. **Exchange refinement.** Only the two sensors on either side of the worst point can
   lower a worst-point criterion much, so they are the ones moved: for each, the layout
   without it is solved, every free position is screened as its replacement, the
   ``screen`` best are solved exactly, and the best move is kept when it lowers ``J``;
   repeated while it does (at most ``exchange_moves`` times). The next ``q`` starts from
   the refined layout, so ``J`` never rises with ``q``.

Exact solves use :func:`chaintension.observe.riccati.solve_filter_dare` (doubling) on the
observer the estimator would run for this model: the nodal model up to
:data:`chaintension.observe.AUTO_MODAL_STATES` states, the large-scale modal observer
beyond it, whose Riccati equation is small (``2 r + 4`` states) however long the face. The
estimation model is built once for the union of all candidate and reference points; a
layout selects rows of its ``H``. Equal-interval layouts
(:func:`chaintension.io.layout.equal_interval_points`, unconstrained by ``allowed``) are
the reference.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import scipy.linalg as sla
import xarray as xr
from threadpoolctl import threadpool_limits

from ..errors import ChaintensionError
from ..io.layout import SensorLayout, equal_interval_points
from ..model.chain import ChainModel
from ..observe.gains import ObserverError
from ..observe.modal import default_modes, modal_observer_system
from ..observe.pipeline import AUTO_MODAL_STATES
from ..observe.riccati import solve_filter_dare
from ..observe.system import ObserverNoise, ObserverSystem, observer_system

__all__ = ["PlacementError", "PlacementSettings", "PlacementResult", "candidate_points",
           "LayoutSigma", "LayoutEvaluator", "place_sensors", "PLACEMENT_COLUMNS"]

#: Columns of ``placement.csv``.
PLACEMENT_COLUMNS = ["q", "layout", "points", "worst_sigma_N", "mean_sigma_N"]

#: Candidates screened per block (bounds the ``n x block`` work array).
_SCREEN_BLOCK = 512


class PlacementError(ChaintensionError, ValueError):
    """A placement cannot be made as asked (bad settings, too few allowed positions)."""


def _plain(v):
    """A NumPy scalar as the Python number it holds (for messages)."""
    return v.item() if isinstance(v, np.generic) else v


@dataclass(frozen=True)
class PlacementSettings:
    """What the placement search does.

    Attributes
    ----------
    q_max : int
        Largest number of tension sensors; layouts for ``q = 1 .. q_max``.
    allowed : float or tuple of int
        Where a sensor may go: contact points (full-model numbering; empty: every contact
        point of the model) or a spacing in metres along the loop (``sensors.allowed`` of
        the configuration).
    screen : int
        Exact Riccati solves per greedy step (the best candidates by screening).
    exchange_moves : int
        Largest number of exchange moves per ``q`` (0: greedy only).
    modes : int, "auto" or None
        The observer: ``None`` the nodal model, an int the modal one with that many modes,
        ``"auto"`` what :func:`chaintension.observe.estimate_from_data` would choose.
    noise : ObserverNoise
    rate, tension_noise, speed_noise : float
        Sample rate (Hz) and sensor noise (relative; rad/s), as in ``[sensors]``.
    blas_threads : int
        BLAS threads during the search (default 1). The matrices are a few hundred wide,
        where threads gain little and, on a shared machine, lose a lot: measured here with
        other jobs running, the 54-state search took 15 times longer with the default
        OpenBLAS threading than with one thread.
    """

    q_max: int
    allowed: float | tuple[int, ...] = ()
    screen: int = 4
    exchange_moves: int = 4
    modes: int | str | None = "auto"
    noise: ObserverNoise = field(default_factory=ObserverNoise)
    rate: float = 1000.0
    tension_noise: float = 0.01
    speed_noise: float = 0.001
    blas_threads: int = 1

    def __post_init__(self) -> None:
        for name, low in (("q_max", 1), ("screen", 1), ("exchange_moves", 0),
                          ("blas_threads", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
                raise PlacementError(f"placement {name} = {_plain(v)!r}: expected an integer "
                                     f">= {low}")
        if not (self.modes is None or self.modes == "auto" or (
                isinstance(self.modes, (int, np.integer)) and not isinstance(self.modes, bool)
                and self.modes >= 1)):
            raise PlacementError(f"placement modes = {_plain(self.modes)!r}: expected an "
                                 "integer >= 1, 'auto' or None")
        a = self.allowed
        if isinstance(a, (int, float, np.number)) and not isinstance(a, bool):
            if not (np.isfinite(a) and a > 0):
                raise PlacementError(f"placement allowed = {_plain(a)!r}: expected a spacing in "
                                     "metres > 0 or a list of contact points")
        elif not all(isinstance(p, (int, np.integer)) and not isinstance(p, bool) and p >= 0
                     for p in a):
            raise PlacementError(f"placement allowed = {a!r}: expected a spacing in metres > 0 "
                                 "or a list of contact points (integers >= 0)")

    @classmethod
    def from_config(cls, cfg, *, q_max: int, **overrides) -> PlacementSettings:
        """Settings with the sample rate, noise and allowed positions of ``cfg.sensors``."""
        s = cfg.sensors
        kw = dict(allowed=s.allowed, rate=s.rate, tension_noise=s.tension_noise,
                  speed_noise=s.speed_noise)
        kw.update({k: v for k, v in overrides.items() if v is not None})
        return cls(q_max=q_max, **kw)


def candidate_points(model: ChainModel, allowed: float | Sequence[int]) -> np.ndarray:
    """The model's contact indices where a sensor may go, in loop order.

    Parameters
    ----------
    model : ChainModel
        Full or lumped (a lumped model offers its retained contact points only).
    allowed : float or sequence of int
        A spacing in metres (the contact point nearest each multiple of it along the loop
        from the head, each taken once) or contact points in full-model numbering (empty:
        every contact point of the model).

    Returns
    -------
    ndarray of int, (c,)
        Indices into the model's contact points, ascending.

    Raises
    ------
    PlacementError
        If a listed point is not a contact point of the model.
    """
    t = model.table
    if isinstance(allowed, (int, float, np.number)) and not isinstance(allowed, bool):
        marks = np.arange(0.0, t.loop_length, float(allowed))
        pos = t.contact_position
        gap = np.abs(pos[None, :] - marks[:, None])
        gap = np.minimum(gap, t.loop_length - gap)  # round the loop
        return np.unique(np.argmin(gap, axis=1))
    allowed = [int(p) for p in allowed]
    if not allowed:
        return np.arange(t.n)
    where = {int(p): j for j, p in enumerate(t.contact_origin)}
    missing = [p for p in allowed if p not in where]
    if missing:
        raise PlacementError(f"allowed sensor position {missing[0]} is not a contact point of "
                             f"the model ({t.n} contact points, I0 = {t.I0})")
    return np.unique([where[p] for p in allowed])


@dataclass(frozen=True, eq=False)
class LayoutSigma:
    """The steady filter of one layout: its posterior and the tension 1 sigma.

    Attributes
    ----------
    rows : tuple of int
        The layout's contact indices (model numbering), ascending.
    p_post : ndarray, (N, N)
        Steady posterior covariance, scaled state.
    sigma : ndarray, (n,), N
        1 sigma of the tension at every contact point of the model.
    """

    rows: tuple[int, ...]
    p_post: np.ndarray
    sigma: np.ndarray

    @property
    def worst(self) -> float:
        return float(self.sigma.max())

    @property
    def mean(self) -> float:
        return float(self.sigma.mean())

    @property
    def key(self) -> tuple[float, float]:
        """Sort key of the criterion: worst, then mean."""
        return (self.worst, self.mean)


class LayoutEvaluator:
    """Exact steady 1 sigma of any layout among fixed candidate points, and the screening.

    The estimation model is built once for ``points`` (model contact indices); a layout
    picks rows of its measurement matrix. Results are cached by layout.

    Parameters
    ----------
    model : ChainModel
    points : sequence of int
        Every contact index (model numbering) a layout may use.
    settings : PlacementSettings
    """

    def __init__(self, model: ChainModel, points: Sequence[int],
                 settings: PlacementSettings) -> None:
        t = model.table
        pts = np.unique(np.asarray(points, int))
        layout = SensorLayout(points=tuple(int(p) for p in t.contact_origin[pts]),
                              rate=settings.rate, tension_noise=settings.tension_noise,
                              speed_noise=settings.speed_noise)
        modes = settings.modes
        if modes == "auto":
            modes = None if 2 * model.n + 2 <= AUTO_MODAL_STATES else default_modes(
                model, settings.rate)
        self.modes: int | None = None if modes is None else int(modes)
        t0 = time.perf_counter()
        if self.modes is None:
            system = observer_system(model, layout, noise=settings.noise)
        else:
            system = modal_observer_system(model, layout, modes=self.modes,
                                           noise=settings.noise)
        self.build_s = time.perf_counter() - t0
        self.system: ObserverSystem = system
        self._row = {int(p): k for k, p in enumerate(pts)}
        q_all = pts.size
        self._h_t = system.H[:q_all]
        self._h_w = system.H[q_all:]
        self._t = np.asarray(system.tension_rows.toarray())
        self._cache: dict[tuple[int, ...], LayoutSigma | None] = {}
        self.solves = 0
        self.solve_s = 0.0
        self.screened = 0

    @property
    def n_states(self) -> int:
        return self.system.n_states

    def measurement_rows(self, rows: Sequence[int]) -> np.ndarray:
        """``H`` of the layout ``rows`` (model contact indices): its tension rows, then
        the two encoders; shape ``(len(rows) + 2, N)``, in units of the noise."""
        return np.vstack([self._h_t[[self._row[int(r)] for r in rows]], self._h_w])

    def _sigma(self, p: np.ndarray) -> np.ndarray:
        var = np.einsum("ij,ij->i", self._t @ p, self._t)
        return np.sqrt(np.maximum(var, 0.0))

    def evaluate(self, rows: Sequence[int]) -> LayoutSigma | None:
        """The steady filter of the layout ``rows`` (model contact indices), or ``None``
        when they do not make the model detectable."""
        key = tuple(sorted(int(r) for r in rows))
        if key in self._cache:
            return self._cache[key]
        h = self.measurement_rows(key)
        t0 = time.perf_counter()
        try:
            p = solve_filter_dare(self.system.Phi, h, self.system.Qd)
        except ObserverError:
            out = None
        else:
            ph = p @ h.T
            s = sla.cho_factor(h @ ph + np.eye(h.shape[0]))
            p_post = p - ph @ sla.cho_solve(s, ph.T)
            p_post = (p_post + p_post.T) / 2
            out = LayoutSigma(rows=key, p_post=p_post, sigma=self._sigma(p_post))
        self.solves += 1
        self.solve_s += time.perf_counter() - t0
        self._cache[key] = out
        return out

    def screen(self, base: LayoutSigma, candidates: np.ndarray) -> np.ndarray:
        """One-step worst 1 sigma (N) after adding each candidate to ``base`` (no solve).

        Returns
        -------
        ndarray, (c,)
            ``max_i sqrt(var_i - (t_i P h_c^T)**2 / (h_c P h_c^T + 1))`` per candidate.
        """
        p = base.p_post
        var = base.sigma**2
        tp = self._t @ p  # (n, N)
        out = np.empty(candidates.size)
        for lo in range(0, candidates.size, _SCREEN_BLOCK):
            c = candidates[lo:lo + _SCREEN_BLOCK]
            hc = self._h_t[[self._row[int(r)] for r in c]]  # (b, N)
            tph = tp @ hc.T  # (n, b)
            d = np.einsum("bj,jk,bk->b", hc, p, hc)
            new = var[:, None] - tph**2 / (1.0 + d)[None, :]
            out[lo:lo + c.size] = np.sqrt(np.maximum(new.max(axis=0), 0.0))
        self.screened += candidates.size
        return out


@dataclass(frozen=True, eq=False)
class PlacementResult:
    """Chosen and equal-interval layouts for ``q = 1 .. q_max`` and their 1 sigma.

    Attributes
    ----------
    table : pandas.DataFrame
        :data:`PLACEMENT_COLUMNS`, one row per ``q`` and layout (``chosen``, ``equal``);
        ``points`` in full-model numbering, space-separated.
    chosen, equal : tuple of tuple of int
        Layouts per ``q`` (full-model numbering), index ``q - 1``.
    sigma : ndarray, (2, q_max, n), N
        1 sigma along the loop per layout (``chosen``, ``equal``) and ``q``.
    contact_point, position, strand : ndarray, (n,)
        The model's contact points (full numbering), their positions along the loop (m)
        and strands.
    candidates : ndarray of int, (c,)
        Allowed positions (full numbering).
    loop_length : float, m
    modes : int or None
        Modes of the modal observer designed on (``None``: nodal).
    n_states : int
    solves : int
        Exact Riccati solves; ``screened`` candidates ranked without one.
    solve_s, wall_s : float, s
    """

    table: pd.DataFrame
    chosen: tuple[tuple[int, ...], ...]
    equal: tuple[tuple[int, ...], ...]
    sigma: np.ndarray
    contact_point: np.ndarray
    position: np.ndarray
    strand: np.ndarray
    candidates: np.ndarray
    loop_length: float
    modes: int | None
    n_states: int
    solves: int
    screened: int
    solve_s: float
    wall_s: float

    def to_xarray(self) -> xr.Dataset:
        """``sigma(layout, q, contact_point)`` with ``position``; layouts as attributes."""
        q = np.arange(1, len(self.chosen) + 1)
        ds = xr.Dataset(
            {"sigma": (("layout", "q", "contact_point"), self.sigma,
                       {"units": "N", "long_name": "steady 1 sigma of the tension"})},
            coords={"layout": ["chosen", "equal"], "q": q,
                    "contact_point": self.contact_point,
                    "position": ("contact_point", self.position, {"units": "m"}),
                    "strand": ("contact_point", self.strand)})
        ds.attrs.update({"chosen": "; ".join(" ".join(map(str, c)) for c in self.chosen),
                         "equal": "; ".join(" ".join(map(str, c)) for c in self.equal),
                         "loop_length_m": self.loop_length})
        return ds


def _better(a: LayoutSigma | None, b: LayoutSigma | None) -> bool:
    return a is not None and (b is None or a.key < b.key)


def _snap(cands: np.ndarray, rows: np.ndarray, position: np.ndarray, length: float,
          shift: float) -> list[int]:
    """The equal-interval layout ``rows`` moved to the nearest free allowed positions,
    after a rotation by ``shift`` of its interval (0: as it is; 0.5: half way round)."""
    q = rows.size
    want = (position[rows] + shift * length / q) % length
    free = list(range(cands.size))
    out = []
    for w in want:
        gap = np.abs(position[cands[free]] - w)
        gap = np.minimum(gap, length - gap)
        out.append(int(cands[free.pop(int(np.argmin(gap)))]))
    return out


def _bracketing(rows: tuple[int, ...], point: int) -> list[int]:
    """The layout's sensors on either side of contact ``point`` round the loop."""
    r = np.asarray(rows)
    k = int(np.searchsorted(r, point))
    return sorted({int(r[(k - 1) % r.size]), int(r[k % r.size])})


def _exchange(ev: LayoutEvaluator, cands: np.ndarray, best: LayoutSigma, moves: int,
              screen: int) -> LayoutSigma:
    """Move the sensors that bracket the worst point while that lowers the criterion.

    For each of the two sensors beside the worst point, the layout without it is solved,
    every free candidate is screened as its replacement, and the ``screen`` best get the
    exact solve; the best move overall is kept if it improves, up to ``moves`` times.
    """
    for _ in range(moves):
        taken = set(best.rows)
        free = np.array([c for c in cands if c not in taken], dtype=int)
        if free.size == 0:
            break
        trials = []
        for j in _bracketing(best.rows, int(np.argmax(best.sigma))):
            rest = [r for r in best.rows if r != j]
            base = ev.evaluate(rest) if rest else None
            if base is None:  # nothing to screen from: the nearest free positions
                order = np.argsort(np.abs(free - j), kind="stable")
            else:
                order = np.argsort(ev.screen(base, free), kind="stable")
            trials += [ev.evaluate([*rest, int(c)]) for c in free[order[:screen]]]
        step = best
        for trial in trials:
            if _better(trial, step):
                step = trial
        if step is best:
            break
        best = step
    return best


def place_sensors(model: ChainModel, settings: PlacementSettings, *,
                  progress: Callable[[str], None] | None = None) -> PlacementResult:
    """Choose tension sensor layouts for ``q = 1 .. q_max`` (see the module docstring).

    Parameters
    ----------
    model : ChainModel
        The observer's model (:func:`chaintension.build_model`, full or lumped).
    settings : PlacementSettings
    progress : callable, optional
        Called with a line of text per ``q``.

    Returns
    -------
    PlacementResult

    Raises
    ------
    PlacementError
        If there are fewer allowed positions than ``q_max``, or no allowed position makes
        the model detectable.
    """
    with threadpool_limits(limits=settings.blas_threads, user_api="blas"):
        return _place(model, settings, progress)


def _place(model: ChainModel, settings: PlacementSettings,
           progress: Callable[[str], None] | None) -> PlacementResult:
    t_start = time.perf_counter()
    t = model.table
    n = t.n
    cands = candidate_points(model, settings.allowed)
    if cands.size < settings.q_max:
        raise PlacementError(f"q_max = {settings.q_max}: only {cands.size} allowed sensor "
                             "positions")
    if settings.q_max > n:
        raise PlacementError(f"q_max = {settings.q_max}: the model has {n} contact points")
    equal_rows = [equal_interval_points(n, q) for q in range(1, settings.q_max + 1)]
    ev = LayoutEvaluator(model, np.concatenate([cands, *equal_rows]), settings)
    chosen: list[LayoutSigma | None] = []
    best: LayoutSigma | None = None
    for q in range(1, settings.q_max + 1):
        starts = [ev.evaluate(_snap(cands, equal_rows[q - 1], t.contact_position,
                                     t.loop_length, shift))
                  for shift in (0.0, 0.5)]
        if best is not None:
            taken = set(best.rows)
            free = np.array([c for c in cands if c not in taken], dtype=int)
            score = ev.screen(best, free)
            top = free[np.argsort(score, kind="stable")[:settings.screen]]
            starts += [ev.evaluate([*best.rows, int(c)]) for c in top]
        step_best = None
        for trial in starts:
            if _better(trial, step_best):
                step_best = trial
        if step_best is not None:
            best = _exchange(ev, cands, step_best, settings.exchange_moves, settings.screen)
            chosen.append(best)
        else:  # not detectable yet: no layout for this q
            chosen.append(None)
        if progress is not None:
            progress(f"q = {q}: " + ("no detectable layout" if step_best is None else
                                     f"worst 1 sigma {best.worst:.1f} N, mean {best.mean:.1f} N")
                     + f" ({ev.solves} Riccati solves so far)")
    if best is None:
        raise PlacementError(f"no layout of up to {settings.q_max} allowed sensor positions "
                             "tried makes the model detectable; raise q_max")
    equal = [ev.evaluate(r) for r in equal_rows]
    origin = t.contact_origin
    rows, sig = [], np.full((2, settings.q_max, n), np.nan)
    for q in range(1, settings.q_max + 1):
        for k, (name, lay) in enumerate((("chosen", chosen[q - 1]), ("equal", equal[q - 1]))):
            if name == "equal":
                pts = origin[equal_rows[q - 1]]
            else:
                pts = origin[list(lay.rows)] if lay is not None else np.array([], int)
            worst = lay.worst if lay is not None else float("inf")
            mean = lay.mean if lay is not None else float("inf")
            if lay is not None:
                sig[k, q - 1] = lay.sigma
            rows.append({"q": q, "layout": name, "points": " ".join(str(int(p)) for p in pts),
                         "worst_sigma_N": worst, "mean_sigma_N": mean})
    table = pd.DataFrame(rows, columns=PLACEMENT_COLUMNS)
    return PlacementResult(
        table=table,
        chosen=tuple(() if c is None else tuple(int(p) for p in origin[list(c.rows)])
                     for c in chosen),
        equal=tuple(tuple(int(p) for p in origin[r]) for r in equal_rows),
        sigma=sig, contact_point=np.asarray(origin, int),
        position=np.asarray(t.contact_position, float),
        strand=np.asarray(t.contact_strand, str),
        candidates=np.asarray(origin[cands], int), loop_length=float(t.loop_length),
        modes=ev.modes, n_states=ev.n_states, solves=ev.solves, screened=ev.screened,
        solve_s=ev.solve_s, wall_s=time.perf_counter() - t_start)
