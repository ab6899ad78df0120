"""Numba's on-disk cache, keyed by the source of every module the compiled loop inlines.

Numba invalidates a cached function only when *its own* file changes; the blocks it inlines
(register_jitable) live in other files, so an edited block would silently run stale machine code.
We therefore point Numba's cache at a directory named by a hash of all package sources.

Files that can hold no compiled code (figures, the warm-up driver) are left out of the hash, so
editing a figure does not throw away every compiled loop (tests/test_startup_imports.py checks
they define and import no jit-compiled code). The hash is computed once per process (it reads
every source file; the engine modules each ask for it at import).

Inside that directory, a function of this package is filed under its folder relative to the
package (`PackageCacheLocator`), not under a hash of its absolute path as Numba's own locator
does: the directory is already keyed by the content of every source, so the same sources
installed, cloned or checked out at another path (a new virtual environment, a CI clone, a wheel
in site-packages) load the machine code compiled at the first path instead of compiling it all
again. Functions outside the package (a user's own njit(cache=True) code) keep Numba's locators.

This module imports Numba only in configure_cache(): `is_cached` tells whether a function's
machine code is in the cache directory without it (the engine choice, engine/choice.py, asks
before deciding whether Numba is worth loading).
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import inspect
import io
import json
import os
import pickle
import pickletools
import re
import sys
from pathlib import Path

from .blas_probe import preload as preload_blas
from .jit import INLINE_THRESHOLD, register_all

_PKG = Path(__file__).resolve().parent.parent
# Folders whose code can end up inside a compiled function.
_JIT_DIRS = ("core", "blocks", "controllers", "plants", "channel", "engine", "analysis")
# ... except these, which only draw, drive compilation or choose the engine (relative to the package)
NOT_JIT = ("analysis/plots.py", "engine/warmup.py", "engine/choice.py", "core/blas_probe.py")


@functools.lru_cache(maxsize=None)
def numba_version() -> str:
    """numba.__version__ without importing Numba (~0.3 s): read from the generated numba/_version.py
    that numba.__version__ itself comes from; imported if that file is not there or not readable."""
    if "numba" in sys.modules:
        return sys.modules["numba"].__version__
    spec = importlib.util.find_spec("numba")
    try:
        text = (Path(spec.origin).parent / "_version.py").read_text()
        return json.loads(re.search(r"version_json = '''(.*?)'''", text, re.S).group(1))["version"]
    except (AttributeError, OSError, TypeError, ValueError, KeyError):
        import numba

        return numba.__version__


@functools.lru_cache(maxsize=None)
def source_hash() -> str:
    h = hashlib.sha256()
    paths = [p for d in _JIT_DIRS for p in (_PKG / d).rglob("*.py")
             if p.relative_to(_PKG).as_posix() not in NOT_JIT]
    for path in sorted(paths):
        h.update(path.relative_to(_PKG).as_posix().encode())
        h.update(path.read_bytes())
    h.update(numba_version().encode())
    h.update(f"inline-threshold={INLINE_THRESHOLD}".encode())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """The directory Numba's cache of this source version is (or will be) in; nothing is created."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"])
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "passivelink" / "numba"
    return base / source_hash()


def package_subpath(py_file: str) -> str | None:
    """The folder, inside the cache directory, of the functions defined in `py_file`: its folder
    relative to the package's parent ("passivelink/engine"), or None if the file is not in this
    package. Path-independent (see the module docstring); unique, as two folders of the package
    never share a relative path."""
    folder = Path(os.path.abspath(py_file)).parent
    try:
        rel = folder.relative_to(_PKG.parent)
    except ValueError:
        return None
    return rel.as_posix().replace("/", "_")


def _locator_class():
    """PackageCacheLocator, defined on first use (it subclasses Numba's own locator)."""
    global PackageCacheLocator
    if PackageCacheLocator is not None:
        return PackageCacheLocator
    from numba.core import caching

    # (public names since Numba 0.61; underscored before)
    base = getattr(caching, "UserProvidedCacheLocator", None) or caching._UserProvidedCacheLocator

    class _PackageCacheLocator(base):
        """Numba's locator for a cache directory, in this package's source-hash directory
        (cache_dir(), whatever numba.config.CACHE_DIR is at that moment: a test that swaps it must
        not send this package's loops to Numba's in-tree __pycache__, which is not keyed by the
        sources they inline), with the package-relative sub-folder of `package_subpath` instead of
        a hash of the file's absolute path. Everything else is Numba's: the index's stamp is the
        sha256 of the file's content, and each entry is keyed by the function's bytecode and
        closure, so a stale entry cannot be loaded."""

        def __init__(self, py_func, py_file):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            self._cache_path = os.path.join(str(cache_dir()), package_subpath(py_file))

        @classmethod
        def from_function(cls, py_func, py_file):
            # a user's NUMBA_CACHE_DIR (set after configure_cache, too) is Numba's to lay out
            if package_subpath(py_file) is None or os.environ.get("NUMBA_CACHE_DIR") or not os.path.exists(py_file):
                return None
            self = cls(py_func, py_file)
            try:
                self.ensure_cache_path()
            except OSError:  # not writable: Numba's next locator
                return None
            return self

    _PackageCacheLocator.__qualname__ = _PackageCacheLocator.__name__ = "PackageCacheLocator"
    PackageCacheLocator = _PackageCacheLocator
    return PackageCacheLocator


PackageCacheLocator = None  # the class, once _locator_class() has defined it (needs Numba)


