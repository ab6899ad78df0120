"""From per-packet delays to what the receiver holds at each step.

Packet k (sent at step k) with delay d arrives at step a_k = k + max(1, ceil(d/dt)): the first
control instant at or after its arrival, and never in the step it was sent (one period of
transport minimum, the same in both directions). The receiver keeps the newest packet by sequence
that has arrived, so at step n it holds max{k : a_k <= n}; a late, older packet is ignored --
as channel/receiver.accept does live.
"""

from __future__ import annotations

import math

import numpy as np


def ring_size(max_delay_s: float, dt: float) -> int:
    """Packets stored in flight per direction: enough for the largest admitted delay."""
    return int(math.ceil(max_delay_s / dt)) + 2


def arrival_steps(delays_s: np.ndarray, dt: float, ring_n: int) -> np.ndarray:
    """Arrival step of each packet; -1 if lost or delayed beyond the ring (dropped)."""
    n = delays_s.shape[0]
    k = np.arange(n)
    ok = np.isfinite(delays_s)
    hops = np.ones(n, dtype=np.int64)
    hops[ok] = np.maximum(1, np.ceil(delays_s[ok] / dt - 1e-9)).astype(np.int64)
    ok &= hops < ring_n - 1
    a = np.where(ok, k + hops, -1)
    return a


def held_sequence(delays_s: np.ndarray, dt: float, ring_n: int) -> np.ndarray:
    """held[n] = newest sequence number arrived by step n (-1 before the first arrival)."""
    n = delays_s.shape[0]
    a = arrival_steps(delays_s, dt, ring_n)
    ok = (a >= 0) & (a < n)
    newest = np.full(n, -1, dtype=np.int64)
    np.maximum.at(newest, a[ok], np.nonzero(ok)[0])
    return np.maximum.accumulate(newest)
