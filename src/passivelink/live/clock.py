"""Real-time scheduling to absolute deadlines, and the timing statistics a node reports.

Deadline k is t0 + k dt: the schedule never drifts, whatever a single period costs. `wait_until`
sleeps until `spin_s` before the deadline (the OS wakes us late by tens of microseconds, more under
load) and spins for the rest. On Linux the process's timer slack is set to 1 ns, which brings the
sleep overshoot from ~60 us to ~10 us here; nothing depends on it.
"""

from __future__ import annotations

import ctypes
import math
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


class Quantiles:
    """p50 / p99 / max of a stream of non-negative durations [s] in constant memory.

    A histogram on log-spaced bins from 100 ns to 1000 s (1.2 % wide); a quantile is reported as the
    upper edge of the bin it falls in (never below the exact value, at most 1.2 % above it, or
    100 ns for values below that); the maximum is exact. A node logs ~3.6 million periods an hour:
    keeping every value (what this replaced) grew 24 bytes a period."""

    EDGES = np.geomspace(1e-7, 1e3, 2001)

    def __init__(self):
        self.counts = np.zeros(self.EDGES.size + 1, dtype=np.int64)
        self.n = 0
        self.max = -math.inf

    def add(self, v: float) -> None:
        if v != v:
            return
        # the bin i with EDGES[i - 1] < v <= EDGES[i] (EDGES[i] = 10^(-7 + i / 200)), without numpy per call
        i = 0 if v <= 1e-7 else min(self.EDGES.size, math.ceil((math.log10(v) + 7.0) * 200.0 - 1e-9))
        if i < self.EDGES.size and self.EDGES[i] < v:  # rounding of log10 / geomspace: never report below v
            i += 1
        self.counts[i] += 1
        self.n += 1
        if v > self.max:
            self.max = v

    def summary(self) -> dict:
        if self.n == 0:
            return {"p50": None, "p99": None, "max": None}
        cum = np.cumsum(self.counts)

        def q(p):
            i = int(np.searchsorted(cum, p * self.n, side="left"))
            if i >= self.EDGES.size:  # beyond the last edge (a stall over 1000 s): the maximum bounds it
                return float(self.max)
            return float(min(self.EDGES[i], self.max))

        return {"p50": q(0.5), "p99": q(0.99), "max": float(self.max)}


class TimingLog:
    """Per-step timing of one node in constant memory (Quantiles), whatever the run's length.

    For every step that ran: wake lateness (woke - deadline), compute time (work done - woke), and
    the period error between consecutive executed steps. Per stall: an overrun is a wake more than
    one period after its deadline; the steps whose deadlines passed meanwhile are skipped (see
    node.py for the policy).
    """

    def __init__(self, n_steps: int, dt: float):
        self.dt = dt
        self.late = Quantiles()
        self.compute = Quantiles()
        self.period_err = Quantiles()
        self.steps_run = 0
        self.late_over_half = 0
        self._prev = None  # (step, wake) of the previous executed step
        self.overruns = 0
        self.skipped = 0
        self.longest_stall_s = 0.0

    def ran(self, n: int, wake: float, late_s: float) -> None:
        self.steps_run += 1
        self.late.add(late_s)
        if late_s > 0.5 * self.dt:
            self.late_over_half += 1
        if self._prev is not None:
            k, w = self._prev
            self.period_err.add(abs((wake - w) - (n - k) * self.dt))
        self._prev = (n, wake)

    def computed(self, seconds: float) -> None:
        self.compute.add(seconds)

    def stall(self, late_s: float, skipped: int) -> None:
        self.overruns += 1
        self.skipped += skipped
        self.longest_stall_s = max(self.longest_stall_s, late_s)

    def report(self, rows: int) -> dict:
        late = self.late.summary()
        return {
            "period_s": self.dt,
            "steps": int(rows),
            "steps_run": int(self.steps_run),
            "steps_skipped": int(self.skipped),
            "overruns": int(self.overruns),
            "longest_stall_s": float(max(self.longest_stall_s, late["max"] or 0.0)),
            "wake_late_s": late,
            "period_error_abs_s": self.period_err.summary(),
            "compute_s": self.compute.summary(),
            "late_over_half_period": int(self.late_over_half),
        }
