"""channel/schedule.held_push: the held sequence packet by packet equals the whole-run rule.

Oracle: an independent NumPy construction of the rule of channel/schedule.py (arrival
a_k = k + max(1, ceil(d/dt)), dropped when lost or when the hop count reaches ring_n - 1; held =
running max of the newest arrival per step). Invariants by hypothesis: fill_held (held_push over
a run) equals it, compiled and interpreted, for every ring size including the degenerate ones;
after packets 0..k are pushed, steps 0..k are final (what the batch kernel's one-pass draw relies
on). Tolerance: none (integers).
"""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from passivelink.channel.schedule import fill_held, fill_held_jit, held_begin, held_push

DELAYS = st.lists(st.one_of(st.floats(0.0, 0.05), st.just(math.nan), st.floats(0.05, 1e6), st.just(math.inf)),
                  min_size=1, max_size=300)


def oracle(d, dt, ring_n):
    """held[n] of delays d built independently of channel/schedule: each packet's arrival step, the
    newest arrival per step, then its running maximum (NumPy, vectorised)."""
    n = d.shape[0]
    k = np.arange(n)
    hops = np.maximum(1.0, np.ceil(np.where(np.isfinite(d), d, 0.0) / dt - 1e-9))
    ok = np.isfinite(d) & (hops < ring_n - 1)
    a = k + np.where(ok, hops, 0).astype(np.int64)
    ok &= a < n
    newest = np.full(n, -1, dtype=np.int64)
    np.maximum.at(newest, a[ok], k[ok])
    return np.maximum.accumulate(newest)


@settings(max_examples=80, deadline=None)
@given(DELAYS, st.sampled_from([0.001, 0.0005, 0.002]), st.integers(1, 60))
def test_fill_held_equals_the_oracle_compiled_and_interpreted(delays, dt, ring_n):
    d = np.array(delays)
    expected = oracle(d, dt, ring_n)
    for fill in (fill_held, fill_held_jit()):
        out = np.full(d.shape[0], 12345, dtype=np.int64)  # stale contents must not leak through
        fill(d, dt, ring_n, out)
        assert np.array_equal(out, expected)


@settings(max_examples=40, deadline=None)
@given(DELAYS, st.sampled_from([0.001, 0.002]), st.integers(1, 40))
def test_pushed_steps_are_final(delays, dt, ring_n):
    d = np.array(delays)
    expected = oracle(d, dt, ring_n)
    out = np.full(d.shape[0], 777, dtype=np.int64)
    newest = held_begin(out, ring_n)
    for k in range(d.shape[0]):
        newest = held_push(k, float(d[k]), dt, ring_n, out, newest)
        assert np.array_equal(out[:k + 1], expected[:k + 1])
        assert newest == expected[k]
