"""Compiled engine: the loop of each controller (engine/loop.py) compiled by Numba, cached on disk."""

from __future__ import annotations

from numba import njit

from ..controllers import get_controller
from ..core.jitcache import configure_cache
from .loop import make_run_loop
from .period import make_period
from .prepare import RunInputs
from .reference import simulate_arrays

configure_cache()
_JIT: dict[tuple[str, int, str], object] = {}


def run_loop_jit(controller: str, ndof: int = 1, mode: str = "per-axis"):
    """The compiled run_loop of a controller on devices of ndof axes, its per-axis or vector
    variant (passivity.mode), compiled once per process, cached on disk."""
    key = (controller, ndof, mode)
    if key not in _JIT:
        _JIT[key] = njit(cache=True, nogil=True)(make_run_loop(get_controller(controller).for_mode(mode), ndof))
    return _JIT[key]


_HALVES: dict[tuple[str, str, int, str], object] = {}


def half_jit(controller: str, side: str, ndof: int = 1, mode: str = "per-axis"):
    """The compiled packed half (ws, row) of a controller's period on devices of ndof axes, its
    per-axis or vector variant: the live node's call."""
    key = (controller, side, ndof, mode)
    if key not in _HALVES:
        period = make_period(get_controller(controller).for_mode(mode), ndof)
        fn = period.master_packed if side == "master" else period.slave_packed
        _HALVES[key] = njit(cache=True, nogil=True)(fn)
    return _HALVES[key]


def simulate_arrays_compiled(inp: RunInputs):
    """Same contract as reference.simulate_arrays, compiled."""
    return simulate_arrays(inp, loop=run_loop_jit(inp.controller.name, inp.ndof, inp.controller.axes))
