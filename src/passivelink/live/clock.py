"""Real-time scheduling to absolute deadlines, and the timing statistics a node reports.

Deadline k is t0 + k dt: the schedule never drifts, whatever a single period costs. `wait_until`
sleeps until `spin_s` before the deadline (the OS wakes us late by tens of microseconds, more under
load) and spins for the rest. On Linux the process's timer slack is set to 1 ns, which brings the
sleep overshoot from ~60 us to ~10 us here; nothing depends on it.
"""

from __future__ import annotations

import ctypes
import os
import sys
import time

import numpy as np

clock = time.monotonic  # CLOCK_MONOTONIC: one clock per machine, shared by its processes/netns


def set_timer_slack(ns: int = 1) -> bool:
    """Linux prctl(PR_SET_TIMERSLACK): shorter sleep overshoot. Returns False where unsupported."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(29, ns, 0, 0, 0) == 0  # PR_SET_TIMERSLACK = 29
    except (OSError, AttributeError):
        return False


def try_realtime(priority: int) -> str:
    """Ask for SCHED_FIFO at `priority` and lock memory. Returns a one-line outcome (never raises).

    Off by default: two spinning SCHED_FIFO nodes on a 2-core machine can starve the proxy.
    """
    if priority <= 0:
        return "normal scheduling"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        msg = f"SCHED_FIFO priority {priority}"
    except (AttributeError, PermissionError, OSError) as exc:
        return f"SCHED_FIFO refused ({type(exc).__name__}); normal scheduling"
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(3) == 0:  # MCL_CURRENT | MCL_FUTURE
            msg += ", memory locked"
    except (OSError, AttributeError):
        pass
    return msg


def wait_until(deadline: float, spin_s: float) -> float:
    """Sleep, then spin, until `deadline` (monotonic seconds). Returns the time we got there."""
    now = clock()
    rest = deadline - now - spin_s
    if rest > 0.0:
        time.sleep(rest)
    now = clock()
    while now < deadline:
        now = clock()
    return now


def start_time_from_unix(start_at_unix: float | None) -> float:
    """Local monotonic time of a wall-clock start instant (None or past: now).

    Wall-clock time is only used for this one rendezvous, so that processes (or NTP-synchronised
    machines) start step 0 together; everything after runs on the monotonic clock.
    """
    now_mono = clock()
    if start_at_unix is None:
        return now_mono
    return max(now_mono, now_mono + (start_at_unix - time.time()))


def summary(values_s: np.ndarray) -> dict:
    """p50 / p99 / max of a sample of durations [s] (NaN-free; empty -> None)."""
    v = np.asarray(values_s, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"p50": None, "p99": None, "max": None}
    return {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)), "max": float(v.max())}


class TimingLog:
    """Per-step timing of one node, preallocated (no allocation inside the loop).

    For every step that ran: wake lateness (woke - deadline), compute time (work done - woke).
    Per stall: an overrun is a wake more than one period after its deadline; the steps whose
    deadlines passed meanwhile are skipped (see node.py for the policy).
    """

    def __init__(self, n_steps: int, dt: float):
        self.dt = dt
        self.late = np.full(n_steps, np.nan)
        self.compute = np.full(n_steps, np.nan)
        self.wake = np.full(n_steps, np.nan)
        self.overruns = 0
        self.skipped = 0
        self.longest_stall_s = 0.0

    def stall(self, late_s: float, skipped: int) -> None:
        self.overruns += 1
        self.skipped += skipped
        self.longest_stall_s = max(self.longest_stall_s, late_s)

    def report(self, rows: int) -> dict:
        ran = np.isfinite(self.wake[:rows])
        steps = np.nonzero(ran)[0]
        wake = self.wake[:rows][ran]
        # Period error: interval between consecutive executed steps minus its nominal length.
        period_err = np.diff(wake) - np.diff(steps) * self.dt if wake.size > 1 else np.zeros(0)
        late = self.late[:rows]
        return {
            "period_s": self.dt,
            "steps": int(rows),
            "steps_run": int(ran.sum()),
            "steps_skipped": int(self.skipped),
            "overruns": int(self.overruns),
            "longest_stall_s": float(max(self.longest_stall_s, np.nanmax(late) if ran.any() else 0.0)),
            "wake_late_s": summary(late),
            "period_error_abs_s": summary(np.abs(period_err)),
            "compute_s": summary(self.compute[:rows]),
            "late_over_half_period": int(np.sum(late[ran] > 0.5 * self.dt)),
        }
