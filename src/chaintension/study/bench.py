"""Whole-face estimation benchmark: the large-scale observer against the dense baseline.

The large-scale observer is the modal Kalman filter of :mod:`chaintension.observe.modal`:
the lowest modes of the full link-resolution model (sparse shift-invert eigensolve), a
static correction for the rest (sparse solves), a dense Riccati solve only on the kept
modal states, and a batch estimator whose per-sample loop is on those states; the tension
at every link is reconstructed by one matrix product over all samples. Design cost is
``O(n r)`` plus ``O(r**3)``; estimation ``O(r**2)`` per sample plus ``O(n r)`` for the
reconstruction, so it is linear in ``n`` at fixed ``r``.

The baseline is the dense full-order steady-state Kalman filter of the same model
(``scipy.linalg.solve_discrete_are`` on ``2 n + 2`` states, ``O(n**3)``), measured at the
largest sizes that finish within the time budget, with python-control's ``dlqe`` timed
beside it where installed.
"""

from __future__ import annotations

import dataclasses
import resource
import time
from collections.abc import Callable

import numpy as np

from ..config import SCHEMA, ConveyorConfig
from ..errors import SimulationError
from ..io.layout import SensorLayout, equal_interval_layout
from ..io.sensor_table import SensorData
from ..io.sensors import synthesize
from ..model.chain import ChainModel, build_model
from ..observe import design_observer
from ..observe.estimator import estimate
from ..observe.modal import default_modes
from ..simulation.run import simulate
from .evaluate import rms_error

__all__ = ["bench_table", "run_bench", "scaling", "sprocket_mask", "lengthened"]


def sprocket_mask(model: ChainModel, distance: float) -> np.ndarray:
    """True for contact points farther than ``distance`` (m, along the loop) from both
    sprockets."""
    t = model.table
    pos = t.contact_position
    head = np.minimum(pos, t.loop_length - pos)
    tail_pos = t.element_position[t.tail_index]
    return (head > distance) & (np.abs(pos - tail_pos) > distance + np.pi * t.tail_radius / 2)


def lengthened(cfg: ConveyorConfig, n: int, *, scale_loads: bool = False) -> ConveyorConfig:
    """``cfg`` with its centre distance set for ``n = 2 Ns + 2`` elements.

    With ``scale_loads``, pretension, rated torque and sprocket inertia grow with
    ``Ns / cfg.links_per_strand`` as the resistance does, so the steady state of a longer
    loop stays free of slack (the loop is then a plausible conveyor, not only a size).
    """
    if n == cfg.n_elements:
        return cfg  # its own size (not ``Ns * pitch``, which rounds the centre distance)
    ns = (n - 2) // 2
    cd = ns * cfg.chain.pitch
    allow = set(cfg.allow_implausible)
    if cd > SCHEMA["conveyor"]["centre_distance"].constraint.plausible[1]:
        allow.add("conveyor.centre_distance")  # a size for scaling, longer than any face
    out = cfg.replace(conveyor=dataclasses.replace(cfg.conveyor, centre_distance=cd),
                      allow_implausible=tuple(sorted(allow)))
    if not scale_loads:
        return out
    s = ns / cfg.links_per_strand
    return out.replace(
        conveyor=dataclasses.replace(out.conveyor, pretension=s * cfg.conveyor.pretension),
        drive=dataclasses.replace(out.drive, rated_torque=s * cfg.drive.rated_torque),
        sprocket_head=dataclasses.replace(out.sprocket_head,
                                          inertia=s * cfg.sprocket_head.inertia),
        sprocket_tail=dataclasses.replace(out.sprocket_tail,
                                          inertia=s * cfg.sprocket_tail.inertia))


