"""A seeded fuzz campaign over the command line: configurations, sensor files, output paths.

Run on demand: ``python benchmarks/fuzz_campaign.py [--configs N] [--data N] [--seed S]
[--timeout S] [--list]`` (defaults 150 configurations, 60 sensor files, seed 0, 60 s per
case; about 10 minutes on 2 shared cores). Prints the counts of issue 16's categories and,
with ``--list``, every case that is not clean.

Each case runs ``chaintension.cli.main`` in a forked child (the parent has imported and
warmed up the package, so a case costs its own work only) with stdout and stderr captured,
under a wall-clock timeout; the parent classifies what came back:

- **configurations** (one key of the paper preset mutated, or the file broken): ``config
  check`` and, when it accepts, ``simulate`` for 0.05 s. *clean*: refused in one line with
  exit 2 (a mutation meant to be wrong), *refused-reasonable*: refused although the
  mutation was a mild rescaling, *accepted-reasonable*, *accepted-absurd* (accepted with no
  warning although the mutation was absurd), *accepted-warned* (absurd, accepted with a
  warning, the override the issue allows), *traceback*, *hang*;
- **sensor files** (a 1.2 s paper-preset record, one fault injected): ``estimate`` (``--I0
  4``) judged against the simulated truth. *clean*: refused in one line, or run with a
  warning that names the problem; *accepted*: run silently with an RMS error within 3x of
  the clean file's (a harmless change: a separator, fewer rows); *silent-wrong*: run
  silently with a larger or non-finite error; *traceback*, *hang*;
- **I/O faults** (a read-only folder, a folder as the output, an empty path, a path under a
  file, the input as the output, a missing folder): *clean*: one line, exit 2, nothing
  left behind; else *traceback* or *left-behind*.

Absurd mutations are the extremes (``1e308``, ``1e-308``, ``5e-324``, x1e6, x1e-6 of a
positive value, zero where zero is not physical, a negative, NaN, infinity, the wrong type,
a 2,000-deep profile); reasonable ones rescale a value by 0.7-1.4, or make a key whose zero
is physical (no coal, no damping, no deadband) tiny.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
import traceback
from collections import Counter
from pathlib import Path

import numpy as np
import tomli_w
import xarray as xr

from chaintension.cli import main as cli_main
from chaintension.config import SCHEMA, config_to_dict, load_preset

# ------------------------------------------------------------------ running one case


def run_case(argv: list[str], timeout: float) -> dict:
    """``cli.main(argv)`` in a forked child: ``{"rc", "out", "err", "wall"}``; ``rc`` is
    ``"hang"`` past ``timeout`` and ``"traceback"`` on an exception out of ``main``."""
    with tempfile.TemporaryDirectory() as tmp:
        out_f, err_f = Path(tmp) / "out", Path(tmp) / "err"
        t0 = time.perf_counter()
        pid = os.fork()
        if pid == 0:  # the child: never returns
            code = 3
            try:
                fo = os.open(out_f, os.O_WRONLY | os.O_CREAT)
                fe = os.open(err_f, os.O_WRONLY | os.O_CREAT)
                os.dup2(fo, 1)
                os.dup2(fe, 2)
                sys.stdout = os.fdopen(1, "w", buffering=1)
                sys.stderr = os.fdopen(2, "w", buffering=1)
                code = int(cli_main(argv))
            except BaseException:  # noqa: B036 - a traceback is what we count
                traceback.print_exc()
                code = 99
            finally:
                sys.stdout.flush()
                sys.stderr.flush()
                os._exit(code)
        rc: int | str = "hang"
        while time.perf_counter() - t0 < timeout:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                rc = os.waitstatus_to_exitcode(status)
                break
            time.sleep(0.02)
        else:
            os.kill(pid, 9)
            os.waitpid(pid, 0)
        err = err_f.read_text(errors="replace") if err_f.exists() else ""
        if rc == 99 or "Traceback (most recent call last)" in err:
            rc = "traceback"
        return {"rc": rc, "out": out_f.read_text(errors="replace") if out_f.exists() else "",
                "err": err, "wall": time.perf_counter() - t0}


def _one_line_refusal(res: dict) -> bool:
    lines = [ln for ln in res["err"].splitlines() if ln.strip()]
    return res["rc"] == 2 and len(lines) == 1 and lines[0].startswith("chaintension: error:")


# ------------------------------------------------------------------ configurations
def _numeric_keys(base: dict) -> list[tuple[str, str]]:
    keys = []
    for section, spec in SCHEMA.items():
        if section not in base or not isinstance(base[section], dict):
            continue
        for key in spec:
            if key in base[section] and isinstance(base[section][key], (int, float)) \
                    and not isinstance(base[section][key], bool):
                keys.append((section, key))
    return keys


def config_cases(n: int, rng: np.random.Generator) -> list[dict]:
    """``n`` mutated configurations: ``{"label", "kind", "text"}``."""
    base = config_to_dict(load_preset("paper"))
    keys = _numeric_keys(base)
    absurd = [("x1e6", lambda v: v * 1e6), ("x1e-6", lambda v: v * 1e-6),
              ("1e308", lambda v: 1e308), ("1e-308", lambda v: 1e-308),
              ("5e-324", lambda v: 5e-324), ("negative", lambda v: -abs(v) - 1),
              ("zero", lambda v: 0), ("nan", lambda v: math.nan), ("inf", lambda v: math.inf),
              ("text", lambda v: "fast"), ("bool", lambda v: True), ("list", lambda v: [v, v])]
    out = []
    specials = ["deep-profile", "empty", "garbage", "unknown-key", "missing-section",
                "duplicate-key", "unit-slip-mm"]
    for i in range(n):
        d = json.loads(json.dumps(base))
        if i < len(specials):
            kind = specials[i]
            text = None
            if kind == "deep-profile":
                text = tomli_w.dumps(d).replace("profile = []", "profile = " + "[" * 2000
                                                + "]" * 2000)
            elif kind == "empty":
                text = ""
            elif kind == "garbage":
                text = bytes(rng.integers(0, 256, 400, dtype=np.uint8)).decode("latin-1")
            elif kind == "unknown-key":
                d["chain"]["pitchh"] = 0.152
            elif kind == "missing-section":
                del d["drive"]
            elif kind == "duplicate-key":
                text = tomli_w.dumps(d).replace("pitch = 0.152", "pitch = 0.152\npitch = 0.2")
            elif kind == "unit-slip-mm":
                d["conveyor"]["centre_distance"] *= 1000
            out.append({"label": kind, "kind": "absurd",
                        "text": tomli_w.dumps(d) if text is None else text})
            continue
        section, key = keys[int(rng.integers(len(keys)))]
        v = d[section][key]
        if rng.random() < 0.3:
            new = v * float(rng.uniform(0.7, 1.4))
            new = int(round(new)) if isinstance(v, int) else new
            if isinstance(v, int) and new == v:
                new = v + 1
            label, kind = f"{section}.{key} {v!r} -> {new!r}", "reasonable"
        else:
            name, f = absurd[int(rng.integers(len(absurd)))]
            if name == "zero" and SCHEMA[section][key].constraint.__dict__.get("ge") == 0:
                name, f = "x1e6", absurd[0][1]  # zero is physical there (no coal, no damping)
            zero_ok = SCHEMA[section][key].constraint.__dict__.get("ge") == 0
            new = f(v)
            # where zero is physical, a tiny value is as good as zero: not absurd
            tiny = name in ("x1e-6", "1e-308", "5e-324") and zero_ok
            label, kind = f"{section}.{key} {name}", "reasonable" if tiny else "absurd"
        d[section][key] = new
        try:
            text = tomli_w.dumps(d)
        except (TypeError, ValueError):
            text = tomli_w.dumps(base).replace(f"{key} = {v!r}", f"{key} = {new!r}")
        out.append({"label": label, "kind": kind, "text": text})
    return out


def run_configs(cases: list[dict], tmp: Path, timeout: float) -> list[tuple[str, str]]:
    results = []
    for j, case in enumerate(cases):
        path = tmp / f"c{j}.toml"
        path.write_text(case["text"], encoding="latin-1", errors="replace")
        res = run_case(["config", "check", str(path)], timeout)
        if res["rc"] == 0:
            res2 = run_case(["simulate", str(path), "--duration", "0.05",
                             "--quiet", "--out", str(tmp / f"c{j}.nc")], timeout)
            warned = "warning" in (res["err"] + res2["err"])
            res = {**res2, "err": res["err"] + res2["err"], "warned": warned}
        rc = res["rc"]
        if rc in ("hang", "traceback"):
            cat = rc
        elif rc == 0:
            if case["kind"] == "reasonable":
                cat = "accepted-reasonable"
            else:
                cat = "accepted-warned" if res.get("warned") else "accepted-absurd"
        elif _one_line_refusal(res):
            cat = "clean" if case["kind"] == "absurd" else "refused-reasonable"
        else:
            cat = "unclear-refusal"
        results.append((cat, f"{case['label']}: rc {rc}; {res['err'].strip()[-300:]}"))
    return results


# ------------------------------------------------------------------ sensor files
def _rms(est_path: Path, truth: xr.Dataset) -> float:
    with xr.open_dataset(est_path) as est:
        e = est["tension"].load()
    t = truth["tension"].sel(contact_point=e["contact_point"].values).interp(time=e["time"])
    d = (e.values - t.values)[(e["time"].values >= 0.5)]
    return float(np.sqrt(np.mean(d**2))) if np.isfinite(d).all() else math.inf


def data_cases(frame, rng: np.random.Generator, n: int) -> list[dict]:
    """``n`` faulty sensor files (``{"label", "write"}``), each from one injected fault."""
    tcols = [c for c in frame.columns if c.startswith("tension_")]

    def col():
        return tcols[int(rng.integers(len(tcols)))]

    def csv(f, **kw):
        return lambda p: f.to_csv(p, index=False, **kw)

    def faults():
        f = frame.copy()
        c = col()
        row = int(rng.integers(len(f)))
        yield "clean copy", csv(f)
        yield f"{c} in kN", csv(f.assign(**{c: f[c] / 1000}))
        yield f"{c} x1000", csv(f.assign(**{c: f[c] * 1000}))
        yield f"{c} negative", csv(f.assign(**{c: -f[c]}))
        g = f.copy()
        g.loc[row, c] = 1e300
        yield f"{c} one cell 1e300", csv(g)
        g = f.copy().astype(object)
        g.loc[row, c] = "abc"
        yield f"{c} one cell text", csv(g)
        yield "torque_head 1e12", csv(f.assign(torque_head=1e12))
        yield "torque x1000", csv(f.assign(torque_head=f["torque_head"] * 1000,
                                           torque_tail=f["torque_tail"] * 1000))
        yield "torque sign flipped", csv(f.assign(torque_head=-f["torque_head"],
                                                  torque_tail=-f["torque_tail"]))
        yield "speed in rpm", csv(f.assign(speed_head=f["speed_head"] * 60 / (2 * np.pi),
                                           speed_tail=f["speed_tail"] * 60 / (2 * np.pi)))
        yield "another conveyor (x5 tensions)", csv(f.assign(**{k: f[k] * 5 for k in tcols}))
        yield "time in ms", csv(f.assign(time=f["time"] * 1000))
        yield "time as sample index", csv(f.assign(time=np.arange(len(f))))
        yield "500 Hz (every 2nd row)", csv(f.iloc[::2])
        yield "rows shuffled", csv(f.sample(frac=1.0, random_state=int(rng.integers(1000))))
        yield "duplicated time rows", csv(f.iloc[np.r_[0:600, 599:len(f)]])
        yield "5 rows", csv(f.iloc[:5])
        yield "header only", csv(f.iloc[:0])
        yield "semicolon separator", csv(f, sep=";")
        yield "decimal comma", csv(f, sep=";", decimal=",")
        yield "torque_tail missing", csv(f.drop(columns=["torque_tail"]))
        yield f"{c} renamed (typo)", csv(f.rename(columns={c: c.replace("tension", "tenson")}))
        yield f"{c} all NaN", csv(f.assign(**{c: np.nan}))
        yield f"{c} stuck at one value", csv(f.assign(**{c: f[c].iloc[0]}))

        def truncated(p):
            f.to_csv(p, index=False)
            raw = Path(p).read_bytes()
            Path(p).write_bytes(raw[:-7])

        yield "cut-off last line", truncated

        def ragged(p):
            f.to_csv(p, index=False)
            lines = Path(p).read_text().splitlines()
            lines[300] = ",".join(lines[300].split(",")[:4])
            Path(p).write_text("\n".join(lines) + "\n")

        yield "ragged short row", ragged
        yield "empty file", lambda p: Path(p).write_text("")
        yield "binary garbage", lambda p: Path(p).write_bytes(
            bytes(rng.integers(0, 256, 2000, dtype=np.uint8)))
        yield "parquet bool torque", lambda p: f.assign(
            torque_head=f["torque_head"] > 0).to_parquet(Path(p).with_suffix(".parquet"))

    made = list(faults())
    return [{"label": lab, "write": w} for lab, w in made[:n]]


def run_data(cases: list[dict], tmp: Path, truth: xr.Dataset, timeout: float):
    results, clean_rms = [], None
    for j, case in enumerate(cases):
        path = tmp / f"d{j}.csv"
        case["write"](path)
        if not path.exists():
            path = path.with_suffix(".parquet")
        out = tmp / f"d{j}.nc"
        res = run_case(["estimate", "--preset", "paper", "--I0", "4", "--data", str(path),
                        "--out", str(out), "--quiet"], timeout)
        rc = res["rc"]
        warned = "warning" in res["err"] or "flagged sensor faults" in res["err"]
        err = math.nan
        if rc in ("hang", "traceback"):
            cat = rc
        elif rc == 0:
            err = _rms(out, truth)
            if case["label"] == "clean copy":
                clean_rms = err
            if warned:
                cat = "clean"
            elif clean_rms is not None and err <= 3 * clean_rms:
                cat = "accepted"
            else:
                cat = "silent-wrong"
        elif _one_line_refusal(res):
            cat = "clean"
        else:
            cat = "unclear-refusal"
        results.append((cat, f"{case['label']}: rc {rc}, rms {err:.4g} N; "
                             f"{res['err'].strip()[-240:]}"))
    return results, clean_rms


# ------------------------------------------------------------------ output paths
def _mount(target: Path, options: str) -> bool:
    """A tmpfs at ``target`` (root only): read-only folders and full disks for real (root
    ignores a folder's permission bits)."""
    target.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        return False
    return subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(target)],
                          capture_output=True).returncode == 0


