"""engine="auto" (engine/choice.py): the interpreter for a short run, the compiled loop for a long
or cached one; the same trace bit for bit either way; the cache state read without Numba.

Deterministic: the cache state and the costs are injected, never timed.
"""

from __future__ import annotations

import json
import subprocess
import sys
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from passivelink.channel.schedule import held_sequence
from passivelink.core import jitcache
from passivelink.engine import choice as C
from passivelink.engine.prepare import prepare
from passivelink.engine.simulate import simulate
from passivelink.scenario.loader import load_scenario

COSTS = C.Costs(interpret_s_per_step=50e-6, numba_import_s=0.4, load_s=0.1, compile_s=10.0)


def test_a_short_run_is_interpreted_a_long_cached_one_compiled():
    assert C.choose(5_000, [True], numba_loaded=False, costs=COSTS).engine == "reference"
    assert C.choose(100_000, [True], numba_loaded=False, costs=COSTS).engine == "compiled"
    # not cached: interpreting stays cheaper until compiling (10 s) pays off
    assert C.choose(100_000, [False], numba_loaded=False, costs=COSTS).engine == "reference"
    assert C.choose(1_000_000, [False], numba_loaded=False, costs=COSTS).engine == "compiled"
    # Numba loaded already (a library session): only the cached loop's load is left to pay
    assert C.choose(5_000, [True], numba_loaded=True, costs=COSTS).engine == "compiled"
    # several controllers: the steps add up
    assert C.choose(1_000, [True] * 7, numba_loaded=False, costs=COSTS).engine == "reference"
    assert C.choose(20_000, [True] * 7, numba_loaded=False, costs=COSTS).engine == "compiled"


def test_the_break_even_is_where_the_choice_flips():
    for cached in (True, False):
        n = COSTS.break_even_steps(cached)
        assert C.choose(n - 1, [cached], False, COSTS).engine == "reference"
        assert C.choose(n + 2, [cached], False, COSTS).engine == "compiled"


def test_the_reason_is_one_line_naming_the_steps_and_the_cache_state():
    ch = C.choose(5_000, [False], numba_loaded=False, costs=COSTS)
    assert ch.reason.startswith("5,000 steps, compiled loop not cached") and "\n" not in ch.reason
    ch = C.choose(5_000, [True, False], numba_loaded=False, costs=COSTS)
    assert "5,000 steps x 2 controllers" in ch.reason and "1 of 2 cached" in ch.reason


def test_choose_for_reads_the_cache_state_of_the_runs_loops(monkeypatch):
    sc = load_scenario("free-motion", ["simulation.duration_s=4"])  # 20,000 steps
    inp = prepare(sc)
    seen = []

    def fake(fn):
        seen.append(fn.__qualname__)
        return cached

    monkeypatch.setattr(jitcache, "is_cached", fake)
    cached = True
    assert C.choose_for(sc, [inp], COSTS, numba_loaded=False).engine == "compiled"
    cached = False
    assert C.choose_for(sc, [inp], COSTS, numba_loaded=False).engine == "reference"
    assert seen == ["run_loop__proposed"] * 2


def test_an_object_plant_runs_choice_reads_its_halves_and_the_masters_blocks(monkeypatch):
    # a MuJoCo slave's run compiled: the two packed halves and the built-in master's compiled
    # blocks (plants/builtin.plant_blocks); after one compiled run every one of them is cached
    pytest.importorskip("mujoco")
    from passivelink.engine.simulate import simulate

    sc = load_scenario("wall-contact", ["environment.kind=mujoco", "environment.walls=[]",
                                        "environment.mujoco.model=slide-wall", "simulation.duration_s=0.02"])
    inp = prepare(sc, "direct")
    fns = C.compiled_functions(inp, True)
    assert [f.__name__ for f in fns[2:]] == ["device_read", "master_advance"] and len(fns) == 4
    simulate(sc, "direct", engine="compiled")
    assert all(jitcache.is_cached(f) for f in fns)
    seen = []
    monkeypatch.setattr(jitcache, "is_cached", lambda fn: seen.append(fn.__name__) is None)
    assert C.choose_for(sc, [inp], COSTS, numba_loaded=False).engine in ("reference", "compiled")
    assert seen == [f.__name__ for f in fns]


