"""core/blas_probe: Numba's BLAS probe answered by the real scipy.linalg.cython_blas, loaded from
its file, without running scipy.linalg's package import -- and BLAS still works for njit code."""

import json
import os
import subprocess
import sys

import pytest

pytest.importorskip("scipy")
pytest.importorskip("numba")

# A fresh process: configure the cache (which preloads), compile a function of its own that calls
# np.dot (BLAS through Numba's probe and the module's function pointers), then import scipy.linalg.
PROBE = r"""
import json, sys
import numpy as np
from passivelink.core.jitcache import configure_cache
configure_cache()
from numba import njit
import numba.np.arraymath as am

@njit
def dot(a, b):
    return np.dot(a, b)

a = np.arange(36.0).reshape(6, 6) / 7.0
same = bool(np.array_equal(dot(a, a), a @ a))
after_compile = "scipy.linalg" in sys.modules
mod = sys.modules.get("scipy.linalg.cython_blas")
import scipy.linalg
solved = scipy.linalg.solve(np.eye(3) * 2.0, np.ones(3)).tolist()
import importlib
print(json.dumps({"have_blas": am._HAVE_BLAS, "dot_equal": same, "scipy_linalg_after_compile": after_compile,
                  "module_file": getattr(mod, "__file__", None), "capi": len(getattr(mod, "__pyx_capi__", {})),
                  "reimport_is_same": importlib.import_module("scipy.linalg.cython_blas") is mod,
                  "solved": solved}))
"""


def _probe(**env):
    e = {k: v for k, v in os.environ.items() if k != "PASSIVELINK_BLAS_PRELOAD"}
    e.update(env)
    out = subprocess.run([sys.executable, "-c", PROBE], env=e, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_the_probe_is_answered_without_scipy_linalg_and_blas_works():
    from passivelink.core.blas_probe import module_file

    got = _probe()
    assert got["have_blas"] and got["dot_equal"]  # the real function pointers: np.dot compiled and exact
    assert got["scipy_linalg_after_compile"] is False  # the package import was not run by Numba's probe
    assert got["module_file"] == str(module_file()) and got["capi"] > 100  # the real extension module
    assert got["reimport_is_same"] and got["solved"] == [0.5, 0.5, 0.5]  # scipy.linalg loads as usual after


def test_switched_off_numba_imports_scipy_linalg_as_before():
    got = _probe(PASSIVELINK_BLAS_PRELOAD="0")
    assert got["have_blas"] and got["dot_equal"]
    assert got["scipy_linalg_after_compile"] is True


def test_nothing_is_loaded_twice_or_left_behind(tmp_path):
    from passivelink.core import blas_probe

    def run(code):
        return subprocess.run([sys.executable, "-c", "import sys; from passivelink.core import blas_probe as b; " + code],
                              capture_output=True, text=True, check=True).stdout.split()

    assert run("import scipy.linalg; print(b.preload())") == ["False"]  # scipy.linalg imported already: left alone
    # a file that is no extension module: nothing left in sys.modules, Numba's probe would import as before
    bad = tmp_path / "cython_blas.so"
    bad.write_bytes(b"not an ELF file")
    assert run(f"from pathlib import Path; b.module_file = lambda: Path({str(bad)!r}); "
               f"print(b.preload(), b.MODULE in sys.modules)") == ["False", "False"]
    blas_probe.preload()  # in this process: loaded now or before, or scipy.linalg was imported
    assert blas_probe.preload() is False  # never twice
