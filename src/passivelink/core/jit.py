"""The decorators every block uses.

``jitable`` leaves a function plain Python (the reference engine and the live node's simulated
plants call it as is) and lets Numba compile it inline when a jitted function calls it (the
compiled and batch engines, the live node's compiled half). So each equation exists once.

Blocks are compiled without Numba's reference counting (``_nrt=False``): they only read and
write arrays they are given, and the atomic reference-count updates on every array argument were
more than half of the compiled step time (docs/benchmarks.md). Functions that
allocate arrays (the loop, the metrics) use ``jitable_alloc``.
"""

import os
import re

import llvmlite.binding as llvm
from numba.extending import register_jitable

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
# applies to every Numba compilation in the process.
INLINE_THRESHOLD = int(os.environ.get("PASSIVELINK_INLINE_THRESHOLD", "10000"))
if INLINE_THRESHOLD > 0:
    llvm.set_option("passivelink", f"-inline-threshold={INLINE_THRESHOLD}")

jitable = register_jitable(_nrt=False)
jitable_alloc = register_jitable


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


__all__ = ["INLINE_THRESHOLD", "jitable", "jitable_alloc", "specialise"]
