"""Simulate a conveyor and make sensor data from the run: ``simulate``, ``sensors``."""

from __future__ import annotations

import argparse
import sys

from ..errors import ChaintensionError
from ..io.ncappend import COMPRESSIONS, DEFAULT_COMPRESSION
from ..simulation.blocks import PRECISIONS
from ..simulation.integrate import INTEGRATORS
from ..simulation.plants import PLANTS
from ._common import (
    add_source,
    conveyor_config,
    int_list,
    nonnegative_int,
    positive_float,
    positive_int,
    save_figure,
    say_conveyor_warnings,
)

__all__ = ["add_parsers"]

#: Estimated wall time (s) above which ``simulate`` refuses to start without --allow-long.
LONG_RUN_S = 3600.0
#: Estimated wall time (s) above which ``simulate`` says what the run will cost.
SAY_COST_ABOVE_S = 20.0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from ..io.output import check_output
    from ..model.chain import build_model
    from ..simulation.blocks import simulate_to_file
    from ..simulation.cost import check_cost, simulation_cost
    from ..simulation.run import read_result

    inputs = [args.config]
    check_output(args.out, inputs=inputs, what="--out")
    if args.plot is not None:
        check_output(args.plot, inputs=[*inputs, args.out], what="--plot", probe=True)
    cfg = conveyor_config(args)
    model = build_model(cfg, I0=args.I0)
    say_conveyor_warnings(cfg, model)
    cost = simulation_cost(model, duration=args.duration, plant=args.plant,
                           solver=args.solver, sample_rate=args.sample_rate, step=args.step)
    if not args.allow_long:
        check_cost(cost, limit_s=LONG_RUN_S)
    if cost.seconds > SAY_COST_ABOVE_S and not args.quiet:
        print(f"simulating: {cost.describe()}", file=sys.stderr)
    res = simulate_to_file(model, args.out, duration=args.duration, plant=args.plant,
                           solver=args.solver, sample_rate=args.sample_rate, step=args.step,
                           progress=not args.quiet, precision=args.precision, inputs=inputs,
                           compression=args.compression)
    print(f"wrote {res.path}: {res.samples} samples x {res.n_contact_points} contact points, "
          f"{args.plant}/{res.solver}, {res.wall_time:.2f} s wall "
          f"({res.wall_time / args.duration:.3g} s per simulated s, writing included); "
          f"tension {res.tension_min.min() / 1e3:.1f} to {res.tension_max.max() / 1e3:.1f} kN")
    if args.plot is not None:
        save_figure("simulation", args.plot, read_result(res.path), None)
    return 0


def _cmd_sensors(args: argparse.Namespace) -> int:
    import numpy as np

    from ..config import config_from_toml
    from ..io.layout import layout_from_config
    from ..io.sensor_table import SensorTableWriter
    from ..io.sensors import synthesize_blocks
    from ..simulation.run import open_result

    # checked, locked and moved aside before the run is read; renamed into place at the end
    with SensorTableWriter(args.out, inputs=[args.run],
                           metadata={"seed": args.seed, "run": str(args.run)}) as out, \
            open_result(args.run) as ds:
        if "config" not in ds.attrs:
            raise ChaintensionError(f"{args.run}: the result has no stored configuration")
        cfg = config_from_toml(ds.attrs["config"], source=f"{args.run} (config attribute)")
        layout = layout_from_config(cfg, q=args.q, points=args.points, rate=args.rate)
        for block in synthesize_blocks(ds, layout, rng=np.random.default_rng(args.seed),
                                       torque_noise=args.torque_noise, drop=args.drop):
            out.append(block)
    print(f"wrote {out.path}: {out.rows} samples at {layout.rate:g} Hz, tension sensors at "
          f"contact points {', '.join(str(p) for p in layout.points)}; noise seed "
          f"{args.seed} (--seed N for another draw)")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add this group's sub-commands to the ``chaintension`` parser."""
    p = sub.add_parser("simulate", help="simulate a conveyor and write netCDF (block by "
                                        "block: memory bounded for any duration)")
    add_source(p)
    p.add_argument("--duration", type=positive_float, required=True, help="seconds")
    p.add_argument("--out", required=True, help="output netCDF file")
    p.add_argument("--plant", choices=list(PLANTS), default="lumped")
    p.add_argument("--solver", choices=list(INTEGRATORS), default="rk4")
    p.add_argument("--sample-rate", type=positive_float, default=1000.0, help="Hz")
    p.add_argument("--step", type=positive_float, default=None, help="integrator step, s")
    p.add_argument("--I0", type=positive_int, default=1, help="lump I0 links per element")
    p.add_argument("--plot", default=None, help="also write a figure (PNG)")
    p.add_argument("--precision", choices=list(PRECISIONS), default="double",
                   help="storage of the time series (single: float32, half the file)")
    p.add_argument("--compression", choices=list(COMPRESSIONS), default=DEFAULT_COMPRESSION,
                   help="lossless storage filter (default zlib: every netCDF-4 reader; lz4: "
                        "as small, 4x faster to write, needs HDF5's Blosc filter to read)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--allow-long", action="store_true",
                   help=f"start even when the run is estimated to take over "
                        f"{LONG_RUN_S / 3600:g} h (the estimate is printed above "
                        f"{SAY_COST_ABOVE_S:g} s)")
    p.set_defaults(handler=_cmd_simulate)

    p = sub.add_parser("sensors", help="synthesise sensor data from a simulation")
    p.add_argument("run", help="simulation netCDF")
    p.add_argument("--out", required=True, help="sensor table (.csv or .parquet)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--q", type=positive_int, default=None,
                   help="that many tension sensors at equal intervals")
    g.add_argument("--points", type=int_list, default=None, help="contact points, e.g. 0,18")
    p.add_argument("--rate", type=positive_float, default=None, help="Hz (default: config)")
    p.add_argument("--seed", type=nonnegative_int, default=0,
                   help="noise seed (default 0: the same table on every run)")
    p.add_argument("--torque-noise", type=float, default=0.0,
                   help="1-sigma torque noise as a fraction of the reading")
    p.add_argument("--drop", type=float, default=0.0,
                   help="fraction of tension and speed samples dropped at random (missing)")
    p.set_defaults(handler=_cmd_sensors)
