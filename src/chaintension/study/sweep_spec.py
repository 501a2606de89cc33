"""The sweep file: a grid or a list of cells over configuration keys and run options.

A sweep file is TOML::

    [sweep]
    preset = "paper"            # or config = "face.toml" (relative to this file)
    duration = 3.0              # s of truth per cell
    window = [1.5, 3.0]         # s, where the errors are measured
    seed = 0                    # sensor-noise seed (each cell draws its own stream)

    [fixed]                     # optional: the same for every cell
    "estimate.I0" = 2

    [grid]                      # every combination; one dimension per key, in file order
    "conveyor.pretension" = [40e3, 50e3, 60e3]
    "estimate.observer" = ["kalman", "luenberger"]

    # or, instead of [grid], a list of cells (one dimension "cell"):
    # [[cells]]
    # "conveyor.pretension" = 40e3
    # "truth.plant" = "prototype"

A key is ``section.key`` of the conveyor file (:data:`chaintension.config.SCHEMA`;
``sprocket.pockets`` sets both sprockets, ``sprocket.head.pockets`` one) or a run option
of :data:`OPTIONS` (``truth.*``, ``estimate.*``, and the record's scenario ``data.drop``,
the fraction of tension and speed samples lost at random, and ``data.torque_noise``, the
torque readings' relative noise). Every value is validated here, each
cell's whole configuration included, before anything runs: a bad file is one
:class:`SweepError` line.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import itertools
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..config import (
    PRESETS,
    SCHEMA,
    _Bool,
    _Int,
    _OneOf,
    _Real,
    config_from_dict,
    config_to_dict,
    load_config,
    load_preset,
)
from ..errors import ChaintensionError, ConfigError
from ..observe.design import OBSERVERS
from ..simulation.integrate import INTEGRATORS
from ..simulation.plants import PLANTS

__all__ = ["OPTIONS", "SweepError", "CellSpec", "SweepSpec", "load_sweep", "sweep_from_toml"]


class SweepError(ChaintensionError, ValueError):
    """A sweep file or a sweep run is not as expected."""


@dataclass(frozen=True)
class _Optional:
    """``constraint`` or the string ``"auto"``/``"none"`` meaning the library's default."""

    constraint: Any
    words: tuple[str, ...] = ("auto",)

    def check(self, where: str, value: Any) -> Any:
        if isinstance(value, str) and value in self.words:
            return value
        return self.constraint.check(where, value)


#: Run options a sweep may set or sweep, with their constraints and defaults.
OPTIONS: dict[str, tuple[Any, Any]] = {
    "truth.plant": (_OneOf(tuple(PLANTS)), "lumped"),
    "truth.solver": (_Optional(_OneOf(tuple(INTEGRATORS))), "auto"),
    "estimate.observer": (_OneOf(tuple(OBSERVERS)), "kalman"),
    "estimate.I0": (_Int(ge=1), 1),
    "estimate.modes": (_Optional(_Int(ge=1), ("auto", "none")), "auto"),
    "estimate.force_noise": (_Real(gt=0), 20.0),
    "estimate.tune_noise": (_Bool(), False),
    "data.drop": (_Real(ge=0, lt=1), 0.0),
    "data.torque_noise": (_Real(ge=0), 0.0),
}

_SWEEP_KEYS = {"preset", "config", "duration", "window", "seed"}


