"""Band rules of the calibrated estimator tried on cached runs (issue 12's coverage bar).

Reads what ``coverage_cache.py`` stored (the virtual runs' features and targets, the
records' features and targets over the steady window, the held-out-sensor check's ratio)
and, for each band rule of :data:`RULES`, prints per case: RMS and the worst point (% of
the mean tension), the 2-sigma coverage overall and its min-max over the contact points
(with the points), and whether every point is within 90-99 %. The map is the library's
(:func:`chaintension.observe.calibration.fit_map` on all runs), so the RMS is the same for
every rule; only the band moves. The chance swing of a point's coverage over the short
window is printed too (``--noise``): the spread over record seeds, and between the
window's two halves.

Run ``python benchmarks/coverage_bands.py --cases paper,coal-30%-off --rules fit+bias,...``
(seconds per case once cached).
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from chaintension.observe.calibration_band import (
    design_steps,
    fit_step_map,
    operating_point_band,
    operating_summary,
)
from chaintension.observe.calibration_fit import TWO_SIGMA as _TWO_SIGMA
from chaintension.observe.calibration_fit import fit_map, held_out_residuals


def _q(x, axis=0):
    return 0.5 * np.quantile(np.abs(x), _TWO_SIGMA, axis=axis)


class Calib:
    """A cached calibration's runs, the map on all of them and the pieces of its bands."""

    def __init__(self, path):
        z = np.load(path)
        k = len(z["names"])
        self.names = list(z["names"])
        self.feats = [z[f"phi{i}"] for i in range(k)]
        self.targets = [z[f"r{i}"] for i in range(k)]
        self.w, self.sigma_fit = fit_map(np.vstack(self.feats), np.vstack(self.targets))
        self.fit_res = [t - f @ self.w for f, t in zip(self.feats, self.targets, strict=True)]
        self.held = held_out_residuals(self.feats, self.targets)
        self.held_mean = np.array([h.mean(axis=0) for h in self.held])  # (k, n)
        self.bias = np.sqrt(np.mean(self.held_mean**2, axis=0))
        self.sigma_lib = z["sigma"]
        f = self.feats[0].shape[1]
        self.q = (f - 41) // 8
        self.summary = np.array([_summary(x[x.shape[0] // 2:], self.q) for x in self.feats])
        # each run's step along each varied quantity, in design units (+-1 at the design)
        dirs = ("coal", "pretension", "speed")
        u = np.zeros((k, 3))
        self.side = {}
        for i, nm in enumerate(self.names):
            if nm == "configured":
                continue
            d, fac = nm.split(" x")
            u[i, dirs.index(d)] = float(fac) - 1
            self.side[(dirs.index(d), float(fac) > 1)] = i
        self.spread = np.abs(u).max()
        u /= self.spread
        self.u = u
        self.b, *_ = np.linalg.lstsq(self.summary, u, rcond=None)

    def widening_band(self, phi, ramp=1.0, rate=1000.0):
        """The ``operating-point`` band with only its widening increments (a quantity whose
        run has the narrower band adds nothing): no cancellation between quantities."""
        self.library_band(phi, ramp, rate)
        run_sigma = np.array([_q(r) for r in self.fit_res])
        steps = design_steps(self.names, ("coal", "pretension", "speed"), self.spread)
        s0 = run_sigma[0]
        out = s0.copy()
        for j, u in enumerate(self.lib_step):
            side = np.flatnonzero(steps[:, j] > 0) if u > 0 else np.flatnonzero(steps[:, j] < 0)
            if side.size and u != 0:
                out += abs(u) * np.maximum(run_sigma[side[0]] - s0, 0)
        return out

    def library_band(self, phi, ramp=1.0, rate=1000.0):
        """The library's ``operating-point`` band (:mod:`.calibration_band`) of a record's
        steady features ``phi``: the runs' summaries over their samples after ``ramp``."""
        k0 = int(round(ramp * rate))
        summ = np.array([operating_summary(f[k0:], self.q) for f in self.feats])
        steps = design_steps(self.names, ("coal", "pretension", "speed"), self.spread)
        b = fit_step_map(summ, steps)
        run_sigma = np.array([_q(r) for r in self.fit_res])
        self.lib_step = operating_summary(phi, self.q) @ b
        return operating_point_band(run_sigma, steps, self.lib_step)

    def interpolated(self, phi, beyond=0.0):
        """The configured run's in-sample band moved, along each quantity, toward the
        in-sample band of the design run on the record's side by the record's step (linear,
        extrapolated past the design); past it, ``beyond`` times the held-out mean error of
        that run per design step is added in quadrature."""
        per = np.array([_q(r) for r in self.fit_res])
        conf = per[self.names.index("configured")]
        u = self.operating_point(phi)
        s = conf.copy()
        extra = np.zeros_like(s)
        for j in range(3):
            i = self.side.get((j, u[j] > 0))
            if i is not None:
                s += abs(u[j]) * (per[i] - conf)
                extra += (beyond * max(abs(u[j]) - 1, 0) * self.held_mean[i]) ** 2
        s = np.maximum(s, 0.5 * conf)
        return np.sqrt(s**2 + extra)

    def operating_point(self, phi):
        """A record's step along coal, pretension, speed in design units (3,)."""
        return _summary(phi, self.q) @ self.b

    def directional(self, phi, scale=1.0):
        """The fit's band with, for each quantity, the held-out mean error of the design
        run on the record's side times the record's step, in quadrature."""
        u = self.operating_point(phi)
        extra = np.zeros_like(self.sigma_fit)
        for j in range(3):
            i = self.side.get((j, u[j] > 0))
            if i is not None:
                extra += (scale * abs(u[j]) * self.held_mean[i]) ** 2
        return np.sqrt(self.sigma_fit**2 + extra)


def _summary(phi, q):
    """[1, mean deviation, mean speed, summed torque] of a stretch of features."""
    m = phi.mean(axis=0)
    return np.array([1.0, m[:q].mean(), m[8 * q:8 * q + 2].mean(), m[8 * q + 2:8 * q + 4].sum()])


def _neighbour_max(s, half):
    """Each point's largest sigma over the points within ``half`` of it along the loop."""
    n = s.size
    idx = (np.arange(n)[:, None] + np.arange(-half, half + 1)[None, :]) % n
    return s[idx].max(axis=1)


def _shifted(c: Calib, scale=1.0):
    """Half the 95.45 % quantile of each run's in-sample residual shifted by that run's
    held-out mean error (less its in-sample mean), pooled over runs."""
    out = [r + scale * (m - r.mean(axis=0)) for r, m in zip(c.fit_res, c.held_mean,
                                                             strict=True)]
    return _q(np.vstack(out))


def _rules():
    r = {
        "fit": lambda c: c.sigma_fit,
        "fit+bias": lambda c: np.hypot(c.sigma_fit, c.bias),
        "held-out": lambda c: _q(np.vstack(c.held)),
        "shifted": lambda c: _shifted(c),
        "shifted1.5": lambda c: _shifted(c, 1.5),
        "fit+|bias|": lambda c: c.sigma_fit + 0.5 * c.bias,
    }
    for f in (1.25, 1.5, 2.0):
        r[f"fit+{f}bias"] = lambda c, f=f: np.hypot(c.sigma_fit, f * c.bias)
    for h in (1, 2, 3):
        r[f"nmax{h}"] = lambda c, h=h: _neighbour_max(np.hypot(c.sigma_fit, c.bias),
                                                               h)
    return r


RULES = _rules()


def _sigma(rule, c, phi):
    """The 1 sigma of a rule for a record of steady features ``phi``, (n,) N."""
    if rule.startswith("dir"):
        return c.directional(phi, float(rule[3:] or 1))
    if rule == "widening":
        return c.widening_band(phi)
    if rule == "operating-point":
        return c.library_band(phi)
    if rule.startswith("interp"):
        return c.interpolated(phi, float(rule[6:] or 0))
    return RULES[rule](c)


def _coverage(err, sigma):
    inside = np.abs(err) <= 2 * sigma
    return inside.mean(), inside.mean(axis=0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", required=True)
    ap.add_argument("--rules", default=",".join(RULES))
    ap.add_argument("--truth-plant", default="multibody")
    ap.add_argument("--calibration-plant", default="multibody")
    ap.add_argument("--cache", default="out/covcache")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--spread", type=float, default=0.25,
                    help="the design's spread of the cached calibrations")
    ap.add_argument("--no-check", action="store_true", help="no held-out-sensor widening")
    ap.add_argument("--noise", action="store_true")
    args = ap.parse_args()
    cals = {}
    rules = args.rules.split(",")
    print("rule | case | RMS % | worst % | check ratio | cover overall (min pt - max pt) "
          "| within 90-99 %")
    for name in args.cases.split(","):
        tag = "" if args.spread == 0.25 else f"-s{args.spread:g}"
        z = np.load(os.path.join(args.cache, f"case-{name}-{args.truth_plant}-"
                                 f"{args.calibration_plant}{tag}.npz"))
        key = str(z["calibration"])
        if key not in cals:
            cals[key] = Calib(os.path.join(args.cache, f"cal-{key}.npz"))
        c = cals[key]
        pts = z["contact_point"]
        s = args.seed
        err = z[f"r{s}"] - z[f"phi{s}"] @ c.w
        mean_t = float(z["mean_tension"])
        rms = np.sqrt(np.mean(err**2)) / mean_t
        worst = np.sqrt(np.mean(err**2, axis=0))
        ratio = float(z[f"ratio{s}"])
        factor = 1.0 if args.no_check else max(1.0, ratio)
        for rule in rules:
            sig = factor * _sigma(rule, c, z[f"phi{s}"])
            if rule == rules[0]:
                print(f"#   operating point (coal, pretension, speed) in design units: "
                      f"{np.round(c.operating_point(z[f'phi{s}']), 2)}; runs' fitted: "
                      f"{np.round(np.abs(c.summary @ c.b - c.u).max(), 3)} off")
            cov, cp = _coverage(err, sig)
            ok = "yes" if cp.min() >= 0.90 and cp.max() <= 0.99 else "NO"
            print(f"{rule} | {name} | {100 * rms:.2f} | {100 * worst.max() / mean_t:.2f} "
                  f"(pt {pts[worst.argmax()]}) | {ratio:.2f} | {cov:.3f} ({cp.min():.3f} pt "
                  f"{pts[cp.argmin()]} - {cp.max():.3f} pt {pts[cp.argmax()]}) | {ok}",
                  flush=True)
            if args.noise:
                seeds = [int(v) for v in z["seeds"]]
                per = []
                for t in seeds:
                    e = z[f"r{t}"] - z[f"phi{t}"] @ c.w
                    f = 1.0 if args.no_check else max(1.0, float(z[f"ratio{t}"]))
                    per.append(_coverage(e, f * _sigma(rule, c, z[f"phi{t}"]))[1])
                per = np.array(per)
                m = err.shape[0] // 2
                h1 = _coverage(err[:m], sig)[1]
                h2 = _coverage(err[m:], sig)[1]
                # the halves' difference over 2: a full window's chance swing if the halves
                # were independent draws of the same error process
                print(f"#   noise: seeds {seeds}: per-point sd {per.std(axis=0).mean():.4f} "
                      f"(max {per.std(axis=0).max():.4f}), min over points "
                      f"{', '.join(f'{v:.3f}' for v in per.min(axis=1))}; halves: per-point "
                      f"sd of the full window's coverage ~ {np.std(h1 - h2) / 2:.4f}, "
                      f"halves' min {h1.min():.3f} / {h2.min():.3f}, max {h1.max():.3f} / "
                      f"{h2.max():.3f}", flush=True)


if __name__ == "__main__":
    main()
