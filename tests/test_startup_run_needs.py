"""`passivelink run` loads what the run needs and nothing else: judged in a fresh interpreter by
sys.modules and by the compiled functions it holds (never by time; the times are in
benchmarks/run.py and the README's first-run section).

- No library or package of another command: Dask, pandas, xarray, SciPy's signal/stats/io/optimize,
  the sweep, live, paper and map packages, the batch engine; no matplotlib with --no-figure.
- An interpreted run (what --engine auto picks for a short one) imports no Numba or llvmlite.
- One compiled loop: with --engine compiled, the cached Numba functions holding machine code
  afterwards are the run's own loop (what an empty cache compiles, and all it compiles; the blocks
  it inlines are compiled inside it). The held-sequence pass of a short run's channel is
  interpreted: it runs before Numba is loaded (channel/schedule.held_sequence).
- A warm-up compiles exactly the signatures `run` then uses (no compilation left for the first run).
- The files left out of the compiled cache's source hash (core/jitcache.NOT_JIT) hold no compiled code.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

PROBE = r"""
import gc, sys
from passivelink.cli.main import main
try:
    main(sys.argv[1:])
except SystemExit as exc:
    assert exc.code in (0, None), exc.code
modules = sorted(sys.modules)
held = []
if "numba" in modules:
    from numba.core.dispatcher import Dispatcher
    # the functions compiled on their own (cached on disk); the blocks they inline are compiled inside them
    held = sorted({o.py_func.__name__ for o in gc.get_objects()
                   if isinstance(o, Dispatcher) and o.signatures and type(o._cache).__name__ != "NullCache"})
print("COMPILED " + ",".join(held))
print("MODULES " + ",".join(modules))
"""

# what `run` never needs (the figure's own libraries are checked separately)
NOT_NEEDED = ("dask", "distributed", "pandas", "xarray", "scipy.signal", "scipy.stats", "scipy.io", "scipy.optimize",
              "scipy.integrate", "scipy.interpolate", "matplotlib.pyplot", "mujoco", "mcap", "passivelink.sweep",
              "passivelink.live", "passivelink.paper", "passivelink.maps", "passivelink.api",
              "passivelink.engine.batch", "passivelink.channel.batch", "passivelink.engine.warmup")
FIGURE = ("matplotlib", "PIL")


def _run(*args, env=None) -> tuple[set[str], set[str]]:
    res = subprocess.run([sys.executable, "-c", PROBE, "run", *args], capture_output=True, text=True, timeout=900,
                         env=None if env is None else dict(os.environ, **env))
    assert res.returncode == 0, res.stderr[-2000:]
    lines = dict(line.split(" ", 1) for line in res.stdout.splitlines() if line.startswith(("COMPILED ", "MODULES ")))
    return set(filter(None, lines["COMPILED"].split(","))), set(lines["MODULES"].split(","))


def _loaded(modules: set[str], names) -> set[str]:
    return {n for n in names if n in modules}


@pytest.fixture(scope="module")
def no_figure(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    # without a figure every output is made in this process (cli/output_process.py draws figures only)
    return _run("free-motion", "--set", "simulation.duration_s=0.05", "--out", str(out), "--no-figure", "--json",
                "--engine", "compiled", env={"PASSIVELINK_OUTPUT_PROCESS": "0"})


def test_run_without_figure_imports_nothing_another_command_needs(no_figure):
    _, modules = no_figure
    assert {"numba", "pydantic", "pyarrow"} <= modules  # the engine, the scenario, the trace
    assert not _loaded(modules, NOT_NEEDED + FIGURE), _loaded(modules, NOT_NEEDED + FIGURE)


def test_run_holds_only_its_own_compiled_loop(no_figure):
    compiled, _ = no_figure
    assert compiled == {"run_loop__proposed"}, compiled


def test_an_interpreted_run_imports_no_numba(tmp_path):
    # 250 steps: auto interprets (engine/choice.py; 250 x 60 us is far below Numba's import), and the
    # blocks are not registered with Numba until something compiles (core/jit.register_all)
    for args in (["--engine", "reference"], []):
        compiled, modules = _run("wall-contact", "-c", "tdpa", "--set", "simulation.duration_s=0.05", "--out",
                                 str(tmp_path / str(len(args))), "--no-figure", *args)
        assert not _loaded(modules, ("numba", "llvmlite", "scipy")), _loaded(modules, ("numba", "llvmlite", "scipy"))
        assert not _loaded(modules, NOT_NEEDED + FIGURE), _loaded(modules, NOT_NEEDED + FIGURE)
        assert compiled == set()


def test_run_with_figure_adds_only_the_figure(tmp_path):
    # drawn in this process (by default a child draws, cli/output_process.py, importing the same)
    compiled, modules = _run("wall-contact", "-c", "tdpa", "--set", "simulation.duration_s=0.05", "--out",
                             str(tmp_path), "--json", "--engine", "compiled", env={"PASSIVELINK_OUTPUT_PROCESS": "0"})
    assert (tmp_path / "figure.png").stat().st_size > 0 and "matplotlib" in modules
    assert not _loaded(modules, NOT_NEEDED), _loaded(modules, NOT_NEEDED)
    assert compiled == {"run_loop__tdpa"}, compiled


def test_warm_up_compiles_the_signatures_a_run_then_uses():
    from passivelink.engine.compiled import run_loop_jit
    from passivelink.engine.simulate import simulate
    from passivelink.engine.warmup import run_variants, warm_up
    from passivelink.scenario.loader import load_scenario

    kinds = run_variants()
    assert set(kinds) == {(1, "per-axis"), (3, "per-axis")}  # the built-in scenarios' devices
    done = warm_up(["proposed"], ("run",))
    assert [(w.part, w.controller, w.variant) for w in done] == [
        ("run", "proposed", "1 axis, per-axis"), ("run", "proposed", "3 axes, per-axis"), ("run", "", "figure font cache")]
    before = {k: list(run_loop_jit("proposed", *k).signatures) for k in kinds}
    assert all(before.values())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name in ("wall-contact", "random-delay-loss", "oblique-wall-200ms", "free-motion-3d"):
            simulate(load_scenario(name, ["simulation.duration_s=0.05"]), "proposed")
    assert {k: list(run_loop_jit("proposed", *k).signatures) for k in kinds} == before


JIT_CODE = re.compile(r"@(njit|jit|jitable|jitable_alloc|register_jitable|vectorize|guvectorize|cfunc)\b|"
                      r"(?<![\w.])(njit|jit|register_jitable|jitable|jitable_alloc)\(")


def test_files_left_out_of_the_cache_hash_hold_no_compiled_code():
    from passivelink.core import jitcache

    pkg = Path(jitcache.__file__).resolve().parent.parent
    assert jitcache.NOT_JIT
    for rel in jitcache.NOT_JIT:
        text = (pkg / rel).read_text()
        assert not JIT_CODE.search(text), (rel, JIT_CODE.search(text))
        assert "core.jit " not in text and "from ..core.jit import" not in text, rel
