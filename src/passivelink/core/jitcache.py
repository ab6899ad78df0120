"""Numba's on-disk cache, keyed by the source of every module the compiled loop inlines.

Numba invalidates a cached function only when *its own* file changes; the blocks it inlines
(register_jitable) live in other files, so an edited block would silently run stale machine code.
We therefore point Numba's cache at a directory named by a hash of all package sources.

Files that can hold no compiled code (figures, the warm-up driver) are left out of the hash, so
editing a figure does not throw away every compiled loop (tests/test_startup_imports.py checks
they define and import no jit-compiled code). The hash is computed once per process (it reads
every source file; the engine modules each ask for it at import).
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

import numba

from .jit import INLINE_THRESHOLD

_PKG = Path(__file__).resolve().parent.parent
# Folders whose code can end up inside a compiled function.
_JIT_DIRS = ("core", "blocks", "controllers", "plants", "channel", "engine", "analysis")
# ... except these, which only draw or drive compilation (relative to the package)
NOT_JIT = ("analysis/plots.py", "engine/warmup.py")


@functools.lru_cache(maxsize=None)
def source_hash() -> str:
    h = hashlib.sha256()
    paths = [p for d in _JIT_DIRS for p in (_PKG / d).rglob("*.py")
             if p.relative_to(_PKG).as_posix() not in NOT_JIT]
    for path in sorted(paths):
        h.update(path.relative_to(_PKG).as_posix().encode())
        h.update(path.read_bytes())
    h.update(numba.__version__.encode())
    h.update(f"inline-threshold={INLINE_THRESHOLD}".encode())
    return h.hexdigest()[:16]


def configure_cache() -> Path:
    """Set numba.config.CACHE_DIR (unless the user set NUMBA_CACHE_DIR) and return it."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"])
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "passivelink" / "numba"
    path = base / source_hash()
    path.mkdir(parents=True, exist_ok=True)
    numba.config.CACHE_DIR = str(path)
    return path
