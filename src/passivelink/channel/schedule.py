"""From per-packet delays to what the receiver holds at each step.

Packet k (sent at step k) with delay d arrives at step a_k = k + max(1, ceil(d/dt)): the first
control instant at or after its arrival, and never in the step it was sent (one period of
transport minimum, the same in both directions). The receiver keeps the newest packet by sequence
that has arrived, so at step n it holds max{k : a_k <= n}; a late, older packet is ignored --
as channel/receiver.accept does live. `arrival_step` is the one definition of that rule;
`held_push` applies it packet by packet and `fill_held` to a whole run (compiled for prepare and for the batch engine alike; interpreted
for a short run in a process without Numba, see held_sequence).
"""

from __future__ import annotations

import math
import sys

import numpy as np

from ..core.jit import jitable
from ..scenario.config import ring_size  # noqa: F401  (defined with the scenario's buffer bound)


@jitable
def arrival_step(k, d, dt, ring_n):
    """Arrival step of packet k with delay d [s]; -1 if lost (NaN) or delayed beyond the ring.

    The hop count is compared as a float before the integer conversion, so absurd delays are
    dropped instead of overflowing (compiled, math.ceil returns an int64: ceil(1e303) wrapped to
    a negative count and the packet arrived the next step; tests/test_engine_auto.py).
    """
    if not math.isfinite(d):
        return -1
    q = d * (1.0 / dt) - 1e-9  # 1/dt: the compiler hoists it out of a loop over packets
    if q >= ring_n - 1:
        return -1
    hops = math.ceil(q)
    if hops < 1.0:
        hops = 1.0
    if hops >= ring_n - 1:
        return -1
    return k + int(hops)


@jitable
def held_lead(ring_n):
    """How far ahead of its send step a packet can arrive: a_k <= k + held_lead(ring_n) (hops stay
    below ring_n - 1; with ring_n <= 2 no packet arrives at all)."""
    return ring_n - 2 if ring_n > 2 else 0


@jitable
def held_begin(out, ring_n):
    """Start the held sequence out of a run, packet by packet (held_push); returns the state (the
    newest sequence number held so far: -1). Marks the steps no packet has been applied to yet."""
    for i in range(min(out.shape[0], held_lead(ring_n))):
        out[i] = -1
    return -1


@jitable
def held_push(k, d, dt, ring_n, out, newest):
    """Apply packet k (delay d [s]) to the held sequence out, packets 0 .. k - 1 applied before
    (newest: the state they returned); returns the new state. Afterwards out[k] is final:
    out[k] = newest sequence number arrived by step k (-1 before the first arrival).

    One pass per packet instead of three over the run (mark every step empty, scatter each packet
    to its arrival step, running max): packet k arrives at a_k in (k, k + lead], so step k has
    received every packet that can reach it once packets < k are applied, and step k + lead, the
    last one packet k can reach, is reached by no earlier packet -- it is marked empty here, just
    before. k ascends, so the last packet written to a step is the newest arriving there: no need
    to read out[a] first (that load, waiting on the previous store, was half the old pass's cost).
    """
    n = out.shape[0]
    m = k + held_lead(ring_n)
    if m < n:
        out[m] = -1
    a = arrival_step(k, d, dt, ring_n)
    if 0 <= a < n:
        out[a] = k
    newest = max(newest, out[k])
    out[k] = newest
    return newest


@jitable
def fill_held(delays_s, dt, ring_n, out):
    """out[n] = newest sequence number arrived by step n (-1 before the first arrival): held_push
    over every packet of the run."""
    newest = held_begin(out, ring_n)
    for k in range(delays_s.shape[0]):
        newest = held_push(k, delays_s[k], dt, ring_n, out, newest)


# Up to this many packets, held_sequence interprets fill_held when Numba is not loaded yet: ~2 us
# per packet interpreted, against ~0.5 s to import Numba and load the compiled pass (the
# interpreted engine needs no Numba at all, engine/choice.py).
INTERPRET_HELD_MAX_STEPS = 100_000
_FILL_HELD_JIT: list = []


def fill_held_jit():
    """fill_held compiled (cached on disk), made on first use."""
    if not _FILL_HELD_JIT:
        from numba import njit  # lazy: Numba (~0.5 s), only when the pass is worth compiling

        from ..core.jitcache import configure_cache

        configure_cache()
        _FILL_HELD_JIT.append(njit(cache=True, nogil=True)(fill_held))
    return _FILL_HELD_JIT[0]


def arrival_steps(delays_s: np.ndarray, dt: float, ring_n: int) -> np.ndarray:
    """Arrival step of each packet (-1: lost or dropped)."""
    return np.array([arrival_step(k, float(d), dt, ring_n) for k, d in enumerate(delays_s)], dtype=np.int64)


def held_sequence(delays_s: np.ndarray, dt: float, ring_n: int, compiled: bool | None = None) -> np.ndarray:
    """held[n] = newest sequence number arrived by step n (-1 before the first arrival).

    compiled=None: the compiled pass if Numba is loaded already or the run is longer than
    INTERPRET_HELD_MAX_STEPS, else fill_held interpreted (the same function; integers, so the same
    result: tests/test_channel.py)."""
    out = np.empty(delays_s.shape[0], dtype=np.int64)
    delays = np.ascontiguousarray(delays_s, dtype=np.float64)
    if compiled is None:
        compiled = "numba" in sys.modules or delays.shape[0] > INTERPRET_HELD_MAX_STEPS
    (fill_held_jit() if compiled else fill_held)(delays, float(dt), int(ring_n), out)
    return out
