"""Where the ``multibody`` plant's trough friction exceeds ``W v``: the decks' work split
between the decks' ends near the wheels (within ``--end`` pitches of a wheel centre) and
the rest of the strands, on the ``paper`` preset (the run of ``tests/unit/
test_multibody.py``: 1.5 s, ramp 0.3 s, window 0.8-1.5 s).

The deck law is the kernel's (``_multibody_kernel._rhs``), evaluated here on the sampled
states: normal force ``w (k_t pen - c_t y')`` at each horizontal link's end wires, friction
at the contact point, power ``-(F_n y' + F_f v_p)``.

Run::

    python benchmarks/multibody_trough_zones.py [--end 1.5] [--every 5]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys

import numpy as np

from chaintension import build_model, load_preset
from chaintension.simulation import simulate
from chaintension.simulation.plants import _multibody_kernel as kern
from chaintension.simulation.plants import make_plant
from chaintension.simulation.plants._prototype_kernel import _ramp, _table


def deck_zones(plant, states: np.ndarray, end: float) -> dict:
    """Mean deck power (W) and normal force (N) over ``states``, by zone."""
    par, nl, p, L = plant._par, plant.n_links, plant.pitch, plant.length
    xa, xb, rw = par[kern._XA], par[kern._XB], par[kern._RAMPW]
    ah, re = par[kern._AH], par[kern._RE]
    out = {z: {"power": 0.0, "normal": 0.0} for z in ("ends", "strands")}
    for z in states:
        for i in range(0, nl, 2):
            x, y, th = z[i], z[nl + i], z[2 * nl + i]
            vx, vy, wl = z[3 * nl + i], z[4 * nl + i], z[5 * nl + i]
            md = plant.link_dry_mass[i]
            wc = _ramp(x, xa, xb, rw)[0]
            mc = wc * _table(x, plant._cx, plant._cm)[0] if (y > 0 and wc > 0) else 0.0
            mu = ((par[kern._MUC] * (md + par[kern._MV]) + par[kern._MUCOAL] * mc)
                  / (md + par[kern._MV] + mc))
            for side in (-1.0, 1.0):
                rx, ry = side * ah * math.cos(th), side * ah * math.sin(th)
                qx, qy = x + rx, y + ry
                vqx, vqy = vx - wl * ry, vy + wl * rx
                wq = _ramp(qx, xa, xb, rw)[0]
                pen = (par[kern._YU] if qy > 0 else par[kern._YL]) - qy
                if wq <= 0 or not 0 < pen < par[kern._BAND]:
                    continue
                fn = wq * (par[kern._KT] * pen - par[kern._CT] * vqy)
                if fn <= 0:
                    continue
                vp = vqx + wl * re
                ff = -mu * fn * math.tanh(vp / par[kern._VE])
                zone = "ends" if (qx < end * p or qx > L - end * p) else "strands"
                out[zone]["power"] -= (fn * vqy + ff * vp) / len(states)
                out[zone]["normal"] += fn / len(states)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--end", type=float, default=1.5, help="pitches from a wheel centre")
    ap.add_argument("--every", type=int, default=5, help="every n-th sample of the window")
    args = ap.parse_args(argv)
    cfg = load_preset("paper")
    cfg = cfg.replace(drive=dataclasses.replace(cfg.drive, ramp_time=0.3))
    model = build_model(cfg)
    res = simulate(model, duration=1.5, plant="multibody")
    plant = make_plant("multibody", model)
    plant.initial_state()
    w = (res.time >= 0.8) & (res.time <= 1.5)
    zones = deck_zones(plant, res.states[w][::args.every], args.end)
    wv = float(model.table.resistance.sum()) * float(res.outputs.speed[w].mean()) * \
        model.table.head_radius
    total = sum(v["power"] for v in zones.values())
    span = 2 * (plant._par[kern._XB] - plant._par[kern._XA])
    ends = 4 * (args.end * plant.pitch - plant._par[kern._XA])
    print(f"{plant.n_links} links; W v = {wv:.0f} W; the decks' work {total:.0f} W "
          f"({(total / wv - 1) * 100:+.1f} %); chain dry weight "
          f"{plant.link_dry_mass.sum() * 9.81:.0f} N\n")
    print("| zone | share of the deck length | power (W) | share of W v | mean normal force (N) |")
    print("|---|---|---|---|---|")
    for name, frac in (("ends", ends / span), ("strands", 1 - ends / span)):
        z = zones[name]
        print(f"| {name} | {frac * 100:.1f} % | {z['power']:.0f} | "
              f"{z['power'] / wv * 100:.1f} % | {z['normal']:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
