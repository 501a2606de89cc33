"""Simulation cost per simulated second against loop size, against a dense-RK4 baseline.

For every loop size ``n = 2 Ns + 2`` this measures, in one run:

- ``dense_rk4``: the baseline, "the paper's way": the dense ``2n x 2n`` matrix
  ``A = state_space(model, inputs="droop").A.toarray()`` and dense ``B``, stepped with
  classical RK4 and numpy dense matrix-vector products, at the step our ``rk4`` uses
  (``rk4_stable_step(linear plant) * RK4_SAFETY``, cut to divide the sample interval),
  only where the dense ``A`` fits in ``--dense-mem-gib``;
- ``rk4/linear``, ``rk4/lumped``, ``exact/linear`` and ``bdf/lumped`` through
  :func:`chaintension.simulation.run.simulate`.

What is timed
-------------
A simulation costs a fixed *setup* (building the plant; for ``rk4`` the step bound from
the highest natural frequency, a Lanczos solve whose time varies a lot from call to call
at large ``n``; for ``exact`` on small models the dense matrix exponential) and then a
cost per simulated second (*stepping*, outputs included). The table reports both; the
ratio compares stepping costs.

``rk4``, ``bdf`` and the baseline are split exactly: the model handed to ``simulate`` has
a drive whose ``sync_speed`` (called by every right-hand side, never during setup)
records the first call, and the stepping is timed from there. The same hook time-boxes
a case: once stepping has run ``--target-s`` wall seconds it stops the run and the rate
is measured over the simulated time reached (a "partial" figure, labelled). ``exact``
has no per-step callback; its setup is deterministic, so it is timed as the difference
of two ``simulate`` calls (one sample, and a duration sized from a probe), which cancels
the setup. A run that never calls the drive (a plant with its own native stepper) cannot
be split: its rate then includes the setup, and the row says so.

Every run starts from rest with the droop drives' start-up ramp, over the first
``--duration`` simulated seconds (default 0.5 s: long enough that the fast small-``n``
cases step for a few tenths of a second; slow cases are time-boxed well before). ``rk4``
and the baseline cost the same per step whatever the state; ``bdf`` is adaptive and its
cost depends on the transient. ``exact`` costs the same per sample, so its window may be
stretched (up to ``_EXACT_MAX_DURATION``) or cut to resolve its per-sample cost.

Multithreaded BLAS (the baseline's matrix-vector products, and some numpy/scipy internals)
uses every core, so another busy process slows some cases far more than its share (seen
here: ``dense_rk4`` 10x slower at ``n = 1000`` beside one busy process on two cores). The
report gives the CPU time other processes took during the run and warns when it is large.

Loops
-----
``n = 146`` is the ``paper`` preset (``Ns = 72``). Longer loops take the ``paper`` preset
with ``centre_distance = Ns * pitch``; since their resistance grows with length, the
pretension, the rated drive torque and the sprocket inertia are each the larger of the
``paper`` value and the ``face-300`` value (``Ns = 1974``) scaled by ``Ns / 1974``. That
keeps the steady state free of slack (the minimum steady tension is printed) and the
drives' droop pole where ``face-300`` has it, so the RK4 step stays set by the chain's
wave speed.

Run ``python benchmarks/bench_simulate.py --help`` for the options.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy

from chaintension.config import MIN_LINKS_PER_STRAND, ConveyorConfig, load_preset
from chaintension.memory import avoid_hugepage_stalls
from chaintension.model.chain import ChainModel, build_model
from chaintension.model.drives import DriveModel
from chaintension.model.statespace import state_space
from chaintension.simulation.integrate import RK4_SAFETY, rk4_stable_step
from chaintension.simulation.plants import make_plant
from chaintension.simulation.run import sample_times, simulate

#: Default loop sizes n (elements).
DEFAULT_SIZES = (146, 1000, 4000, 16000)

#: The measured cases, in table order: (method label, plant, solver); the baseline first.
CASES = (
    ("dense_rk4", "linear", "dense-rk4"),
    ("rk4/linear", "linear", "rk4"),
    ("rk4/lumped", "lumped", "rk4"),
    ("exact/linear", "linear", "exact"),
    ("bdf/lumped", "lumped", "bdf"),
)

#: Longest window (s) ``exact`` may be stretched to when its per-sample cost is small.
_EXACT_MAX_DURATION = 60.0

#: Most memory (bytes) the stored states of one run may take; caps ``exact``'s window.
_STATE_MEMORY = 256 * 2**20


# --------------------------------------------------------------------------- timing hook
class _Stop(Exception):
    """Raised from the timing hook to end a run early (time box or budget)."""

    def __init__(self, sim_time: float, wall: float, over_budget: bool) -> None:
        super().__init__(f"stopped at t = {sim_time:g} s")
        self.sim_time = sim_time
        self.wall = wall
        self.over_budget = over_budget


class _Clock:
    """Marks the first right-hand-side call and ends a run once it has stepped long enough.

    Parameters
    ----------
    target_s : float
        Wall seconds of stepping after which the run is stopped (``inf``: never), once it
        has reached ``min_window`` simulated seconds.
    budget_s : float
        Wall seconds of stepping after which the run is stopped in any case.
    min_window : float, s
        Simulated time a time-boxed run must reach (one sample interval).
    """

    def __init__(self, *, target_s: float, budget_s: float, min_window: float) -> None:
        self.first: float | None = None
        self.first_is_step = False
        self._deadline = -math.inf
        self._target = target_s
        self._budget = budget_s
        self._min_window = min_window

    def tick(self, t: Any) -> None:
        """Called with the time argument of every ``sync_speed`` call."""
        now = time.perf_counter()
        if now < self._deadline:
            return
        size = getattr(t, "size", 1)
        if self.first is None:
            # a right-hand side passes one time; a whole grid means no stepping through here
            self.first = now
            self.first_is_step = size == 1
            self._deadline = now + min(self._target, self._budget)
            return
        if size != 1:  # a whole time grid (exact's inputs, outputs): not a step
            return
        sim_time = float(np.max(t))
        over = now - self.first > self._budget
        if over or sim_time >= self._min_window:
            raise _Stop(sim_time, now, over)


@dataclass(frozen=True, eq=False)
class _TimedDrive(DriveModel):
    """A :class:`~chaintension.model.drives.DriveModel` whose ``sync_speed`` ticks a clock.

    Both plants call ``sync_speed`` (directly, or through ``droop_torque``) in every
    right-hand side and never while setting up, so the first call marks the start of the
    stepping. The drive law itself is unchanged.
    """

    clock: _Clock | None = None

    def sync_speed(self, t: float | np.ndarray) -> np.ndarray:
        if self.clock is not None:
            self.clock.tick(t)
        return super().sync_speed(t)


def _timed(model: ChainModel, clock: _Clock) -> ChainModel:
    """``model`` with its drive wrapped in a :class:`_TimedDrive` ticking ``clock``."""
    d = model.drive
    fields = {f.name: getattr(d, f.name) for f in dataclasses.fields(DriveModel)}
    return dataclasses.replace(model, drive=_TimedDrive(**fields, clock=clock))


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class CaseResult:
    """One (loop size, method) measurement.

    Attributes
    ----------
    n : int
        Loop size (elements).
    method : str
        ``"dense_rk4"`` or ``"solver/plant"``.
    status : str
        ``"measured"`` (the whole requested window), ``"partial"`` (time-boxed: the rate is
        measured over ``window_s``), or ``"skipped"``.
    setup_s : float or None
        Fixed cost before the first step, wall s.
    window_s : float or None
        Simulated seconds over which the stepping was timed.
    step_wall_s : float or None
        Wall seconds of that stepping.
    wall_per_sim_s : float or None
        ``step_wall_s / window_s``: wall seconds per simulated second.
    ratio : float or None
        ``dense_rk4``'s ``wall_per_sim_s`` (same run) divided by this one's.
    note : str
    """

    n: int
    method: str
    status: str
    setup_s: float | None = None
    window_s: float | None = None
    step_wall_s: float | None = None
    wall_per_sim_s: float | None = None
    ratio: float | None = None
    note: str = ""


@dataclass(frozen=True)
class LoopInfo:
    """The conveyor behind one loop size, for the report.

    Attributes
    ----------
    n, links_per_strand : int
    scaled : bool
        Whether pretension, torque and inertia were raised from the ``paper`` preset.
    pretension_N, rated_torque_Nm, inertia_kgm2 : float
    steady_min_N, steady_max_N : float
        Lowest and highest steady-state link tension.
    rk4_step_s : float or None
        The RK4 step used (computed only where the dense baseline runs).
    """

    n: int
    links_per_strand: int
    scaled: bool
    pretension_N: float
    rated_torque_Nm: float
    inertia_kgm2: float
    steady_min_N: float
    steady_max_N: float
    rk4_step_s: float | None = None


@dataclass(frozen=True)
class _Timing:
    """Raw timing of one run: setup and stepping wall seconds, simulated window."""

    setup_s: float
    step_wall_s: float
    window_s: float
    partial: bool
    over_budget: bool
    states: np.ndarray | None = None
    split: bool = True


# --------------------------------------------------------------------------- loops
def loop_config(n: int, *, paper: ConveyorConfig, face: ConveyorConfig) -> ConveyorConfig:
    """The conveyor with ``n = 2 Ns + 2`` elements used for loop size ``n``.

    Parameters
    ----------
    n : int
        Even, at least ``2 * MIN_LINKS_PER_STRAND + 2``.
    paper, face : ConveyorConfig
        The ``paper`` and ``face-300`` presets.

    Returns
    -------
    ConveyorConfig
        ``paper`` with ``centre_distance = Ns * pitch``; for ``Ns`` above ``paper``'s,
        pretension, rated torque and sprocket inertia are each the larger of ``paper``'s
        value and ``face``'s value scaled by ``Ns / face.links_per_strand``.
    """
    ns = (n - 2) // 2
    cfg = paper.replace(conveyor=dataclasses.replace(
        paper.conveyor, centre_distance=ns * paper.chain.pitch))
    if ns <= paper.links_per_strand:
        return cfg
    s = ns / face.links_per_strand
    return cfg.replace(
        conveyor=dataclasses.replace(
            cfg.conveyor, pretension=max(paper.conveyor.pretension, s * face.conveyor.pretension)),
        drive=dataclasses.replace(
            cfg.drive, rated_torque=max(paper.drive.rated_torque, s * face.drive.rated_torque)),
        sprocket_head=dataclasses.replace(
            cfg.sprocket_head,
            inertia=max(paper.sprocket_head.inertia, s * face.sprocket_head.inertia)),
        sprocket_tail=dataclasses.replace(
            cfg.sprocket_tail,
            inertia=max(paper.sprocket_tail.inertia, s * face.sprocket_tail.inertia)),
    )


def _loop_info(n: int, cfg: ConveyorConfig, model: ChainModel, paper: ConveyorConfig,
               rk4_step: float | None) -> LoopInfo:
    ss = model.steady_state()
    return LoopInfo(n=n, links_per_strand=cfg.links_per_strand,
                    scaled=cfg.links_per_strand > paper.links_per_strand,
                    pretension_N=cfg.conveyor.pretension,
                    rated_torque_Nm=cfg.drive.rated_torque,
                    inertia_kgm2=cfg.sprocket_head.inertia,
                    steady_min_N=float(ss.tension.min()), steady_max_N=float(ss.tension.max()),
                    rk4_step_s=rk4_step)


# --------------------------------------------------------------------------- timers
def time_simulate(model: ChainModel, *, plant: str, solver: str, duration: float,
                  sample_rate: float, target_s: float, budget_s: float) -> _Timing:
    """Time one :func:`~chaintension.simulation.run.simulate` call, split at the first step.

    Parameters
    ----------
    model : ChainModel
    plant, solver : str
        Passed to ``simulate``.
    duration : float, s
        Requested simulated window.
    sample_rate : float, Hz
    target_s, budget_s : float, s
        Time box and hard limit on the stepping (see :class:`_Clock`).

    Returns
    -------
    _Timing
        With the states when the whole window ran. When the run did not call the drive's
        ``sync_speed`` per step (a plant with its own native stepper) the split is unknown:
        then ``split`` is false and ``step_wall_s`` is the whole call, setup included.
    """
    clock = _Clock(target_s=target_s, budget_s=budget_s, min_window=1.0 / sample_rate)
    timed = _timed(model, clock)
    t0 = time.perf_counter()
    try:
        res = simulate(timed, duration=duration, plant=plant, solver=solver,
                       sample_rate=sample_rate)
    except _Stop as stop:
        first = clock.first if clock.first is not None else t0
        return _Timing(setup_s=first - t0, step_wall_s=stop.wall - first,
                       window_s=stop.sim_time, partial=True, over_budget=stop.over_budget)
    t_end = time.perf_counter()
    if clock.first is None or not clock.first_is_step:
        return _Timing(setup_s=0.0, step_wall_s=t_end - t0,
                       window_s=float(res.time[-1] - res.time[0]), partial=False,
                       over_budget=False, states=res.states, split=False)
    return _Timing(setup_s=clock.first - t0, step_wall_s=t_end - clock.first,
                   window_s=float(res.time[-1] - res.time[0]), partial=False,
                   over_budget=False, states=res.states)


def time_by_difference(model: ChainModel, *, plant: str, solver: str, duration: float,
                       sample_rate: float, target_s: float, budget_s: float,
                       log: Callable[[str], None]) -> _Timing | str:
    """Time a solver by differencing whole ``simulate`` calls (for ``exact``).

    For solvers with a deterministic setup and a cost per sample that does not depend on
    the state, as ``exact``; an ``rk4`` setup varies too much for this.

    A one-sample call ``T1`` (best of three) is the setup plus one sample; an
    eleven-sample probe, and up to three longer calls each sized from the last, bring the
    stepping of the measuring call to at least ``0.3 * target_s``; the cost per simulated
    second is ``(T - T1) / (d - d1)``, in which the setup cancels. The window may exceed
    ``duration`` (up to ``_EXACT_MAX_DURATION``) where samples are cheap.

    Returns
    -------
    _Timing or str
        The timing, or why the case was skipped.
    """
    dt = 1.0 / sample_rate
    clock_args = {"target_s": math.inf, "budget_s": math.inf, "min_window": dt}

    def wall(d: float) -> float:
        timed = _timed(model, _Clock(**clock_args))
        t0 = time.perf_counter()
        simulate(timed, duration=d, plant=plant, solver=solver, sample_rate=sample_rate)
        return time.perf_counter() - t0

    t1 = wall(dt)
    if 11 * t1 > budget_s:
        return (f"skipped: one sample took {t1:.3g} s (setup included); ten more could "
                f"exceed the {budget_s:g} s budget")
    # the setup (dense expm on small models) jitters by ~0.1 s: take the best of three
    t1 = min(t1, wall(dt), wall(dt))
    max_samples = max(11, int(_STATE_MEMORY / (8 * 2 * model.n)))
    cap = min(max(duration, _EXACT_MAX_DURATION), max_samples * dt)
    d, t = 11 * dt, wall(11 * dt)
    # grow the window until the stepping is a fair share of target_s (noisy when tiny)
    for _ in range(3):
        if t - t1 >= 0.3 * target_s or d >= cap:
            break
        per_s = (t - t1) / (d - dt)
        d_new = cap if per_s <= 0 else min(cap, dt + target_s / per_s)
        d_new = max(d, round(d_new * sample_rate) * dt)
        projected = t1 + max(per_s, 0.0) * (d_new - dt)
        if projected > budget_s:
            break  # keep the measurement we have
        log(f"    {solver}: probe {per_s:.3g} s/s over {d - dt:g} s; measuring over {d_new:g} s")
        d, t = d_new, wall(d_new)
    rate = (t - t1) / (d - dt)
    return _Timing(setup_s=max(t1 - rate * dt, 0.0), step_wall_s=t - t1, window_s=d - dt,
                   partial=False, over_budget=False)


def time_dense_rk4(model: ChainModel, *, duration: float, sample_rate: float, target_s: float,
                   budget_s: float) -> tuple[_Timing, float]:
    """Classical RK4 on the dense state-space matrices, the paper's way.

    ``z' = A z + B u(t)`` with ``A``, ``B`` from ``state_space(model, inputs="droop")``
    made dense and ``u = [omega_sync_head(t), omega_sync_tail(t), 1, 1]`` (the linear
    plant's droop input), stepped exactly as ``chaintension``'s ``rk4`` steps: the target
    step ``rk4_stable_step(linear plant) * RK4_SAFETY``, shortened to divide each sample
    interval, the states stored at every sample.

    Returns
    -------
    timing : _Timing
        Setup (dense matrices and the step bound) and stepping, with the states reached.
    step : float, s
        The target step.
    """
    clock = _Clock(target_s=target_s, budget_s=budget_s, min_window=1.0 / sample_rate)
    drive = _timed(model, clock).drive
    t0 = time.perf_counter()
    ss = state_space(model, inputs="droop")
    a = ss.A.toarray()
    b = ss.B.toarray()
    target = RK4_SAFETY * rk4_stable_step(make_plant("linear", model))
    times = sample_times(duration, sample_rate)
    ones = np.ones(2)

    def f(t: float, z: np.ndarray) -> np.ndarray:
        return a @ z + b @ np.concatenate([drive.sync_speed(t), ones])

    out = np.empty((times.size, a.shape[0]))
    out[0] = z = np.zeros(a.shape[0])
    done = 0
    setup_end = time.perf_counter()
    try:
        for k in range(times.size - 1):
            t0k, t1k = times[k], times[k + 1]
            sub = max(1, int(np.ceil((t1k - t0k) / target - 1e-9)))
            h = (t1k - t0k) / sub
            t = t0k
            for j in range(sub):
                k1 = f(t, z)
                k2 = f(t + h / 2, z + (h / 2) * k1)
                k3 = f(t + h / 2, z + (h / 2) * k2)
                k4 = f(t + h, z + h * k3)
                z = z + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)
                t = t0k + h * (j + 1)
            out[k + 1] = z
            done = k + 1
    except _Stop as stop:
        first = clock.first if clock.first is not None else setup_end
        return (_Timing(setup_s=first - t0, step_wall_s=stop.wall - first,
                        window_s=stop.sim_time, partial=True, over_budget=stop.over_budget,
                        states=out[:done + 1]), target)
    t_end = time.perf_counter()
    first = clock.first if clock.first is not None else setup_end
    return (_Timing(setup_s=first - t0, step_wall_s=t_end - first,
                    window_s=float(times[-1] - times[0]), partial=False, over_budget=False,
                    states=out), target)


# --------------------------------------------------------------------------- the run
def _machine_busy_s() -> float | None:
    """CPU-seconds the whole machine has been busy since boot (Linux ``/proc/stat``)."""
    try:
        with open("/proc/stat", encoding="ascii") as fh:
            fields = fh.readline().split()
    except OSError:
        return None
    if not fields or fields[0] != "cpu":
        return None
    ticks = [int(x) for x in fields[1:]]
    idle = ticks[3] + (ticks[4] if len(ticks) > 4 else 0)  # idle + iowait
    return (sum(ticks[:8]) - idle) / os.sysconf("SC_CLK_TCK")


def _own_cpu_s() -> float:
    t = os.times()
    return t.user + t.system


def _result(n: int, method: str, timing: _Timing, duration: float,
            note: str = "") -> CaseResult:
    rate = timing.step_wall_s / timing.window_s if timing.window_s > 0 else None
    notes = [note] if note else []
    if not timing.split:
        notes.insert(0, "no per-step callback (native stepper?): setup included in the rate")
    status = "measured"
    if timing.partial:
        status = "partial"
        projected = timing.setup_s + (rate or math.inf) * duration
        why = "over budget" if timing.over_budget else "time-boxed"
        notes.insert(0, f"partial ({why}): rate from the first {timing.window_s * 1e3:.3g} ms"
                        f" of {duration * 1e3:.3g} ms; full window extrapolated to "
                        f"{projected:.3g} s")
    return CaseResult(n=n, method=method, status=status,
                      setup_s=timing.setup_s if timing.split else None,
                      window_s=timing.window_s, step_wall_s=timing.step_wall_s,
                      wall_per_sim_s=rate, note="; ".join(notes))


def _agreement(dense: np.ndarray, ours: np.ndarray) -> str:
    k = min(dense.shape[0], ours.shape[0])
    scale = float(np.max(np.abs(ours[:k]))) or 1.0
    err = float(np.max(np.abs(dense[:k] - ours[:k]))) / scale
    return f"states match dense_rk4 to {err:.1e} (relative, {k - 1} samples)"


def run_benchmark(sizes: Sequence[int], *, duration: float, sample_rate: float,
                  target_s: float, budget_s: float, dense_mem_gib: float,
                  log: Callable[[str], None]) -> dict[str, Any]:
    """Measure every case of :data:`CASES` at every loop size.

    Parameters
    ----------
    sizes : sequence of int
        Loop sizes ``n`` (even, at least ``2 * MIN_LINKS_PER_STRAND + 2``).
    duration : float, s
        Simulated window requested of each case.
    sample_rate : float, Hz
    target_s : float, s
        Stepping wall time after which a case is stopped and measured over what it reached.
    budget_s : float, s
        Per-case limit: stepping never runs past it, and a probe that projects more skips
        the case.
    dense_mem_gib : float, GiB
        Largest dense ``A`` the baseline may build.
    log : callable
        Receives progress lines.

    Returns
    -------
    dict
        ``{"meta": ..., "loops": [LoopInfo as dict], "results": [CaseResult as dict]}``.
    """
    paper, face = load_preset("paper"), load_preset("face-300")
    busy0, own0 = _machine_busy_s(), _own_cpu_s()
    started = time.perf_counter()
    # warm-up: first calls into scipy/numpy pay one-off costs that are nobody's setup
    warm = build_model(paper)
    for _, plant, solver in CASES[1:]:
        simulate(warm, duration=2.0 / sample_rate, plant=plant, solver=solver,
                 sample_rate=sample_rate)
    loops: list[LoopInfo] = []
    results: list[CaseResult] = []
    for n in sizes:
        cfg = loop_config(n, paper=paper, face=face)
        model = build_model(cfg)
        log(f"n = {n} (Ns = {cfg.links_per_strand})")
        rows: list[CaseResult] = []
        dense_states = None
        rk4_step = None
        dense_bytes = (2 * n) ** 2 * 8
        if dense_bytes > dense_mem_gib * 2**30:
            rows.append(CaseResult(
                n=n, method="dense_rk4", status="skipped",
                note=f"skipped: dense A would need {dense_bytes / 2**30:.3g} GiB "
                     f"(budget {dense_mem_gib:g} GiB)"))
        else:
            log("  dense_rk4")
            timing, rk4_step = time_dense_rk4(model, duration=duration, sample_rate=sample_rate,
                                              target_s=target_s, budget_s=budget_s)
            dense_states = timing.states
            rows.append(_result(n, "dense_rk4", timing, duration))
        for method, plant, solver in CASES[1:]:
            log(f"  {method}")
            if solver == "exact":
                timing = time_by_difference(model, plant=plant, solver=solver,
                                            duration=duration, sample_rate=sample_rate,
                                            target_s=target_s, budget_s=budget_s, log=log)
                if isinstance(timing, str):
                    rows.append(CaseResult(n=n, method=method, status="skipped", note=timing))
                    continue
                note = ("window sized to the time box (cost per sample is constant)"
                        if abs(timing.window_s - duration) > 0.5 / sample_rate else "")
                rows.append(_result(n, method, timing, duration, note))
                continue
            timing = time_simulate(model, plant=plant, solver=solver, duration=duration,
                                   sample_rate=sample_rate, target_s=target_s,
                                   budget_s=budget_s)
            note = ""
            if method == "rk4/linear" and dense_states is not None and timing.states is not None:
                note = _agreement(dense_states, timing.states)
            rows.append(_result(n, method, timing, duration, note))
        base = rows[0].wall_per_sim_s
        for row in rows:
            ratio = None
            if base is not None and row.wall_per_sim_s:
                ratio = base / row.wall_per_sim_s
            results.append(dataclasses.replace(row, ratio=ratio))
        loops.append(_loop_info(n, cfg, model, paper, rk4_step))
    total = time.perf_counter() - started
    busy1, own1 = _machine_busy_s(), _own_cpu_s()
    # CPU time other processes took while this ran: contention skews the timings
    other_cpu = (None if busy0 is None or busy1 is None
                 else max(0.0, (busy1 - busy0) - (own1 - own0)))
    meta = {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "blas_threads_env": {k: os.environ[k] for k in
                             ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
                             if k in os.environ},
        "other_cpu_s": other_cpu,
        "duration_s": duration,
        "sample_rate_hz": sample_rate,
        "target_s": target_s,
        "budget_s": budget_s,
        "dense_mem_gib": dense_mem_gib,
        "total_wall_s": total,
    }
    return {"meta": meta, "loops": [dataclasses.asdict(x) for x in loops],
            "results": [dataclasses.asdict(r) for r in results]}


# --------------------------------------------------------------------------- output
def _fmt(x: float | None, spec: str) -> str:
    """``x`` formatted with ``spec``; ``"-"`` padded to the same width when ``None``."""
    if x is None:
        width = int("".join(c for c in spec.split(".")[0] if c.isdigit()) or 0)
        return "-".rjust(width)
    return format(x, spec)


def format_report(report: dict[str, Any]) -> str:
    """The report as text: the loops, then the table of cases.

    Parameters
    ----------
    report : dict
        As :func:`run_benchmark` returns it.

    Returns
    -------
    str
    """
    m = report["meta"]
    lines = [
        f"chaintension simulation cost per simulated second (python {m['python']}, numpy "
        f"{m['numpy']}, scipy {m['scipy']}, {m['cpu_count']} CPUs)",
        f"window {m['duration_s']:g} s from rest, {m['sample_rate_hz']:g} Hz samples; "
        f"time box {m['target_s']:g} s, budget {m['budget_s']:g} s per case",
    ]
    other = m.get("other_cpu_s")
    if other is not None and other > 0.05 * m["total_wall_s"]:
        lines.append(f"WARNING: other processes used {other:.0f} CPU-seconds during this "
                     f"{m['total_wall_s']:.0f} s run: contention skews these timings")
    lines += [
        "",
        "loops (n = 2 Ns + 2; 'scaled': pretension, torque, inertia from face-300 x Ns/1974):",
    ]
    for lp in report["loops"]:
        step = ("" if lp["rk4_step_s"] is None
                else f", RK4 step {lp['rk4_step_s'] * 1e6:.4g} us")
        lines.append(
            f"  n={lp['n']:>6}  Ns={lp['links_per_strand']:>5}  "
            f"{'scaled' if lp['scaled'] else 'paper '}  P={lp['pretension_N'] / 1e3:.4g} kN  "
            f"M_rated={lp['rated_torque_Nm'] / 1e3:.4g} kN m  J={lp['inertia_kgm2']:.4g} kg m^2"
            f"  steady T {lp['steady_min_N'] / 1e3:.4g}..{lp['steady_max_N'] / 1e3:.4g} kN{step}"
            + ("  (SLACK in the steady state)" if lp["steady_min_N"] <= 0 else ""))
    lines.append("")
    head = (f"{'n':>6}  {'method':<13} {'setup s':>8}  {'window s':>9}  {'wall s/sim s':>12}  "
            f"{'dense/method':>12}  note")
    lines += [head, "-" * len(head)]
    for r in report["results"]:
        lines.append(
            f"{r['n']:>6}  {r['method']:<13} {_fmt(r['setup_s'], '8.3f')}  "
            f"{_fmt(r['window_s'], '9.4g')}  {_fmt(r['wall_per_sim_s'], '12.4g')}  "
            f"{_fmt(r['ratio'], '12.3g')}  {r['note']}")
    lines += ["", "wall s/sim s: stepping only (setup excluded); dense/method: dense_rk4's "
                  "wall s/sim s at the same n divided by the method's.",
              f"total wall time of the benchmark: {m['total_wall_s']:.1f} s"
              + ("" if other is None else
                 f" (other processes meanwhile: {other:.1f} CPU-seconds)")]
    return "\n".join(lines)


def _size(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"loop size {text!r}: expected an integer") from None
    low = 2 * MIN_LINKS_PER_STRAND + 2
    if n < low or n % 2:
        raise argparse.ArgumentTypeError(
            f"loop size {n}: expected an even integer >= {low} (n = 2 Ns + 2)")
    return n


def _positive(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number") from None
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a finite number > 0")
    return x


def build_parser() -> argparse.ArgumentParser:
    """The command-line parser of this benchmark."""
    p = argparse.ArgumentParser(
        prog="bench_simulate.py",
        description="Simulation cost per simulated second against loop size n, with "
                    "dense-matrix RK4 (the paper's way) as the baseline measured in the "
                    "same run.")
    p.add_argument("--sizes", type=_size, nargs="+", default=list(DEFAULT_SIZES), metavar="N",
                   help="loop sizes n = 2 Ns + 2 (default: %(default)s)")
    p.add_argument("--duration", type=_positive, default=0.5, metavar="S",
                   help="simulated window per case, s (default: %(default)s)")
    p.add_argument("--sample-rate", type=_positive, default=1000.0, metavar="HZ",
                   help="output sample rate, Hz (default: %(default)s)")
    p.add_argument("--target-s", type=_positive, default=3.0, metavar="S",
                   help="stop a case's stepping after this many wall seconds and measure "
                        "over the simulated time reached (default: %(default)s)")
    p.add_argument("--budget-s", type=_positive, default=60.0, metavar="S",
                   help="per-case time limit: stepping never runs past it and a case whose "
                        "probe projects more is skipped (default: %(default)s)")
    p.add_argument("--dense-mem-gib", type=_positive, default=2.0, metavar="GIB",
                   help="largest dense A the baseline may build (default: %(default)s)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    avoid_hugepage_stalls()  # see chaintension.memory
    """Run the benchmark and print the report.

    Parameters
    ----------
    argv : sequence of str, optional
        Command-line arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit code: 0.
    """
    args = build_parser().parse_args(argv)

    def log(line: str) -> None:
        if not args.quiet:
            print(line, file=sys.stderr, flush=True)

    report = run_benchmark(args.sizes, duration=args.duration, sample_rate=args.sample_rate,
                           target_s=args.target_s, budget_s=args.budget_s,
                           dense_mem_gib=args.dense_mem_gib, log=log)
    if args.json:
        print(json.dumps(report, indent=2, allow_nan=False, default=_json_default))
    else:
        print(format_report(report))
    return 0


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


if __name__ == "__main__":
    raise SystemExit(main())
