"""Reference engine: the loop of engine/loop.py run by the Python interpreter (the oracle)."""

from __future__ import annotations

import numpy as np

from ..arch import layout as L
from .loop import run_loop
from .prepare import RunInputs


def simulate_arrays(inp: RunInputs, loop=run_loop):
    """Run one prepared scenario. Returns (trace array [rows_valid x N_COLUMNS], diverged)."""
    out = np.full((inp.n_steps, L.N_COLUMNS), np.nan)
    rows, diverged = loop(inp.arch, inp.params, inp.x_ref, inp.v_ref, inp.f_script, inp.held_fwd,
                          inp.held_bwd, inp.delay_fwd, inp.delay_bwd, inp.ring_n, out)
    return out[:rows], bool(diverged)