@dataclass(frozen=True)
class CellSpec:
    """Everything one cell needs (picklable; sent to a Dask worker).

    Attributes
    ----------
    cell_id : str
        Hash of the whole cell (configuration, options, run settings): the name of its
        stored result, so a rerun finds it even if the sweep file was reordered.
    index : tuple of int
        Position in the sweep's dimensions (grid) or ``(k,)`` (list).
    config : dict
        The cell's full conveyor configuration (:func:`chaintension.config.config_to_dict`).
    options : dict
        Every key of :data:`OPTIONS`.
    values : dict
        The swept keys and this cell's values.
    duration : float, s
    window : (float, float), s
    seed : int
    """

    cell_id: str
    index: tuple[int, ...]
    config: dict
    options: dict
    values: dict
    duration: float
    window: tuple[float, float]
    seed: int


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep.

    Attributes
    ----------
    mode : str
        ``"grid"`` or ``"list"``.
    keys : tuple of str
        Swept keys (grid: one dimension each, in file order; list: coordinates on ``cell``).
    values : tuple of tuple
        Grid: each key's values. List: each key's value per cell.
    cells : tuple of CellSpec
    """

    mode: str
    keys: tuple[str, ...]
    values: tuple[tuple[Any, ...], ...]
    cells: tuple[CellSpec, ...]

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(v) for v in self.values) if self.mode == "grid" else (len(self.cells),)


def _known_keys() -> list[str]:
    keys = [f"{s}.{k}" for s, ks in SCHEMA.items() for k in ks]
    keys += [f"sprocket.{end}.{k}" for end in ("head", "tail") for k in SCHEMA["sprocket"]]
    return keys + list(OPTIONS)


def _check_key(where: str, key: Any) -> str:
    known = _known_keys()
    if key not in known:
        close = difflib.get_close_matches(str(key), known, n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise SweepError(f"{where}: unknown key {key!r}{hint}; expected a conveyor key "
                         "(section.key) or one of: " + ", ".join(OPTIONS))
    return key


def _apply(doc: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    if parts[0] == "sprocket" and len(parts) == 2:
        for end in ("head", "tail"):
            doc["sprocket"][end][parts[1]] = value
        return
    node = doc
    for p in parts[:-1]:
        node = node[p]
    node[parts[-1]] = value


def _cell_id(config: dict, options: dict, duration: float, window, seed: int) -> str:
    blob = json.dumps({"config": config, "options": options, "duration": duration,
                       "window": list(window), "seed": seed}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _base_config(sweep: dict, root: Path, where: str) -> dict:
    if ("preset" in sweep) == ("config" in sweep):
        raise SweepError(f"{where}: [sweep] needs one of preset = ... ({', '.join(PRESETS)}) "
                         "or config = \"FILE.toml\"")
    if "preset" in sweep:
        cfg = load_preset(str(sweep["preset"]))
    else:
        path = Path(str(sweep["config"]))
        cfg = load_config(path if path.is_absolute() else root / path)
    return config_to_dict(cfg)


def sweep_from_toml(text: str, *, source: str = "<string>",
                    root: str | Path = ".") -> SweepSpec:
    """Parse and validate a sweep file's text (``root``: where ``config`` paths start).

    Raises
    ------
    SweepError
        On malformed TOML, an unknown section or key, a bad value, or a cell whose
        configuration is invalid (the message names the cell).
    """
    where = source
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{where}: malformed TOML: {exc}") from None
    extra = set(doc) - {"sweep", "fixed", "grid", "cells"}
    if extra:
        raise SweepError(f"{where}: unknown section [{sorted(extra)[0]}]; expected [sweep], "
                         "[fixed], [grid] or [[cells]]")
    sweep = doc.get("sweep")
    if not isinstance(sweep, dict):
        raise SweepError(f"{where}: expected a [sweep] section (preset or config, duration)")
    bad = set(sweep) - _SWEEP_KEYS
    if bad:
        raise SweepError(f"{where}: unknown key sweep.{sorted(bad)[0]}; expected one of: "
                         f"{', '.join(sorted(_SWEEP_KEYS))}")
    try:
        base = _base_config(sweep, Path(root), where)
        duration = _Real(gt=0).check("sweep.duration", sweep.get("duration", 3.0))
        seed = _Int(ge=0).check("sweep.seed", sweep.get("seed", 0))
    except ConfigError as exc:
        raise SweepError(f"{where}: {exc}") from None
    win = sweep.get("window", [duration / 2, duration])
    if not (isinstance(win, list) and len(win) == 2
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in win)
            and 0 <= win[0] < win[1] <= duration):
        raise SweepError(f"{where}: sweep.window = {win!r}: expected [start, end] s with "
                         f"0 <= start < end <= duration ({duration:g})")
    window = (float(win[0]), float(win[1]))

    if ("grid" in doc) == ("cells" in doc):
        raise SweepError(f"{where}: expected a [grid] or a [[cells]] list (one of them)")
    fixed = doc.get("fixed", {})
    if not isinstance(fixed, dict):
        raise SweepError(f"{where}: [fixed] must be a table of key = value")
    for k in fixed:
        _check_key(f"{where}: [fixed]", k)
    if "grid" in doc:
        grid = doc["grid"]
        if not isinstance(grid, dict) or not grid:
            raise SweepError(f"{where}: [grid] must list at least one key = [values]")
        keys = tuple(_check_key(f"{where}: [grid]", k) for k in grid)
        values = []
        for k in keys:
            v = grid[k]
            if not isinstance(v, list) or not v:
                raise SweepError(f"{where}: grid {k!r} = {v!r}: expected a non-empty list of "
                                 "values")
            if len({json.dumps(x, sort_keys=True) for x in v}) != len(v):
                raise SweepError(f"{where}: grid {k!r} = {v!r}: values must not repeat")
            values.append(tuple(v))
        combos = [(idx, dict(zip(keys, (values[d][i] for d, i in enumerate(idx)))))
                  for idx in itertools.product(*(range(len(v)) for v in values))]
        mode = "grid"
    else:
        cells = doc["cells"]
        if not isinstance(cells, list) or not cells or not all(isinstance(c, dict)
                                                               for c in cells):
            raise SweepError(f"{where}: [[cells]] must be a list of tables")
        keys = tuple(dict.fromkeys(k for c in cells for k in c))
        for k in keys:
            _check_key(f"{where}: [[cells]]", k)
        missing = [(i, k) for i, c in enumerate(cells) for k in keys if k not in c]
        if missing:
            i, k = missing[0]
            raise SweepError(f"{where}: cell {i} does not set {k!r}: every cell sets the same "
                             "keys")
        values = [tuple(c[k] for c in cells) for k in keys]
        combos = [((i,), dict(c)) for i, c in enumerate(cells)]
        mode = "list"

    specs = []
    seen: dict[str, int] = {}
    for idx, vals in combos:
        merged = {**fixed, **vals}
        cfg = copy.deepcopy(base)
        options = {k: d for k, (_, d) in OPTIONS.items()}
        label = ", ".join(f"{k} = {v!r}" for k, v in vals.items())
        try:
            for k, v in merged.items():
                if k in OPTIONS:
                    options[k] = OPTIONS[k][0].check(k, v)
                else:
                    _apply(cfg, k, v)
            cfg = config_to_dict(config_from_dict(cfg))
        except ConfigError as exc:
            raise SweepError(f"{where}: cell ({label}): {exc}") from None
        cid = _cell_id(cfg, options, duration, window, seed)
        if cid in seen:
            raise SweepError(f"{where}: cell ({label}) repeats cell {seen[cid]}")
        seen[cid] = len(specs)
        specs.append(CellSpec(cell_id=cid, index=tuple(idx), config=cfg, options=options,
                              values=vals, duration=duration, window=window, seed=seed))
    return SweepSpec(mode=mode, keys=keys, values=tuple(values), cells=tuple(specs))


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file (``config`` paths relative to its folder).

    Raises
    ------
    SweepError
        If the file is missing or unreadable, or invalid (see :func:`sweep_from_toml`).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SweepError(f"sweep file not found: {str(p)!r}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepError(f"cannot read sweep file {str(p)!r}: {exc}") from None
    return sweep_from_toml(text, source=str(p), root=p.parent)
