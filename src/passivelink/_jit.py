"""The decorators every block uses.

``jitable`` leaves a function plain Python (the reference engine and the live nodes call it as is)
and lets Numba compile it inline when a jitted function calls it (the batch engine). So each
equation exists once.

Blocks are compiled without Numba's reference counting (``_nrt=False``): they only read and
write arrays they are given, and the atomic reference-count updates on every array argument were
more than half of the compiled step time (benchmarks/, docs/benchmarks.md). Functions that
allocate arrays (the loop, the metrics) use ``jitable_alloc``.
"""

from numba.extending import register_jitable

jitable = register_jitable(_nrt=False)
jitable_alloc = register_jitable

__all__ = ["jitable", "jitable_alloc"]
