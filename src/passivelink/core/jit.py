"""The decorators every block uses.

``jitable`` leaves a function plain Python (the reference engine and the live node's simulated
plants call it as is) and lets Numba compile it inline when a jitted function calls it (the
compiled and batch engines, the live node's compiled half). So each equation exists once.

Registration with Numba is deferred: importing a block imports no Numba (~0.5 s of a short
interpreted `run`). ``jitable`` records the function; ``register_all()`` hands every recorded
function to numba.extending.register_jitable (which returns the function itself, so nothing
the interpreter calls changes) and sets the LLVM option below. Whatever compiles calls it first:
core/jitcache.configure_cache(), which every compiling module calls before its njit. Once it ran
(or when Numba is already imported, e.g. by a test that jits a block itself), ``jitable``
registers at once. A jitted function calling a block that was never registered fails to type
("Untyped global name"), loudly; it cannot run other code.

Blocks are compiled without Numba's reference counting (``_nrt=False``): they only read and
write arrays they are given, and the atomic reference-count updates on every array argument were
more than half of the compiled step time (docs/benchmarks.md). Functions that
allocate arrays (the loop, the metrics) use ``jitable_alloc``.
"""

import os
import re
import sys

# LLVM inlines a call only if the callee's cost is under a threshold (225 at Numba's -O3). The
# functions of a control period (engine/period.py: the halves, `step`) are far above it, and one
# left out of line is called with ~15-25 arrays of seven machine words each, every period: one
# more line in proposed's master half once cost 30 % of the batch throughput. Numba's own IR-level
# inlining (register_jitable(inline="always")) is no way out: it silently did not inline `step`
# when other controllers had been compiled first in the process, so the speed of a cached loop
# depended on what its first process compiled before it (measured: 0.68x against 1.2x of 0.1.0,
# the same code). So the threshold is raised for this process, before anything is compiled
# (PASSIVELINK_INLINE_THRESHOLD; 0 keeps LLVM's default): at 10,000 the whole period is inlined
# into the loop whatever was compiled before. It is part of the cache key (core/jitcache.py) and
# applies to every Numba compilation in the process (set by register_all, before any).
INLINE_THRESHOLD = int(os.environ.get("PASSIVELINK_INLINE_THRESHOLD", "10000"))

# (function, register_jitable keyword arguments), in the order the modules defined them
_PENDING: list[tuple[object, dict]] = []
_REGISTERED = False


def register_all() -> None:
    """Register every recorded block with Numba (once per process; later ones register at once)
    and set the LLVM inline threshold. Call before compiling anything that inlines blocks."""
    global _REGISTERED
    if not _REGISTERED:
        import llvmlite.binding as llvm

        if INLINE_THRESHOLD > 0:
            llvm.set_option("passivelink", f"-inline-threshold={INLINE_THRESHOLD}")
        _REGISTERED = True
    if _PENDING:
        from numba.extending import register_jitable

        pending = list(_PENDING)
        _PENDING.clear()
        for fn, options in pending:  # as the decorators were written before: @register_jitable(_nrt=False), @register_jitable
            build = options.get("compiled_by")
            if build is not None:
                _register_compiled_by(fn, build)
            else:
                register_jitable(**options)(fn) if options else register_jitable(fn)


def _register_compiled_by(fn, build) -> None:
    """Compiled callers of fn get build()'s function instead of fn's source (register_jitable's own
    mechanism, an overload, with another implementation)."""
    from numba.extending import overload

    impl = build()
    overload(fn, jit_options={"_nrt": False}, strict=False)(lambda *args, **kwargs: impl)


def registered() -> bool:
    """Whether register_all() has run in this process."""
    return _REGISTERED


def _mark(fn, options: dict):
    _PENDING.append((fn, options))
    if _REGISTERED or "numba" in sys.modules:
        register_all()
    return fn


def jitable(fn):
    """A block: plain Python, inlined into compiled callers without reference counting."""
    return _mark(fn, {"_nrt": False})


def jitable_alloc(fn):
    """As jitable, for functions that allocate arrays (reference counting kept)."""
    return _mark(fn, {})


def jitable_compiled_by(build):
    """A block whose compiled form is not its Python source: compiled callers get build()'s
    function, built at registration (after Numba is imported). The interpreter calls the decorated
    function as is. The two must return the same values for every argument the callers pass."""

    def mark(fn):
        return _mark(fn, {"compiled_by": build})

    return mark


def _index_compiled():
    import numpy as np

    def index_compiled(i):
        return np.uint64(i)

    return index_compiled


@jitable_compiled_by(_index_compiled)
def index(i):
    """An array index the caller knows is >= 0: the int itself; compiled, the same number as an
    unsigned integer, for which Numba emits no negative-index wrap-around (a test, a shift and an
    add per access: ~2 of the ~12 ns a row of the metric pass took, measured)."""
    return i


def specialise(tag: str):
    """Decorator: give a function generated per controller a name of its own, e.g. slave_half__tdpa.

    Functions built by a factory (engine/period.py, engine/loop.py, engine/batch.py) share one
    qualified name ("make_period.<locals>.slave_half"). Numba links compiled functions by a symbol
    made from that name, under the rule that one name has one definition; functions loaded from
    its on-disk cache and ones compiled in this process can then collide, and a controller would
    silently run another controller's half. Apply before the jit decorator.
    """
    ident = re.sub(r"\W", "_", tag)

    def rename(fn):
        fn.__name__ = f"{fn.__name__}__{ident}"
        fn.__qualname__ = fn.__name__
        return fn

    return rename


__all__ = ["INLINE_THRESHOLD", "index", "jitable", "jitable_alloc", "jitable_compiled_by", "register_all", "registered", "specialise"]