def _in_process(fn: Callable[[], dict], budget_s: float) -> dict:
    """Run ``fn`` and record the process's peak resident memory so far (MiB).

    The peak includes everything the process did before (the truth simulation), so it is an
    upper bound on what the observer needs. A run that overshoots ``budget_s`` is reported
    and stops the series of larger sizes.
    """
    t0 = time.perf_counter()
    out = fn()
    out["wall_s"] = time.perf_counter() - t0
    out["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    out["over_budget"] = out["wall_s"] > budget_s
    return out


def _truth_and_data(cfg: ConveyorConfig, q: int, duration: float):
    """Lumped truth, equal-interval sensor data (seed 0) and the far-from-sprocket mask."""
    model = build_model(cfg)
    truth = simulate(model, duration=duration, plant="lumped", solver="rk4",
                     sample_rate=cfg.sensors.rate).to_xarray()
    layout = equal_interval_layout(model, q, cfg.sensors)
    data = synthesize(truth, layout, rng=np.random.default_rng(0))
    return model, truth, layout, data, sprocket_mask(model, 5.0)


def _observer_run(model: ChainModel, data: SensorData, layout: SensorLayout, truth,
                  modes: int | None, window, away: np.ndarray) -> Callable[[], dict]:
    def run() -> dict:
        t0 = time.perf_counter()
        design = design_observer(model, layout, modes=modes)
        design_s = time.perf_counter() - t0
        res = estimate(design, data)
        err = rms_error(res.to_xarray(), truth, window=window)
        return {"n_elements": model.n, "n_states": design.system.n_states,
                "modes": modes, "design_s": design_s,
                "realtime_factor": res.realtime_factor, "rms_relative": err.rms_relative,
                "max_rms_relative_away": float(err.rms[away].max() / err.mean_tension),
                "max_rms_relative_near": float(err.rms[~away].max() / err.mean_tension)
                if (~away).any() else 0.0}
    return run


def _dlqe_time(model: ChainModel, layout: SensorLayout) -> float | None:
    try:
        import control
    except ImportError:
        return None
    from ..observe.system import observer_system

    s = observer_system(model, layout)
    t0 = time.perf_counter()
    control.dlqe(s.Phi, np.eye(s.n_states), s.H, s.Qd, np.eye(s.n_outputs))
    return time.perf_counter() - t0


def run_bench(cfg: ConveyorConfig, *, q: int = 16, duration: float | None = None,
              baseline_sizes=(146, 246, 402), budget_s: float = 300.0,
              say: Callable[[str], None] = lambda _m: None) -> dict:
    """Benchmark whole-conveyor estimation on ``cfg`` and the dense baseline.

    Returns a dict with ``n_elements, design_s, realtime_factor, rms_relative,
    peak_rss_mib`` for the large-scale method on ``cfg`` (lumped truth, ``q`` sensors,
    the configured noise), and under ``"baseline"`` the same figures for the dense full-order
    Kalman filter at each size that finished, with our method on the same data and the
    ratios.
    """
    ramp = cfg.drive.ramp_time
    duration = duration or ramp + 2.0
    window = (ramp + 0.5, duration)
    if window[0] >= window[1]:
        raise SimulationError(f"duration {duration} s leaves no steady window after the ramp")
    say(f"truth: lumped plant, {cfg.n_elements} elements, {duration:g} s ...")
    model, truth, layout, data, away = _truth_and_data(cfg, q, duration)
    modes = default_modes(model, cfg.sensors.rate)
    say(f"large-scale observer: {modes} modes ...")
    ours = _in_process(_observer_run(model, data, layout, truth, modes, window, away), budget_s)
    out = dict(ours)
    out["method"] = "modal Kalman filter with static correction"
    out["window_s"] = list(window)
    base = []
    for n in baseline_sizes:
        c = lengthened(cfg, n)
        say(f"dense baseline at n = {c.n_elements} ...")
        # a baseline of the configuration's own size runs on the same truth and data
        m, tr, lay, d, aw = ((model, truth, layout, data, away) if c == cfg
                             else _truth_and_data(c, q, duration))
        dense = _in_process(_observer_run(m, d, lay, tr, None, window, aw), budget_s)
        if dense["over_budget"]:
            say(f"dense baseline at n = {m.n} took {dense['wall_s']:.0f} s > {budget_s:g} s: "
                "stopping the series")
        mine = _in_process(_observer_run(m, d, lay, tr, default_modes(m, c.sensors.rate), window,
                                       aw), budget_s)
        entry = {"method": "dense full-order Kalman (scipy solve_discrete_are)", **dense,
                 "dlqe_design_s": _dlqe_time(m, lay) if m.n <= 250 else None,
                 "ours_same_data": mine,
                 "rms_ratio_ours_over_dense": mine["rms_relative"] / dense["rms_relative"],
                 "design_ratio_dense_over_ours": dense["design_s"] / mine["design_s"]}
        base.append(entry)
        if dense["over_budget"]:
            break
    out["baseline"] = base
    if base:
        big = base[-1]
        # dense design is O(N^3): extrapolate the largest measured one to this size
        factor = (model.n / big["n_elements"]) ** 3
        out["dense_extrapolated"] = {
            "label": "EXTRAPOLATED (not measured): dense design time scaled by n^3 from "
                     f"n = {big['n_elements']}",
            "n_elements": model.n, "design_s": big["design_s"] * factor,
            "design_ratio_dense_over_ours": big["design_s"] * factor / out["design_s"]}
    return out


def _row(label: str, r: dict) -> str:
    def pct(x):
        return f"{100 * x:8.3f}" if x is not None else f"{'-':>8s}"
    rt = r.get("realtime_factor")
    rss = r.get("peak_rss_mib")
    return (f"{label:24s} {r['n_elements']:7d} {r.get('n_states', 0):7d} "
            f"{r['design_s']:9.3g} {rt if rt is not None else float('nan'):9.3g} "
            f"{pct(r.get('rms_relative'))} {pct(r.get('max_rms_relative_away'))} "
            f"{pct(r.get('max_rms_relative_near'))} "
            f"{rss if rss is not None else float('nan'):9.0f}")


def bench_table(out: dict) -> str:
    """The result of :func:`run_bench` (and ``"scaling"``, if there) as a plain-text table.

    One row per measured run: ours on the configured conveyor, then per baseline size the
    dense full-order Kalman filter and ours on the same data; the extrapolated dense design
    time is labelled as such; then the scaling rows. Ratios as ``dense / ours``.
    """
    head = (f"{'run':24s} {'n':>7s} {'states':>7s} {'design s':>9s} {'x realtime':>9s} "
            f"{'RMS %':>8s} {'max away':>8s} {'max near':>8s} {'peak MiB':>9s}")
    lines = [f"{out.get('method', 'ours')}, window {out['window_s'][0]:g}-"
             f"{out['window_s'][1]:g} s, {out.get('modes')} modes "
             f"(RMS as % of the mean tension; away/near: 5 m from the sprockets)",
             head, _row("ours", out)]
    for b in out.get("baseline", []):
        lines.append(_row("dense Kalman", b))
        lines.append(_row("  ours, same data", b["ours_same_data"]))
        lines.append(f"{'':24s} ratios: RMS ours/dense {b['rms_ratio_ours_over_dense']:.3g}, "
                     f"design dense/ours {b['design_ratio_dense_over_ours']:.3g}"
                     + (f", python-control dlqe {b['dlqe_design_s']:.3g} s"
                        if b.get("dlqe_design_s") is not None else "")
                     + (" (over budget: series stopped)" if b.get("over_budget") else ""))
    ext = out.get("dense_extrapolated")
    if ext:
        lines.append(f"dense design at n = {ext['n_elements']}: {ext['design_s']:.3g} s, "
                     f"{ext['design_ratio_dense_over_ours']:.3g}x ours ({ext['label']})")
    sc = out.get("scaling")
    if sc:
        lines.append(f"scaling at {sc['modes']} modes: step cost ~ n^{sc['exponent']:.2f}")
        lines.append(f"{'n':>7s} {'design s':>9s} {'step us':>9s}")
        lines += [f"{r['n_elements']:7d} {r['design_s']:9.3g} {r['step_us']:9.3g}"
                  for r in sc["rows"]]
    return "\n".join(lines)


def scaling(cfg: ConveyorConfig, sizes=(500, 2000, 8000, 16000), *, samples: int = 1000,
            q: int = 16, modes: int | None = None,
            say: Callable[[str], None] = lambda _m: None) -> dict:
    """Cost per estimation step against ``n`` at fixed kept modes (default: what ``cfg``'s
    own loop keeps), and the exponent of a power-law fit."""
    rows = []
    modes = modes or default_modes(build_model(cfg), cfg.sensors.rate)
    for n in sizes:
        c = lengthened(cfg, n)
        m = build_model(c)
        lay = equal_interval_layout(m, q, c.sensors)
        say(f"scaling: n = {m.n}, {modes} modes ...")
        t0 = time.perf_counter()
        design = design_observer(m, lay, modes=modes)
        design_s = time.perf_counter() - t0
        ss = m.steady_state()
        t = np.arange(samples) / c.sensors.rate
        rng = np.random.default_rng(0)
        ten = ss.tension[list(lay.points)] * (1 + 0.01 * rng.standard_normal((samples, lay.q)))
        spd = ss.sprocket_speed + 0.001 * rng.standard_normal((samples, 2))
        data = SensorData(time=t, points=np.array(lay.points), tension=ten, speed=spd,
                          torque=np.tile(ss.torque, (samples, 1)))
        res = estimate(design, data)
        rows.append({"n_elements": m.n, "design_s": design_s,
                     "step_us": 1e6 * res.run_s / samples})
    ns = np.array([r["n_elements"] for r in rows], float)
    cost = np.array([r["step_us"] for r in rows])
    slope = float(np.polyfit(np.log(ns), np.log(cost), 1)[0]) if len(rows) > 1 else float("nan")
    return {"modes": modes, "rows": rows, "exponent": slope}
