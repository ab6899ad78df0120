"""Numba's BLAS probe answered without importing all of scipy.linalg.

The first time a process compiles or loads a Numba function, Numba's CPU target imports
numba.np.arraymath, which checks once whether BLAS is there for np.dot and friends by importing
scipy.linalg.cython_blas (numba/np/linalg.ensure_blas). Importing that module runs scipy.linalg's
package __init__ first: all of scipy.linalg and SciPy's array-API helpers, ~0.4 s of CPU on the
project's machine -- about what importing Numba itself costs -- in every process that runs compiled
code (a compiled `run`, a sweep and each of its Dask workers, a live node, every test process),
although no compiled function of this package calls BLAS.

`preload()` loads the real scipy.linalg.cython_blas extension module from its file (~0.05 s) and
files it in sys.modules under its name, where Numba's probe finds it. It is the module the package
import would give, with the same BLAS function pointers: a user's own njit code calling np.dot
works as before (tests/test_blas_probe.py). scipy.linalg, imported later by anything, loads as
usual and finds the module already loaded; the one difference is that `scipy.linalg.cython_blas`
is then not an attribute of the package (`import scipy.linalg.cython_blas` and
importlib.import_module, what Numba and Cython's cimport use, return it).

Nothing is done, and Numba's probe imports scipy.linalg as it always did, when: the module or
scipy.linalg is imported already, SciPy is not installed, the file is not where SciPy's wheels put
it, PASSIVELINK_BLAS_PRELOAD=0, or loading it raises. core/jitcache.configure_cache, which every
module that compiles calls first, calls it.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import os
import sys
import threading
from pathlib import Path

ENV = "PASSIVELINK_BLAS_PRELOAD"  # "0": leave Numba's probe as it is
MODULE = "scipy.linalg.cython_blas"
_LOCK = threading.Lock()


def module_file() -> Path | None:
    """The file of scipy.linalg.cython_blas, found without importing SciPy; None if there is none."""
    try:
        spec = importlib.util.find_spec("scipy")
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    for root in spec.submodule_search_locations:
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            path = Path(root) / "linalg" / f"cython_blas{suffix}"
            if path.is_file():
                return path
    return None


def preload() -> bool:
    """Load scipy.linalg.cython_blas from its file into sys.modules unless it (or scipy.linalg)
    is imported already; True if this call loaded it. Never raises: on any failure nothing is left
    behind and Numba imports scipy.linalg itself."""
    if os.environ.get(ENV, "1") == "0":
        return False
    with _LOCK:
        if MODULE in sys.modules or "scipy.linalg" in sys.modules:
            return False
        path = module_file()
        if path is None:
            return False
        try:
            spec = importlib.util.spec_from_file_location(MODULE, path)
            module = importlib.util.module_from_spec(spec)
            sys.modules[MODULE] = module
            spec.loader.exec_module(module)
        except Exception:  # noqa: BLE001 -- any failure: Numba's own import, as without this module
            sys.modules.pop(MODULE, None)
            return False
        return True