def run_io(tmp: Path, data: Path, timeout: float):
    """Each output fault for ``simulate`` and ``estimate``."""
    ro, full = tmp / "readonly", tmp / "full"
    mounted = [m for m, opt in ((ro, "ro,size=64k"), (full, "size=64k")) if _mount(m, opt)]
    afile = tmp / "afile"
    afile.write_text("x")
    conf = tmp / "paper.toml"
    conf.write_text(tomli_w.dumps(config_to_dict(load_preset("paper"))))
    cases = [("empty path", "", ""), ("a folder as the output", str(tmp), str(tmp)),
             ("a path under a file", str(afile / "e.nc"), str(afile / "e.nc")),
             ("the input as the output", str(conf), str(data)),
             ("a missing folder", str(tmp / "no" / "such" / "e.nc"),
              str(tmp / "no" / "such" / "e.nc"))]
    if ro in mounted:
        cases.append(("read-only folder", str(ro / "e.nc"), str(ro / "e.nc")))
    if full in mounted:
        cases.append(("full disk", str(full / "e.nc"), str(full / "e.nc")))
    results = []
    try:
        for label, sim_out, est_out in cases:
            for cmd in (["simulate", str(conf), "--duration", "0.3", "--quiet", "--out",
                         sim_out],
                        ["estimate", str(conf), "--I0", "4", "--data", str(data),
                         "--out", est_out, "--quiet"]):
                before = set(tmp.rglob("*"))
                r = run_case(cmd, timeout)
                left = sorted(str(p.relative_to(tmp)) for p in set(tmp.rglob("*")) - before)
                if r["rc"] in ("hang", "traceback"):
                    cat = r["rc"]
                elif label == "a missing folder" and r["rc"] == 0:
                    cat = "clean"  # made, as asked
                    shutil.rmtree(tmp / "no")
                elif _one_line_refusal(r) and not left:
                    cat = "clean"
                else:
                    cat = "left-behind" if left else "unclear-refusal"
                results.append((cat, f"{label} ({cmd[0]}): rc {r['rc']}; left {left}; "
                                     f"{r['err'].strip()[-200:]}"))
    finally:
        for m in mounted:
            subprocess.run(["umount", "-l", str(m)], capture_output=True)
    skipped = [x for x in ("read-only folder", "full disk")
               if x not in [c[0] for c in cases]]
    if skipped:
        print(f"skipped (no tmpfs mount: not root): {', '.join(skipped)}")
    return results


