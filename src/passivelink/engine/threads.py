"""Independent pieces of compiled work on N threads, each taking the next piece when it is free.

The batch kernels (engine/batch.py) and the channel schedules (channel/batch.fill_schedules) are
serial `njit(nogil=True)` functions of a range of runs; `run_ranges` calls them from Python on
`n_threads` threads (the caller's numba.get_num_threads(), so NUMBA_NUM_THREADS and
numba.set_num_threads still rule). Why not Numba's `parallel=True` / prange: its parfor pass types
and lowers the whole loop body a second time (the gufunc), which was most of a batch kernel's
15-45 CPU-s compile on an empty cache, and its workqueue threading layer aborts on concurrent
launches (a process-wide lock serialised them).

Scheduling is dynamic: the work is cut into small contiguous ranges (`split_ranges`: about
`min_weight` steps each, enough that a call's overhead -- the dispatcher's argument checks and
taking the range, a few microseconds -- is well under 1 % of it, but at least `per_thread` ranges
per thread so that a run that diverges early or is shorter leaves no core idle), and each thread
repeatedly takes the next one. The calling thread is one of the N (so N = 1 starts no thread).

Cores, not callers, bound the concurrency: every call holds one of NUMBA_NUM_THREADS slots of a
process-wide semaphore while it computes, so concurrent callers (the threads of a Dask worker,
each running a chunk) share the cores instead of oversubscribing them, and one caller's tail
overlaps the next caller's start.

Interrupts: the compiled calls release the GIL, so Python's SIGINT handler runs in the calling
thread between two of its calls (milliseconds). A KeyboardInterrupt (or any exception, in any
thread) stops every thread from taking another range; the threads are joined -- each ends its
range in flight -- before the exception is raised in the caller, so no thread is left running.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence

import numpy as np

_SLOTS: list[threading.BoundedSemaphore] = []
_SLOTS_MADE = threading.Lock()


def core_slots() -> threading.BoundedSemaphore:
    """The process-wide semaphore of NUMBA_NUM_THREADS compute slots (made on first use)."""
    with _SLOTS_MADE:
        if not _SLOTS:
            import numba

            _SLOTS.append(threading.BoundedSemaphore(numba.config.NUMBA_NUM_THREADS))
        return _SLOTS[0]


def split_ranges(weights: np.ndarray, n_threads: int, min_weight: float, per_thread: int = 4) -> list[tuple[int, int]]:
    """Contiguous [lo, hi) ranges covering len(weights) items in order, each of weight (e.g. steps)
    at least min(min_weight, total / (per_thread * n_threads)) except possibly the last."""
    n = int(weights.shape[0])
    if n == 0:
        return []
    w = np.asarray(weights, dtype=np.float64)
    target = min(float(min_weight), float(w.sum()) / (per_thread * max(1, n_threads)))
    if not target > 0:
        return [(0, n)]
    # item i starts at weight cum[i] - w[i]; the ranges cut where that start crosses a multiple of target
    group = np.floor((np.cumsum(w) - w) / target)
    cuts = [0, *(np.nonzero(np.diff(group))[0] + 1).tolist(), n]
    return list(zip(cuts[:-1], cuts[1:]))


def run_ranges(call: Callable[[int, int], object], ranges: Sequence[tuple[int, int]], n_threads: int) -> None:
    """call(lo, hi) once for every range, on min(n_threads, len(ranges)) threads, the calling one
    included; each thread takes the next range when it is free. Returns when every call has; an
    exception of any call (or a KeyboardInterrupt in the caller) stops the others from starting
    another range, waits for their ranges in flight and is raised here."""
    slots = core_slots()
    ranges = list(ranges)
    lock = threading.Lock()
    nxt = [0]
    stop = threading.Event()
    errors: list[BaseException] = []

    def take() -> tuple[int, int] | None:
        with lock:
            if stop.is_set() or nxt[0] >= len(ranges):
                return None
            r = ranges[nxt[0]]
            nxt[0] += 1
            return r

    def work() -> None:
        try:
            while (r := take()) is not None:
                with slots:
                    call(*r)
        except BaseException as exc:  # noqa: BLE001 -- handed to the caller, which raises it
            stop.set()
            errors.append(exc)

    helpers = [threading.Thread(target=work, name=f"passivelink-batch-{j}", daemon=True)
               for j in range(min(n_threads, len(ranges)) - 1)]
    try:
        for t in helpers:
            t.start()
        while (r := take()) is not None:
            with slots:
                call(*r)
    finally:
        stop.set()  # reached with ranges left only by an exception here (e.g. KeyboardInterrupt)
        for t in helpers:
            while t.is_alive():
                try:
                    t.join()
                except KeyboardInterrupt:  # a further Ctrl-C while the others end their range
                    errors.append(KeyboardInterrupt())
    if errors:
        raise errors[0]
