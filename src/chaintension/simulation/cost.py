"""What a simulation will cost before it starts: steps, element-steps, seconds.

A configuration can be valid and still ask for days of computing: a stiff chain (``EA``
1e20 N), a long Kelvin damping time or a tiny friction regularisation shrink the explicit
RK4 step (its stability bound), a long face multiplies the elements. :func:`simulation_cost`
counts the work from the model alone, in ``O(n)``, and :func:`check_cost` refuses a run
above a limit with a message that names the cause and the override, so the command line
can say so before the first step instead of hanging.

The seconds are an estimate: ``steps * (a + b n)`` with per-plant constants
(:data:`STEP_SECONDS`) measured on the development machine (2 shared cores; rerun
``benchmarks/simulation_cost.py`` to see predicted against measured on yours). They are
right to a factor of about 3; the step and element counts are exact for RK4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import SimulationError
from ..model.chain import ChainModel
from .integrate import RK4_SAFETY, rk4_stable_step
from .plants import make_plant
from .stability import rk4_stability_radius

__all__ = ["STEP_SECONDS", "SimulationCost", "check_cost", "simulation_cost"]

#: Seconds per RK4 step ``(a, b)``, as ``a + b n`` for ``n`` elements, per plant: fitted to
#: the paper preset (n = 146) and face-300 (n = 3,950) on the development machine.
STEP_SECONDS: dict[str, tuple[float, float]] = {
    "lumped": (1.7e-4, 6.4e-8),
    "linear": (1.0e-4, 1.8e-7),
    "prototype": (1.1e-4, 6.7e-7),
}
#: Above this many elements the RK4 bound comes from Gershgorin's circles (O(n)) rather
#: than the plant's own spectrum bound (which runs ARPACK: 40 s at 1.3 M elements).
EXACT_BOUND_LIMIT = 20_000
#: The prototype plant's contact stiffness halves its step against the lumped plant's
#: (measured: 0.56 on the paper preset, 0.47 on face-300); used with the Gershgorin bound.
_PROTOTYPE_STEP_RATIO = 0.45


@dataclass(frozen=True)
class SimulationCost:
    """The work of one run.

    Attributes
    ----------
    n : int
        Elements.
    samples : int
        Output samples.
    step : float, s
        Integrator step (RK4: the stable step with its safety factor, or the given one).
    steps : int
        Integrator steps (RK4: exact; implicit and exact solvers: at least one per sample).
    seconds : float, s
        Estimated wall time (about a factor of 3 either way).
    exact : bool
        Whether ``steps`` is the count (RK4) or a lower bound (the other solvers).
    """

    n: int
    samples: int
    step: float
    steps: int
    seconds: float
    exact: bool

    def describe(self) -> str:
        """One line: steps, elements, estimated time."""
        at_least = "" if self.exact else "at least "
        return (f"{at_least}{self.steps:.3g} steps of {self.step:.3g} s over {self.n} "
                f"elements, about {_duration(self.seconds)}")


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "forever"
    for unit, size in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if seconds >= 2 * size:
            return f"{seconds / size:.3g} {unit}"
    return f"{seconds:.3g} s"


def _gershgorin_step(model: ChainModel, plant: str) -> float:
    """RK4 step from O(n) bounds: Gershgorin's ``omega_max``, the Kelvin damping curve and
    the local dissipative terms (friction slope, droop drives), as the plants bound them."""
    t = model.table
    k, m = t.stiffness, t.mass
    w2 = 2 * (k + np.roll(k, 1)) / m
    wmax = float(np.sqrt(w2.max()))
    beta = float(np.max(t.damping / k))
    w = np.linspace(0.0, wmax, 120)
    re = -beta * w**2 / 2
    im = w * np.sqrt(np.clip(1 - (beta * w / 2) ** 2, 0.0, None))
    root = np.sqrt(np.clip((beta * w / 2) ** 2 - 1, 0.0, None)) * w
    lam = np.concatenate([re + 1j * im, re - root])
    extra = []
    if plant != "linear" and model.config is not None:
        extra.append(t.resistance / model.config.friction.regularisation_speed / m)
    if model.drive.mode == "droop":
        extra.append(model.drive_damping() / m[model.sprocket_rows()])
    if extra:
        lam = np.concatenate([lam, -np.abs(np.concatenate(extra))])
    lam = lam[np.abs(lam) > 0]
    if lam.size == 0:
        return math.inf
    # many eigenvalues share a direction (all the real ones): scan each direction once
    angle, inverse = np.unique(np.round(np.angle(lam), 9), return_inverse=True)
    radius = rk4_stability_radius(angle)[inverse]
    h = float(np.min(radius / np.abs(lam)))
    return h * _PROTOTYPE_STEP_RATIO if plant == "prototype" else h


def simulation_cost(model: ChainModel, *, duration: float, plant: str = "lumped",
                    solver: str | None = None, sample_rate: float = 1000.0,
                    step: float | None = None) -> SimulationCost:
    """Count the work of a run before starting it.

    Parameters
    ----------
    model : ChainModel
    duration : float, s
    plant, solver, sample_rate, step
        As :func:`chaintension.simulation.run.simulate`.

    Returns
    -------
    SimulationCost
    """
    solver = solver or "rk4"
    n = model.n
    samples = int(math.floor(duration * sample_rate + 1e-9)) + 1
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        if solver == "rk4":
            if step is None:
                if n <= EXACT_BOUND_LIMIT:
                    bound = rk4_stable_step(make_plant(plant, model))
                else:
                    bound = _gershgorin_step(model, plant)
                h = RK4_SAFETY * bound
            else:
                h = float(step)
            per_sample = max(1.0, math.ceil(1.0 / (sample_rate * h) - 1e-9)) if h > 0 else math.inf
            steps_f = (samples - 1) * per_sample
            exact = True
        else:
            h = 1.0 / sample_rate
            steps_f = float(samples - 1)
            exact = False
    a, b = STEP_SECONDS.get(plant, STEP_SECONDS["prototype"])
    seconds = steps_f * (a + b * n)
    steps = int(steps_f) if math.isfinite(steps_f) and steps_f < 2**62 else 2**62
    return SimulationCost(n=n, samples=samples, step=h, steps=steps, seconds=seconds,
                          exact=exact)


def check_cost(cost: SimulationCost, *, limit_s: float) -> None:
    """Raise :class:`~chaintension.errors.SimulationError` if ``cost`` is over ``limit_s``.

    The message gives the counts and the estimate, the likely causes (a short stable step:
    stiff or heavily damped links, a tiny friction regularisation; many elements: a long
    face) and the overrides (``--allow-long`` on the command line, a coarser model with
    ``--I0``, a shorter ``--duration``).
    """
    if cost.seconds <= limit_s:
        return
    cause = (f"the stable RK4 step is only {cost.step:.3g} s (stiff or heavily damped links, "
             f"or a tiny friction.regularisation_speed)" if cost.exact and cost.step < 1e-5
             else f"{cost.n} elements")
    raise SimulationError(
        f"this run would take {cost.describe()}, over the limit of {_duration(limit_s)}: "
        f"{cause}; shorten --duration, lump links with --I0, or pass --allow-long")