def path_free_hash(pickled: bytes, root: str) -> str:
    """sha256 of the pickle `pickled` read op by op, with every string argument that starts with
    the directory `root` (the package's parent) made relative to it and the protocol's FRAME
    lengths left out: the same for the same objects pickled at any path."""
    h = hashlib.sha256()
    for op, arg, _ in pickletools.genops(pickled):
        if op.name == "FRAME":
            continue
        if isinstance(arg, str) and arg.startswith(root):
            arg = "<package-root>" + arg[len(root):]
        h.update(op.name.encode())
        h.update(repr(arg).encode())
    return h.hexdigest()


def _install_path_free_keys(caching) -> None:
    """Key this package's cached closures by a path-free hash of their free variables.

    Numba keys each cached entry by (signature, target, sha256 of the bytecode, sha256 of the
    pickled closure variables). Our compiled loops and kernels are closures over functions, and a
    pickled function carries its file's absolute path (co_filename, its module's __file__), so
    the key would differ at every path. `path_free_hash` of the same pickle is used instead,
    for functions that PackageCacheLocator files; anything else keeps Numba's key."""
    cache_cls = caching.Cache
    numbas = cache_cls._index_key
    if getattr(numbas, "path_free", False):
        return
    root = str(_PKG.parent)

    def _index_key(self, sig, codegen):
        key = numbas(self, sig, codegen)
        func = self._py_func
        if func.__closure__ is None or not isinstance(self._impl.locator, PackageCacheLocator):
            return key
        try:
            sig_, magic, (code_hash, _) = key
            cvars = caching.dumps(tuple(c.cell_contents for c in func.__closure__))
        except (TypeError, ValueError):  # another Numba's key layout: keep its key
            return key
        return sig_, magic, (code_hash, path_free_hash(cvars, root))

    _index_key.path_free = True
    cache_cls._index_key = _index_key


def configure_cache() -> Path:
    """Register the blocks with Numba (core/jit.register_all), set numba.config.CACHE_DIR and put
    PackageCacheLocator first among Numba's cache locators (unless the user set NUMBA_CACHE_DIR:
    then Numba's own locators in that directory, as Numba documents) and return the directory.
    Every module that compiles calls it first. Numba's BLAS probe is answered first, before Numba's
    first compilation would make it import all of scipy.linalg (core/blas_probe.py)."""
    preload_blas()
    register_all()
    path = cache_dir()
    if os.environ.get("NUMBA_CACHE_DIR"):
        return path
    import numba
    from numba.core import caching

    path.mkdir(parents=True, exist_ok=True)
    numba.config.CACHE_DIR = str(path)
    if PackageCacheLocator is None:
        cls = _locator_class()
        impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl
        # Numba tries these in order, per function; ours answers only for this package's files.
        impl._locator_classes = [cls] + [c for c in impl._locator_classes if c.__name__ != cls.__name__]
        _install_path_free_keys(caching)
    return path


class _Opaque:
    """Stands for any object of the cache index that is not the stamp (Numba's types), so the
    index can be read without importing Numba."""

    def __init__(self, *args, **kwargs):
        pass

    def __setstate__(self, state):
        pass

    def __call__(self, *args, **kwargs):
        return _Opaque()


class _IndexReader(pickle.Unpickler):
    def find_class(self, module, name):
        if module == "builtins":
            return super().find_class(module, name)
        return _Opaque


def is_cached(py_func) -> bool:
    """Whether Numba would load `py_func` (a plain function given to njit(cache=True)) from the cache
    directory instead of compiling it: its index file exists, written by this Numba version, for this
    content of its source file, and names at least one compiled signature whose data file is there.

    The same file names and checks as numba/core/caching.py (IndexDataCacheFile:
    "<module>.<qualname>-<first line>.py<major><minor>.nbi" in PackageCacheLocator's folder, or
    UserProvidedCacheLocator's "<folder>_<sha1 of the folder path>" under NUMBA_CACHE_DIR), a pickled version string, then (sha256 of the source,
    overloads)). Whether the signature is the one a run calls is not checked (a run calls one):
    a wrong answer costs time (a compile or an interpretation), never a different result."""
    try:
        source = Path(os.path.abspath(inspect.getfile(py_func)))
        folder = os.path.dirname(str(source))
        sub = package_subpath(str(source)) if not os.environ.get("NUMBA_CACHE_DIR") else None
        if sub is None:  # Numba's own UserProvidedCacheLocator
            sub = f"{os.path.basename(folder)}_{hashlib.sha1(folder.encode()).hexdigest()}"
        full = f"{source.stem}.{py_func.__qualname__}".replace("<", "").replace(">", "")
        base = f"{full}-{py_func.__code__.co_firstlineno}.py{sys.version_info[0]}{sys.version_info[1]}" \
               f"{getattr(sys, 'abiflags', '')}"
        index = cache_dir() / sub / f"{base}.nbi"
        with open(index, "rb") as f:
            version = pickle.load(f)
            data = f.read()
        if version != numba_version():
            return False
        stamp, overloads = _IndexReader(io.BytesIO(data)).load()
        if stamp != hashlib.sha256(source.read_bytes()).digest() or not isinstance(overloads, dict):
            return False
        # the values are the data files' names
        return any(isinstance(name, str) and (index.parent / name).is_file() for name in overloads.values())
    except (OSError, pickle.UnpicklingError, ValueError, TypeError, EOFError, AttributeError):
        return False
