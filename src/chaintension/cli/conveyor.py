"""The conveyor itself: ``config show|check`` and ``modes``."""

from __future__ import annotations

import argparse
import json

from ..config import config_to_toml, preset_text
from ._common import (
    add_source,
    conveyor_config,
    positive_int,
    say_conveyor_warnings,
)

__all__ = ["add_parsers"]


def _cmd_config(args: argparse.Namespace) -> int:
    if args.action == "show":
        cfg = conveyor_config(args)
        if args.preset and not args.full:
            # the preset as shipped, comments included, then nothing is hidden: the
            # defaults it leaves out are printed by --full
            print(preset_text(args.preset), end="")
        else:
            print(config_to_toml(cfg), end="")
        return 0
    cfg = conveyor_config(args)
    from ..model.chain import build_model

    model = build_model(cfg)  # raises on a conveyor that cannot run
    ss = model.steady_state()
    shafts = zip(("head", "tail"), ss.torque)
    slip = 1 - ss.sprocket_speed / cfg.drive.speed
    print(f"{cfg.name}: valid. Ns = {cfg.links_per_strand} links per strand, "
          f"n = {model.n} elements, loop {model.table.loop_length:.2f} m")
    print(f"steady state: chain speed {ss.chain_speed:.4f} m/s, torque per shaft "
          f"{', '.join(f'{d} {t * cfg.chain.strands / 1e3:.1f} kN m' for d, t in shafts)}"
          f" (rated {cfg.drive.rated_torque / 1e3:.1f}), slip {slip.max():.4f} "
          f"(rated {cfg.drive.rated_slip})")
    print(f"tension {ss.tension.min() / 1e3:.1f} .. {ss.tension.max() / 1e3:.1f} kN "
          f"(breaking force {cfg.chain.breaking_force / 1e3:.0f} kN)")
    say_conveyor_warnings(cfg, model)
    return 0


def _cmd_modes(args: argparse.Namespace) -> int:
    from ..model.chain import build_model
    from ..model.modes import natural_frequencies

    model = build_model(conveyor_config(args), I0=args.I0)
    f = natural_frequencies(model, args.count)
    if args.json:
        print(json.dumps({"frequencies": [float(x) for x in f]}))
    else:
        print(f"lowest {len(f)} undamped natural frequencies (Hz), n = {model.n} elements:")
        for j, x in enumerate(f, 1):
            print(f"{j:4d}  {x:12.4f}")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add this group's sub-commands to the ``chaintension`` parser."""
    p = sub.add_parser("config", help="show a preset's TOML or check a conveyor file")
    p.add_argument("action", choices=["show", "check"])
    add_source(p)
    p.add_argument("--full", action="store_true",
                   help="show: print every key with its value (defaults included)")
    p.set_defaults(handler=_cmd_config)

    p = sub.add_parser("modes", help="lowest undamped natural frequencies (Hz)")
    add_source(p)
    p.add_argument("--count", type=positive_int, default=20)
    p.add_argument("--I0", type=positive_int, default=1, help="lump I0 links per element")
    p.add_argument("--json", action="store_true", help='print {"frequencies": [...]}')
    p.set_defaults(handler=_cmd_modes)
