"""How a sweep is cut into chunks (issue 14): chunks sized by what their runs carry, and the kernel's
threads left to sleep between chunk launches."""

import os
import subprocess
import sys

import pytest

from passivelink.scenario.loader import load_raw
from passivelink.sweep import runner
from passivelink.sweep.runner import (CHUNK_STEPS, MAX_CHUNK_RUNS, STEPS_PER_THREAD, chunk_bounds, chunk_steps,
                                      plan_sweep)


def _raw(duration_s: float, normal_delay: bool = False) -> dict:
    raw = load_raw("random-delay-loss")
    raw["simulation"]["duration_s"] = duration_s
    if normal_delay:  # a random delay the kernel does not draw: its channel rows come from NumPy
        raw["channel"]["forward"]["delay"] = {"kind": "normal", "mean_s": 0.1, "std_s": 0.02, "low_s": 0.05,
                                              "high_s": 0.15}
    return raw


def _sizes(bounds):
    return [b - a for a, b in bounds]


def test_chunks_of_drawn_channels_hold_steps_per_thread_numpy_channels_chunk_steps():
    drawn = plan_sweep(_raw(2.0), [], ["proposed"], 10_000)
    numpy_rows = plan_sweep(_raw(2.0, normal_delay=True), [], ["proposed"], 10_000)
    n = drawn.points[0][1].n_steps
    assert numpy_rows.points[0][1].n_steps == n
    assert chunk_steps(drawn, threads=2) == 2 * STEPS_PER_THREAD
    assert chunk_steps(drawn, threads=8) == 8 * STEPS_PER_THREAD
    assert chunk_steps(numpy_rows, threads=8) == CHUNK_STEPS  # 32 B per step and run in the chunk's inputs
    for plan, threads, per_chunk in ((drawn, 2, 2 * STEPS_PER_THREAD // n), (drawn, 1, STEPS_PER_THREAD // n),
                                     (numpy_rows, 2, CHUNK_STEPS // n)):
        sizes = _sizes(chunk_bounds(plan, threads=threads))
        assert sizes[:-1] == [per_chunk] * (len(sizes) - 1) and 0 < sizes[-1] <= per_chunk, (threads, sizes)
        assert sum(sizes) == plan.n_runs
    # every run once, in order; at most MAX_CHUNK_RUNS runs; at least 4 chunks when there are 4 runs
    short = plan_sweep(_raw(0.002), [], ["proposed"], 5 * MAX_CHUNK_RUNS + 5)
    bounds = chunk_bounds(short, threads=2)
    assert max(_sizes(bounds)) == MAX_CHUNK_RUNS and bounds[0][0] == 0 and bounds[-1][1] == short.n_runs
    assert all(b == c for (_, b), (c, _) in zip(bounds, bounds[1:]))
    small = plan_sweep(_raw(0.002), [], ["proposed"], 10)
    assert _sizes(chunk_bounds(small)) == [3, 3, 3, 1]
    assert _sizes(chunk_bounds(small, chunk_runs=4)) == [4, 4, 2]  # --chunk wins
