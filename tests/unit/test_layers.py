"""The package's layers hold: imports run down the layers only, and no module imports itself
back through another (read from the source with ``ast``, function-level imports included).

The layers, bottom up, are those of ``docs/ARCHITECTURE.md``.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import chaintension

PACKAGE = Path(chaintension.__file__).parent

#: Layer of each top-level part of the package, bottom up. A module may import from its own
#: layer and the layers under it, never from one above.
LAYERS = {
    "_constraints": 0, "_monitor_config": 0, "_scenario_config": 0, "_version": 0,
    "config": 0, "errors": 0, "memory": 0, "presets": 0,
    "model": 1,
    "io": 2,
    "simulation": 3,
    "observe": 4,
    "plot": 5,
    "study": 6,
    "live": 7,
    "web": 8,
    "cli": 9,
    "": 10,  # chaintension/__init__.py: the public face re-exports from every layer
}


def module_files(root: Path = PACKAGE) -> dict[str, Path]:
    """Dotted module name -> file, for every module of the package."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def import_graph(files: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> the package's modules it imports (at any depth of the code).

    ``from X import a`` counts as importing ``X.a`` where that is a module, else ``X``; a
    package's ``__init__`` is not counted when one of its modules is named.
    """
    graph: dict[str, set[str]] = {}
    for name, path in files.items():
        is_pkg = path.name == "__init__.py"
        package = name if is_pkg else name.rpartition(".")[0]
        edges = graph.setdefault(name, set())
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")
                    base = base[: len(base) - (node.level - 1)]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in files else mod
                           for a in node.names]
            else:
                continue
            for t in targets:
                while t and t not in files and "." in t:
                    t = t.rpartition(".")[0]  # "pkg.mod.attr" -> "pkg.mod"
                if t in files and t != name:
                    edges.add(t)
    return graph


def layer_of(module: str) -> int:
    parts = module.split(".")
    key = parts[1] if len(parts) > 1 else ""
    if key not in LAYERS:
        raise KeyError(f"{module}: not in any layer; add {key!r} to LAYERS and to "
                       f"docs/ARCHITECTURE.md")
    return LAYERS[key]


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    return sorted(f"{a} (layer {layer_of(a)}) imports {b} (layer {layer_of(b)})"
                  for a, targets in graph.items() for b in targets if layer_of(b) > layer_of(a))


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


@pytest.fixture(scope="module")
def graph():
    return import_graph(module_files())


def test_every_module_has_a_layer(graph):
    for module in graph:
        layer_of(module)


def test_no_import_runs_up_the_layers(graph):
    assert upward_imports(graph) == []


def test_no_import_cycle(graph):
    assert cycles(graph) == []


def test_the_graph_sees_function_level_and_relative_imports(graph):
    # the CLI imports most of the library inside its handlers, the plants package by name
    assert "chaintension.simulation.blocks" in graph["chaintension.cli.simulation"]
    assert "chaintension.simulation.plants.prototype" in graph["chaintension.simulation.plants"]
    assert "chaintension.observe.estimator" in graph["chaintension.observe.tuning"]


def test_the_checks_catch_an_upward_import_and_a_cycle():
    bad = {"chaintension.model.chain": {"chaintension.observe.design"},
           "chaintension.observe.design": {"chaintension.observe.filter"},
           "chaintension.observe.filter": {"chaintension.observe.design"}}
    assert upward_imports(bad) == ["chaintension.model.chain (layer 1) imports "
                                   "chaintension.observe.design (layer 4)"]
    assert cycles(bad) == [["chaintension.observe.design", "chaintension.observe.filter"]]
    with pytest.raises(KeyError, match="not in any layer"):
        layer_of("chaintension.elsewhere")


def test_the_graph_checker_reads_real_files(tmp_path):
    pkg = tmp_path / "chaintension"
    (pkg / "model").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "errors.py").write_text("from .model import chain\n")
    (pkg / "model" / "__init__.py").write_text("")
    (pkg / "model" / "chain.py").write_text("def f():\n    from ..errors import X\n")
    g = import_graph(module_files(pkg))
    assert g["chaintension.errors"] == {"chaintension.model.chain"}
    assert g["chaintension.model.chain"] == {"chaintension.errors"}
    assert upward_imports(g) == ["chaintension.errors (layer 0) imports "
                                 "chaintension.model.chain (layer 1)"]
    assert cycles(g) == [["chaintension.errors", "chaintension.model.chain"]]


@pytest.mark.parametrize("package", ["chaintension", "chaintension.model", "chaintension.io",
                                     "chaintension.simulation", "chaintension.observe",
                                     "chaintension.plot", "chaintension.study",
                                     "chaintension.simulation.plants", "chaintension.live",
                                     "chaintension.web"])
def test_each_package_names_its_public_api(package):
    mod = __import__(package, fromlist=["__all__"])
    assert mod.__all__, f"{package} has an empty __all__"
    missing = [n for n in mod.__all__ if not hasattr(mod, n)]
    assert missing == []
    assert len(set(mod.__all__)) == len(mod.__all__)
    # an exported name that is also a submodule's name would hide the module
    # (``import chaintension.x.y as m`` would give the function)
    sub = {p.stem for p in Path(mod.__file__).parent.glob("*.py")} | {
        p.parent.name for p in Path(mod.__file__).parent.glob("*/__init__.py")}
    assert sorted(set(mod.__all__) & sub) == []


def test_the_library_imports_without_matplotlib():
    code = ("import sys, chaintension, chaintension.study, chaintension.cli; "
            "print('matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"
