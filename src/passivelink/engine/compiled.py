"""Compiled engine: the same loop (engine/loop.py) compiled by Numba."""

from __future__ import annotations

from numba import njit

from .jitcache import configure_cache
from .loop import run_loop
from .prepare import RunInputs
from .reference import simulate_arrays

configure_cache()
run_loop_jit = njit(cache=True, nogil=True)(run_loop)


def simulate_arrays_compiled(inp: RunInputs):
    """Same contract as reference.simulate_arrays, compiled."""
    return simulate_arrays(inp, loop=run_loop_jit)
