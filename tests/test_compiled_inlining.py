"""The compiled period is one function: LLVM inlines every function of it into the loop.

A period function left out of line is called with ~15-25 arrays every period and costs 30-40 % of
the batch throughput without changing a number (docs/benchmarks.md), so nothing else would catch
it. Compiled in a fresh process with an empty Numba cache, after other controllers (whether an
inliner acts once depended on what the process had compiled before).
"""

import os
import subprocess
import sys

import pytest

PROBE = r"""
import re, sys, warnings
import numpy as np
warnings.simplefilter("ignore")
from passivelink.engine.compiled import run_loop_jit
from passivelink.engine.prepare import prepare
from passivelink.scenario.loader import load_scenario
sc = load_scenario("random-delay-loss", ["simulation.duration_s=0.05"])
for c in sys.argv[1:]:
    inp = prepare(sc, c)
    f = run_loop_jit(c)
    out = np.full((inp.n_steps, len(inp.controller.columns)), np.nan)
    f(inp.params, inp.controller_params, inp.x_ref, inp.v_ref, inp.f_script, inp.held_fwd, inp.held_bwd,
      inp.delay_fwd, inp.delay_bwd, inp.ring_n, out)
ll = next(iter(f.inspect_llvm().values()))
called = sorted({re.sub(r"B\d+v\d+B.*", "", m) for m in re.findall(r"call [^@]*@(_ZN11passivelink[\w.$]+)", ll)})
print("\n".join(called))
"""


@pytest.mark.slow
def test_the_compiled_loop_calls_no_function_of_the_period(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba"), "PYTHONWARNINGS": "ignore"}
    res = subprocess.run([sys.executable, "-c", PROBE, "direct", "tdpa", "proposed"], env=env,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    called = [line for line in res.stdout.splitlines() if line]
    # only the loop's own functions may remain: its entry (its Python wrapper calls it) and the
    # loop over a block of periods (run_steps, one call per run or block: whether LLVM inlines it
    # into run_loop depends on the target's cost model -- on AMD Zen 3 it stays a call, on the
    # Intel Xeon of the earlier runs it was inlined). With LLVM's default threshold
    # (PASSIVELINK_INLINE_THRESHOLD=0) the halves, step and the plants are calls.
    assert called and all("run_loop__proposed" in c or "run_steps__proposed" in c for c in called), called