def test_is_cached_follows_numbas_own_cache_files(tmp_path, monkeypatch):
    numba = pytest.importorskip("numba")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path))

    def twice(x):
        return 2.0 * x

    def thrice(x):
        return 3.0 * x

    assert not jitcache.is_cached(twice)
    assert numba.njit(cache=True)(twice)(1.5) == 3.0
    assert jitcache.is_cached(twice)  # the index and data file Numba just wrote
    assert not jitcache.is_cached(thrice)  # same file, another function (never compiled)
    # an index of another Numba version is one Numba would not load
    (index,) = tmp_path.rglob("*twice*.nbi")
    data = index.read_bytes()
    import pickle

    version = pickle.dumps("0.0.0", protocol=-1)
    rest = data[len(pickle.dumps(numba.__version__, protocol=-1)):]
    index.write_bytes(version + rest)
    assert not jitcache.is_cached(twice)


def test_the_numba_version_is_read_without_importing_numba():
    numba = pytest.importorskip("numba")
    assert jitcache.numba_version() == numba.__version__
    code = ("import sys; from passivelink.core.jitcache import numba_version, source_hash; v = numba_version(); "
            "source_hash(); print(v, 'numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == [numba.__version__, "False"]


def test_blocks_register_with_numba_only_when_something_compiles():
    code = ("import sys; import passivelink.engine.simulate, passivelink.analysis.metrics; "
            "from passivelink.core import jit; a = ('numba' in sys.modules, jit.registered(), len(jit._PENDING) > 50); "
            "from passivelink.core.jitcache import configure_cache; configure_cache(); "
            "print(*a, jit.registered(), len(jit._PENDING))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False", "True", "True", "0"]


@pytest.mark.parametrize("name,controller", [("free-motion", "proposed"), ("wall-contact", "tdpa"),
                                             ("random-delay-loss", "direct"), ("free-motion-3d", "proposed")])
def test_auto_traces_equal_the_compiled_ones_bit_for_bit(name, controller):
    sc = load_scenario(name, ["simulation.duration_s=0.2"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        compiled = simulate(sc, controller, engine="compiled")
        picks = [C.Choice("reference", "forced"), C.Choice("compiled", "forced"), None]
        autos = [simulate(sc, controller, engine="auto", choice=ch) for ch in picks]
    assert compiled.info == {"engine": "compiled"}
    assert [a.info["engine"] for a in autos[:2]] == ["reference", "compiled"]
    assert autos[2].info["engine"] in ("reference", "compiled") and autos[2].info["engine_choice"]
    for a in autos:
        # Tolerance: none (the same loop, the same operations in the same order)
        assert a.array.tobytes() == compiled.array.tobytes() and a.diverged == compiled.diverged


@settings(max_examples=40, deadline=None)
@given(st.lists(st.one_of(st.floats(0.0, 0.05), st.just(float("nan")), st.just(1e300)), min_size=1, max_size=300),
       st.sampled_from([1e-3, 2e-4]), st.integers(3, 80))
def test_the_held_sequence_interpreted_equals_compiled(delays, dt, ring_n):
    pytest.importorskip("numba")
    d = np.array(delays)
    a = held_sequence(d, dt, ring_n, compiled=False)
    b = held_sequence(d, dt, ring_n, compiled=True)
    assert a.dtype == b.dtype == np.int64 and np.array_equal(a, b)


def test_run_says_which_engine_ran_and_why(tmp_path):
    from passivelink.trace.trace import read_trace

    res = subprocess.run([sys.executable, "-m", "passivelink", "run", "free-motion", "--set",
                          "simulation.duration_s=0.05", "--out", str(tmp_path), "--no-figure", "--json"],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-2000:]
    (line,) = [x for x in res.stderr.splitlines() if x.startswith("simulating")]
    assert "(reference engine: 250 steps, compiled loop " in line
    prov = json.loads(res.stdout)["provenance"]
    assert prov["engine"] == "reference" and prov["engine_choice"] in line
    info = read_trace(tmp_path / "trace.parquet").info
    assert info["engine"] == "reference" and info["engine_choice"] == prov["engine_choice"]


def test_an_unknown_engine_is_a_one_line_error(tmp_path):
    res = subprocess.run([sys.executable, "-m", "passivelink", "run", "free-motion", "--engine", "jit", "--out",
                          str(tmp_path / "x")], capture_output=True, text=True)
    assert res.returncode == 2 and res.stderr.strip() == "error: --engine 'jit' is unknown; allowed: auto, compiled, reference"
    assert not (tmp_path / "x").exists()
    with pytest.raises(ValueError, match="allowed: compiled, reference, auto"):
        simulate(load_scenario("free-motion"), engine="jit")
