"""Sensor placement: ``design`` (how many tension sensors, where, and what they buy)."""

from __future__ import annotations

import argparse
import sys

from ..errors import ChaintensionError
from ._common import add_source, conveyor_config, int_list, positive_float, positive_int, window

__all__ = ["add_parsers"]


def _allowed(text: str) -> float | list[int]:
    """``--allowed``: a spacing in metres (``10``, ``7.5``) or contact points (``0,18,36``)."""
    if "," in text:
        return int_list(text)
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a spacing in metres or comma-separated contact points, got {text!r}"
        ) from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"expected a spacing in metres > 0, got {v:g}")
    return v


def _cmd_design(args: argparse.Namespace) -> int:
    from ..model.chain import build_model
    from ..observe.system import ObserverNoise
    from ..study.placement import PlacementSettings, place_sensors
    from ..study.placement_check import check_placement
    from ..study.placement_report import write_placement
    from ..study.report import markdown_table

    cfg = conveyor_config(args)
    model = build_model(cfg, I0=args.I0)
    noise = ObserverNoise(force=args.force_noise) if args.force_noise else ObserverNoise()
    modes: int | str | None = "auto" if args.modes is None else args.modes
    settings = PlacementSettings.from_config(cfg, q_max=args.q_max, allowed=args.allowed,
                                             screen=args.screen,
                                             exchange_moves=args.exchange_moves,
                                             modes=modes, noise=noise)

    from ..simulation.plants import PLANTS

    bad = [p for p in args.check_plants if p not in PLANTS]
    if bad and not args.no_check:
        raise ChaintensionError(f"--check-plants: unknown truth plant {bad[0]!r}; expected "
                                f"one of: {', '.join(PLANTS)}")
    if args.check_q and not args.no_check:
        qs = sorted(set(args.check_q))
        if not qs or qs[-1] > args.q_max or qs[0] < 1:
            raise ChaintensionError(f"--check-q {','.join(map(str, qs))}: expected values "
                                    f"in 1..{args.q_max} (--q-max)")

    def say(msg: str) -> None:
        if not args.quiet:
            print(msg, file=sys.stderr, flush=True)

    result = place_sensors(model, settings, progress=say)
    check = None
    if not args.no_check:
        if not args.check_q:  # three spread over the detectable layouts
            ok = [q for q, pts in enumerate(result.chosen, start=1) if pts]
            qs = sorted({ok[len(ok) // 3], ok[(2 * len(ok)) // 3], ok[-1]})
        check = check_placement(model, result, qs=qs, plants=args.check_plants,
                                duration=args.check_duration,
                                window=tuple(args.check_window), seed=args.seed,
                                noise=noise, rate=settings.rate,
                                tension_noise=settings.tension_noise,
                                speed_noise=settings.speed_noise,
                                truth_model=build_model(cfg) if args.I0 > 1 else None,
                                progress=say)
    source = f"--preset {args.preset}" if args.preset else args.config
    cmd = f"chaintension design {source} --q-max {args.q_max} --out {args.out}"
    if args.allowed:
        allowed = args.allowed
        cmd += " --allowed " + (",".join(map(str, allowed)) if isinstance(allowed, list)
                                else f"{allowed:g}")
    path = write_placement(result, args.out, check=check, command=cmd, title=cfg.name)
    print(markdown_table(result.table))
    if check is not None:
        print(markdown_table(check))
    print(f"wrote {path} (placement.csv, positions.csv, accuracy.png, layout.png, sigma.nc"
          f"{', check.csv' if check is not None else ''}) in {result.wall_s:.1f} s of "
          "placement")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add this group's sub-commands to the ``chaintension`` parser."""
    p = sub.add_parser("design", help="choose tension sensor positions for q = 1..q_max "
                       "(worst predicted 1 sigma), against equal intervals")
    add_source(p)
    p.add_argument("--q-max", type=positive_int, required=True, help="most tension sensors")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--allowed", type=_allowed, default=None,
                   help="where sensors may go: a spacing in metres along the loop (10) or "
                        "contact points (0,18,36); default sensors.allowed of the config")
    p.add_argument("--I0", type=positive_int, default=1, help="design on a lumped model")
    p.add_argument("--modes", type=positive_int, default=None,
                   help="modal observer with this many modes (default: as `estimate`)")
    p.add_argument("--force-noise", type=positive_float, default=None,
                   help="process force noise per element, N/sqrt(Hz) (default 20)")
    p.add_argument("--screen", type=positive_int, default=4,
                   help="exact Riccati solves per greedy step (default 4)")
    p.add_argument("--exchange-moves", type=int, default=4,
                   help="exchange refinement moves per q (default 4; 0: greedy only)")
    p.add_argument("--check-q", type=int_list, default=None,
                   help="check these q against simulated truths, e.g. 4,8,12 (default: "
                        "three spread over 1..q_max)")
    p.add_argument("--no-check", action="store_true",
                   help="skip the check against simulated truths")
    p.add_argument("--check-plants", type=lambda s: [x for x in s.split(",") if x],
                   default=["lumped", "prototype"], help="truth plants (default "
                   "lumped,prototype)")
    p.add_argument("--check-duration", type=positive_float, default=3.0, help="s")
    p.add_argument("--check-window", type=window, default=[1.5, 3.0],
                   help="START,END s of the measured error")
    p.add_argument("--seed", type=int, default=0, help="sensor noise seed of the check")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(handler=_cmd_design)