# ------------------------------------------------------------------ the campaign
def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", type=int, default=150)
    ap.add_argument("--data", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout", type=float, default=60.0)
    ap.add_argument("--list", action="store_true", help="print every case that is not clean")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    print(f"load average {os.getloadavg()[0]:.2f}; seed {args.seed}")
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        t0 = time.perf_counter()
        # the record every data case starts from, and a warm-up of the numba kernels
        assert cli_main(["simulate", "--preset", "paper", "--duration", "1.2", "--quiet",
                         "--out", str(tmp / "run.nc")]) == 0
        assert cli_main(["sensors", str(tmp / "run.nc"), "--out", str(tmp / "s.csv")]) == 0
        import pandas as pd

        frame = pd.read_csv(tmp / "s.csv")
        truth = xr.load_dataset(tmp / "run.nc")
        groups = {}
        groups["configurations"] = run_configs(config_cases(args.configs, rng), tmp,
                                               args.timeout)
        data_res, clean_rms = run_data(data_cases(frame, rng, args.data), tmp, truth,
                                       args.timeout)
        groups["sensor files"] = data_res
        groups["I/O faults"] = run_io(tmp, tmp / "s.csv", args.timeout)
        wall = time.perf_counter() - t0
    for name, res in groups.items():
        counts = Counter(c for c, _ in res)
        print(f"{name} ({len(res)}): " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
        if args.list:
            for c, line in res:
                if c not in ("clean", "accepted-reasonable", "accepted"):
                    print(f"  [{c}] {line}")
    print(f"clean sensor file's RMS error {clean_rms:.4g} N; campaign {wall:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
