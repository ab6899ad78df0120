"""Layering: a package imports only packages on lower floors, and no imports go round in a circle.

Every module of src/passivelink is parsed with `ast` (nothing is imported). Its imports are the
top-level ones and the ones inside functions, relative and absolute, plus two hidden kinds:
Python code in a string that is run elsewhere (e.g. `python -c "from passivelink.x import y"`)
and a dotted module name as a string (`importlib.import_module("passivelink.x")`, `-m`).

The floors, bottom to top, and why each sits where it does:

  0 core         jit decorators, Numba cache, declared layouts, atomic writes: used by all,
                 needs nothing of passivelink.
  1 scenario     the pydantic configuration and its TOML loader: data, no behaviour.
  2 blocks       the equations, jitable; they read offsets from core.layout.
  3 channel      delay/loss models and the receiver (reads scenario config, core offsets).
  3 controllers  one module per controller + registry, built from blocks.
  3 plants       the plant contract and built-in plants, built from blocks.
  4 trace        the result of a run: time series + the scenario and controller that made it.
  4 analysis     metrics and figures: pure functions of a trace.
  4 devices      hardware drivers (plants), their registry, the conformance suite, protocol fakes.
  5 engine       runs scenarios: prepare, the period, the loops (reference, compiled, batch);
                 it *produces* traces and metric vectors (the batch kernel calls the jitable
                 analysis.metrics.metric_vector so it needs no trace).
  6 sweep        many runs of the engine, locally or on Dask.
  6 paper        the reproduction report.
  6 live         real-time nodes, the proxy and the orchestrator.
  6 api          the Python API for notebooks (`import passivelink as pl`): scenario, simulate,
                 compare, Run (metrics, plot); a thin layer over engine, analysis and trace.
  6 maps         Z-width and transparency maps: many runs of explicit points, run through the
                 sweep runner (local or Dask), hence the one sideways pair (maps -> sweep).
  7 cli          the commands: the only place that may use everything above.
  8 __main__     `python -m passivelink`.

The root `passivelink/__init__.py` holds the version and re-exports the API lazily (module
`__getattr__`): floor -1, it imports nothing at import time and, inside `__getattr__`, only `api`
(ROOT_FACADE), so `import passivelink` stays free and `pl.simulate` still works.

Adjusted from the issue's suggestion (analysis, trace 5 above engine 4): trace and analysis sit
*below* engine. The engine returns a Trace (engine/simulate.py) and the batch engine computes
metrics in its kernel (engine/batch.py), so the result type and its measures are definitions the
engine builds on; neither trace nor analysis ever runs a simulation. With them above the engine
the two imports would have to go, or trace/metrics would have to move into engine.

Same floor: packages on one floor are independent; a sideways import between them is an error
unless the pair is in SIDEWAYS (only maps -> sweep: the maps run their points through the sweep
runner so that local and Dask maps are the same computation; channel/controllers/plants,
trace/analysis and sweep/paper/live do not import each other). Inside a package any module may import any other,
as long as there is no cycle.

Cycles: none between packages (the floors alone forbid them; checked as well, so an allowed
sideways pair cannot close one), and none between modules inside any package -- cli/ in
particular, where main.py registers the command modules and they must not import it back.
"""

from __future__ import annotations

import ast
import re
import textwrap
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PKG = "passivelink"
ROOT = "__init__"  # key of passivelink/__init__.py

FLOORS = {
    ROOT: -1,
    "core": 0,
    "scenario": 1,
    "blocks": 2,
    "channel": 3,
    "controllers": 3,
    "plants": 3,
    "trace": 4,
    "analysis": 4,
    "devices": 4,
    "engine": 5,
    "sweep": 6,
    "paper": 6,
    "live": 6,
    "api": 6,
    "maps": 6,
    "cli": 7,
    "__main__": 8,
}
# (importer, imported) pairs on one floor that may import each other's modules.
SIDEWAYS: set[tuple[str, str]] = {("maps", "sweep")}
# What the root package may import (lazily, in its module __getattr__): the API it re-exports.
ROOT_FACADE = {"api"}

