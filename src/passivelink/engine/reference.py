"""Reference engine: the loop of engine/loop.py run by the Python interpreter (the oracle)."""

from __future__ import annotations

import numpy as np

from .loop import make_run_loop
from .prepare import RunInputs


def simulate_arrays(inp: RunInputs, loop=None):
    """Run one prepared scenario. Returns (trace array [rows_valid x columns], diverged)."""
    loop = loop or make_run_loop(inp.controller, inp.ndof)
    out = np.full((inp.n_steps, len(inp.columns)), np.nan)
    rows, diverged = loop(inp.params, inp.controller_params, inp.x_ref, inp.v_ref, inp.f_script,
                          inp.held_fwd, inp.held_bwd, inp.delay_fwd, inp.delay_bwd, inp.ring_n, out)
    return out[:rows], bool(diverged)
