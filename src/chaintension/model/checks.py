"""Is the configured conveyor one that can run? Checks on the built model and its steady state.

:mod:`chaintension.config` checks each value against its own range; a conveyor whose
values are each plausible can still be absurd as a whole. These checks read the model's
closed-form steady state (MODEL.md section 6) and sort what they find in two kinds:

Errors (:class:`~chaintension.errors.ConfigError`, no override): a conveyor that cannot
exist or cannot run, where a simulation or an estimate would be meaningless:

- a non-finite element table, drive or steady state (values so extreme that the arithmetic
  overflows or underflows, possible only with ``allow_implausible``);
- droop drives that stall: the loop's resistance needs more torque than the drives give
  before their speed reaches zero (steady slip >= 1, a chain running backwards);
- a steady-state tension at or above the breaking force (the chain breaks in running).

Warnings (returned as one-line strings; the command line prints each as ``warning: ...`` on
stderr): a conveyor that runs but that no one would build or run for long:

- slack links (steady tension <= 0): the linear model and the observers assume a taut chain;
- drives beyond :data:`OVERLOAD_SLIP` times their rated slip (far beyond rated torque);
- a steady-state safety factor on the breaking force below :data:`MIN_SAFETY_FACTOR`;
- a chain speed above :data:`MAX_CHAIN_SPEED`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import ConfigError

__all__ = ["MAX_CHAIN_SPEED", "MIN_SAFETY_FACTOR", "OVERLOAD_SLIP", "check_runnable",
           "conveyor_warnings"]

#: Steady slip, as a multiple of the rated slip, beyond which the drives are overloaded.
OVERLOAD_SLIP = 3.0
#: Breaking force over the steady peak tension below which a warning is given (scraper
#: conveyor chains are laid out for a factor of 3 to 5 in steady running).
MIN_SAFETY_FACTOR = 2.0
#: m/s; armoured face conveyors run at 0.5 to 2 m/s.
MAX_CHAIN_SPEED = 4.0


def _finite(name: str, value: Any) -> None:
    if not np.all(np.isfinite(np.asarray(value, dtype=float))):
        raise ConfigError(
            f"the configuration gives a non-finite {name}: its values are too extreme for "
            f"the arithmetic (check the keys listed in allow_implausible)")


def check_runnable(model: Any) -> None:
    """Raise :class:`~chaintension.errors.ConfigError` if ``model`` cannot run.

    Parameters
    ----------
    model : ChainModel
        A full-resolution or lumped model with its configuration.

    Raises
    ------
    ConfigError
        On a non-finite table, drive or steady state, stalled droop drives, or a steady
        tension at or above the breaking force. The message names the cause and the keys.
    """
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        _check_runnable(model)


def _check_runnable(model: Any) -> None:
    t = model.table
    for name in ("mass", "stiffness", "damping", "resistance"):
        _finite(f"element {name}", getattr(t, name))
    _finite("droop gain", model.drive.gain)
    ss = model.steady_state()
    cfg = model.config
    if model.drive.mode == "droop":
        _finite("steady chain speed", ss.chain_speed)
        if not ss.chain_speed > 0:
            need = float(t.resistance.sum()) * float(t.radii.mean()) / int(
                model.drive.driven.sum())
            strands = cfg.chain.strands if cfg is not None else 1
            rated = cfg.drive.rated_torque if cfg is not None else float("nan")
            raise ConfigError(
                f"drive.rated_torque = {rated:g}: the droop drives stall (steady slip "
                f"{float(1 - ss.chain_speed / (model.drive.speed * t.radii.mean())):.3g} >= 1,"
                f" chain speed {float(ss.chain_speed):.3g} m/s); the loop's resistance needs "
                f"about {need * strands:.4g} N m per shaft; raise drive.rated_torque or "
                f"drive.rated_slip, or lower the friction or the load")
    _finite("steady-state tension", ss.tension)
    _finite("steady-state torque", ss.torque)
    if cfg is not None:
        peak = float(ss.tension.max())
        if peak >= cfg.chain.breaking_force:
            raise ConfigError(
                f"chain.breaking_force = {cfg.chain.breaking_force:g}: the steady-state peak "
                f"tension {peak:.4g} N per strand reaches it: the chain breaks in running; "
                f"lower the pretension, the load or the friction")


def conveyor_warnings(model: Any) -> list[str]:
    """One-line warnings about a conveyor that runs but is doubtful (see the module).

    Parameters
    ----------
    model : ChainModel
        A model that passed :func:`check_runnable`.

    Returns
    -------
    list of str
        Empty when nothing is doubtful.
    """
    ss = model.steady_state()
    cfg = model.config
    out: list[str] = []
    tmin, tmax = float(ss.tension.min()), float(ss.tension.max())
    if tmin <= 0:
        out.append(f"the steady state has slack links (tension down to {tmin / 1e3:.1f} kN "
                   f"<= 0): raise the pretension")
    if cfg is None:
        return out
    if model.drive.mode == "droop":
        slip = float(np.max(1 - ss.sprocket_speed[model.drive.driven] / cfg.drive.speed))
        if slip > OVERLOAD_SLIP * cfg.drive.rated_slip:
            out.append(f"the drives are overloaded: steady slip {slip:.3g} is over "
                       f"{OVERLOAD_SLIP:g}x the rated slip {cfg.drive.rated_slip:g} "
                       f"(torque far above drive.rated_torque = {cfg.drive.rated_torque:g})")
    if tmax > 0 and cfg.chain.breaking_force / tmax < MIN_SAFETY_FACTOR:
        out.append(f"safety factor {cfg.chain.breaking_force / tmax:.2f} on the breaking "
                   f"force in steady running (peak {tmax / 1e3:.1f} kN per strand, "
                   f"chain.breaking_force {cfg.chain.breaking_force / 1e3:.1f} kN): "
                   f"below {MIN_SAFETY_FACTOR:g}")
    if abs(float(ss.chain_speed)) > MAX_CHAIN_SPEED:
        out.append(f"chain speed {float(ss.chain_speed):.3g} m/s is above "
                   f"{MAX_CHAIN_SPEED:g} m/s, faster than any scraper conveyor runs")
    return out
