"""engine/threads.py: ranges of work dealt out to threads (the batch kernels' and schedules' runner).

Exact checks (no tolerance): every range is called exactly once, the ranges tile the items in
order, concurrency never exceeds NUMBA_NUM_THREADS slots in the process, an error or Ctrl-C stops
the threads and leaves none running. The callables here sleep (releasing the GIL, as the compiled
kernels do); what they record is judged, not how long they took.
"""

from __future__ import annotations

import os
import signal
import threading
import time

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from passivelink.engine.threads import run_ranges, split_ranges


def batch_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name.startswith("passivelink-batch")]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 50_000), min_size=0, max_size=300), st.integers(1, 8), st.integers(1, 200_000))
def test_ranges_tile_the_items_in_order_and_are_small_enough_to_balance(weights, n_threads, min_weight):
    w = np.array(weights, dtype=np.int64)
    ranges = split_ranges(w, n_threads, min_weight)
    if not weights:
        assert ranges == []
        return
    assert ranges[0][0] == 0 and ranges[-1][1] == len(weights)
    assert all(lo < hi for lo, hi in ranges)
    assert all(a[1] == b[0] for a, b in zip(ranges, ranges[1:]))
    target = min(min_weight, w.sum() / (4 * n_threads))
    if target > 0:
        # a range holds the items starting within one target-wide window of weight: it is at most
        # target plus its last item, and its items before the last weigh under target
        for lo, hi in ranges:
            assert w[lo:hi - 1].sum() < target + 1e-9
        # enough ranges for the threads (at least per_thread each) when every item is small
        if w.max() <= target and len(weights) >= 4 * n_threads:
            assert len(ranges) >= min(len(weights), int(w.sum() // target))


def test_every_range_runs_once_on_at_most_the_threads_asked_for():
    seen, lock, names = [], threading.Lock(), set()

    def call(lo, hi):
        time.sleep(0.002)
        with lock:
            seen.append((lo, hi))
            names.add(threading.current_thread().name)

    ranges = [(i, i + 1) for i in range(40)]
    run_ranges(call, ranges, 3)
    assert sorted(seen) == ranges
    assert threading.current_thread().name in names and len(names) <= 3
    assert batch_threads() == []
    seen.clear()
    names.clear()
    run_ranges(call, ranges[:5], 1)  # one thread: the caller alone, in order
    assert seen == ranges[:5] and names == {threading.current_thread().name}


def test_concurrent_callers_share_the_processs_slots():
    # Three callers of 3 threads each (as Dask worker threads running chunks) never compute on
    # more than NUMBA_NUM_THREADS threads at once.
    lock = threading.Lock()
    now, peak, done = [0], [0], []

    def call(lo, hi):
        with lock:
            now[0] += 1
            peak[0] = max(peak[0], now[0])
        time.sleep(0.003)
        with lock:
            now[0] -= 1
            done.append(lo)

    callers = [threading.Thread(target=run_ranges, args=(call, [(i, i + 1) for i in range(20)], 3)) for _ in range(3)]
    for t in callers:
        t.start()
    for t in callers:
        t.join()
    assert len(done) == 60
    assert 1 <= peak[0] <= numba.config.NUMBA_NUM_THREADS


def test_an_error_in_a_thread_stops_the_others_and_is_raised():
    started = []

    def call(lo, hi):
        started.append(lo)
        time.sleep(0.002)
        if lo == 3:
            raise ValueError("range 3 failed")

    with pytest.raises(ValueError, match="range 3 failed"):
        run_ranges(call, [(i, i + 1) for i in range(200)], 2)
    assert 3 in started and len(started) < 200
    assert batch_threads() == []


def test_ctrl_c_in_the_caller_joins_every_thread_before_it_is_raised():
    # A real SIGINT while the threads compute: the caller's thread raises KeyboardInterrupt; every
    # call on the other threads that started has ended when run_ranges returns, none starts after.
    # (A compiled kernel call is not interruptible, so there it is raised between two calls; the
    # caller's sleeping call here may be the one it cuts short.)
    lock = threading.Lock()
    started, ended = {}, set()
    caller = threading.current_thread().name

    def call(lo, hi):
        with lock:
            started[lo] = threading.current_thread().name
        if lo == 5:
            os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.005)
        with lock:
            ended.add(lo)

    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            run_ranges(call, [(i, i + 1) for i in range(400)], 3)
        n_started = len(started)
        assert batch_threads() == []
        time.sleep(0.02)
        assert len(started) == n_started < 400  # nothing ran on after the interrupt
        cut = [lo for lo in started if lo not in ended]
        assert len(cut) <= 1 and all(started[lo] == caller for lo in cut)
    finally:
        signal.signal(signal.SIGINT, before)