_DOTTED = re.compile(rf"^{PKG}(\.\w+)+$")


# --- reading the tree ----------------------------------------------------------------------------
def module_name(path: Path, src: Path = SRC) -> str:
    parts = list(path.relative_to(src).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def package_of(module: str) -> str:
    """Top-level package of a passivelink module ('passivelink.cli.main' -> 'cli')."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ROOT


def _resolve(node: ast.ImportFrom, module: str, is_package: bool) -> str:
    if not node.level:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(source: str, module: str, is_package: bool = False, modules: frozenset = frozenset()):
    """[(line, imported module)] of every passivelink import in `source`, at any depth.

    `from a import b` counts as an import of a.b when that is a module of the tree, else of a.
    """
    found = []

    def add(line, target):
        if (target == PKG or target.startswith(PKG + ".")) and (line, target) not in found:
            found.append((line, target))

    def walk(tree, line_of=None):
        docs = {id(n.body[0].value) for n in ast.walk(tree)
                if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
                and n.body and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
        for node in ast.walk(tree):
            line = line_of or getattr(node, "lineno", 0)
            if isinstance(node, ast.Import):
                for alias in node.names:
                    add(line, alias.name)
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(node, module, is_package)
                for alias in node.names:
                    sub = f"{base}.{alias.name}"
                    add(line, sub if sub in modules else base)
            elif isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
                text = node.value
                if _DOTTED.match(text):
                    add(line, text)
                elif "import" in text and PKG in text:
                    try:
                        inner = ast.parse(text)
                    except SyntaxError:
                        continue
                    walk(inner, line_of=line)

    walk(ast.parse(source))
    return found


def read_tree(src: Path = SRC):
    """{module: [(line, imported module)]} of the whole package."""
    files = {module_name(p, src): p for p in sorted((src / PKG).rglob("*.py"))}
    modules = frozenset(files)
    return {m: imports_of(p.read_text(), m, p.name == "__init__.py", modules) for m, p in files.items()}, files


def _known(target: str, modules) -> str:
    """The module of the tree that `target` names (a.b.name -> a.b when name is not a module)."""
    while target not in modules and "." in target:
        target = target.rsplit(".", 1)[0]
    return target


# --- the checks ----------------------------------------------------------------------------------
def layer_violations(graph: dict[str, list[tuple[int, str]]], floors=FLOORS, sideways=SIDEWAYS,
                     root_facade=ROOT_FACADE):
    """One line per import of a higher floor, or sideways on one floor without permission."""
    bad = []
    for mod, imports in graph.items():
        pa = package_of(mod)
        for line, target in imports:
            pb = package_of(target)
            if pa == pb or (pa == ROOT and pb in root_facade):
                continue
            fa, fb = floors[pa], floors[pb]
            if fb > fa or (fb == fa and (pa, pb) not in sideways):
                how = "a higher floor" if fb > fa else "sideways"
                bad.append(f"{mod}:{line} ({pa}, floor {fa}) imports {target} ({pb}, floor {fb}): {how}")
    return bad


def find_cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (or a self-loop), sorted."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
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
            if len(comp) > 1 or v in edges.get(v, ()):
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return sorted(out)


def package_edges(graph):
    edges: dict[str, set[str]] = {}
    for mod, imports in graph.items():
        for _, target in imports:
            a, b = package_of(mod), package_of(target)
            if a != b:
                edges.setdefault(a, set()).add(b)
    return edges


def module_edges(graph, package: str | None = None):
    """Module -> modules it imports, inside one package (all packages if None)."""
    modules = set(graph)
    edges: dict[str, set[str]] = {}
    for mod, imports in graph.items():
        for _, target in imports:
            t = _known(target, modules)
            if t != mod and package_of(t) == package_of(mod) and package in (None, package_of(mod)):
                edges.setdefault(mod, set()).add(t)
    return edges


# --- the tree as it is ---------------------------------------------------------------------------
GRAPH, FILES = read_tree()


def test_every_package_has_a_floor():
    assert {package_of(m) for m in GRAPH} <= set(FLOORS), "a new package needs a floor in FLOORS"
    assert len(GRAPH) > 50  # really read the tree


def test_no_package_imports_a_higher_or_sideways_one():
    bad = layer_violations(GRAPH)
    assert not bad, "\n".join(bad)


def test_no_import_cycle_between_packages():
    cycles = find_cycles(package_edges(GRAPH))
    assert not cycles, f"packages importing each other in a circle: {cycles}"


def test_no_import_cycle_inside_cli():
    assert "passivelink.cli.main" in module_edges(GRAPH, "cli")  # main registers the commands
    cycles = find_cycles(module_edges(GRAPH, "cli"))
    assert not cycles, f"cli modules importing each other in a circle: {cycles}"


def test_no_import_cycle_inside_any_package():
    cycles = find_cycles(module_edges(GRAPH))
    assert not cycles, f"modules importing each other in a circle: {cycles}"


# --- the checker can fail ------------------------------------------------------------------------
def _graph_of(module: str, source: str, is_package=False):
    mods = frozenset({"passivelink.cli.main", "passivelink.engine.simulate", "passivelink.plants.base",
                      "passivelink.channel.models"})
    return {module: imports_of(textwrap.dedent(source), module, is_package, mods)}


@pytest.mark.parametrize("source", [
    "from ..engine.simulate import simulate\n",  # relative, top level
    "def f():\n    from ..engine import simulate\n",  # relative, inside a function
    "import passivelink.engine.simulate\n",  # absolute
    "class C:\n    def m(self):\n        from passivelink.cli.main import main\n",  # method
    'CMD = ["-c", "import sys; from passivelink.cli.main import main; main(sys.argv[1:])"]\n',  # hidden
    'import importlib\nm = importlib.import_module("passivelink.engine.simulate")\n',  # by name
])
def test_checker_flags_a_lower_layer_importing_a_higher_one(source):
    bad = layer_violations(_graph_of("passivelink.core.fake", source))
    assert len(bad) == 1 and "passivelink.core.fake" in bad[0] and "a higher floor" in bad[0]


def test_checker_resolves_relative_imports_of_a_package_init():
    g = _graph_of("passivelink.channel", "from ..plants import base\nfrom . import models\n", is_package=True)
    assert g["passivelink.channel"] == [(1, "passivelink.plants.base"), (2, "passivelink.channel.models")]
    assert layer_violations(g) == ["passivelink.channel:1 (channel, floor 3) imports passivelink.plants.base "
                                   "(plants, floor 3): sideways"]
    assert layer_violations(g, sideways={("channel", "plants")}) == []


def test_checker_allows_downward_and_same_package_imports():
    src = "from ..core.io import write_json\nfrom .common import x\nimport numpy\n"
    assert layer_violations(_graph_of("passivelink.cli.fake", src)) == []


def test_checker_ignores_docstrings():
    src = '"""from passivelink.cli.main import main"""\ndef f():\n    """import passivelink.engine.simulate"""\n'
    assert _graph_of("passivelink.core.fake", src) == {"passivelink.core.fake": []}


def test_cycle_finder_finds_a_cycle_and_only_that():
    edges = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": {"e"}}
    assert find_cycles(edges) == [["a", "b", "c"], ["e"]]
    assert find_cycles({"a": {"b"}, "b": set()}) == []
    # the circle cli/ used to have: main imports the command modules, they import `app` from main
    g = {"passivelink.cli.main": [(1, "passivelink.cli.sweep_cmd")],
         "passivelink.cli.sweep_cmd": [(1, "passivelink.cli.main")]}
    assert find_cycles(module_edges(g, "cli")) == [["passivelink.cli.main", "passivelink.cli.sweep_cmd"]]
