"""engine/period.ring_slot is seq % ring_n (Python's modulo) for every packet a step can hold.

Oracle: Python's % on ints. Invariant by hypothesis over steps, ring sizes and any sequence
number up to the step (a held packet is never newer than the step; -1 = none yet), compiled and
interpreted. Tolerance: none (integers).
"""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from passivelink.core.jitcache import configure_cache
from passivelink.engine.period import ring_slot

configure_cache()


@njit(cache=True)
def _slots(seqs, n, ring_n):
    out = np.empty(seqs.shape[0], dtype=np.int64)
    slot = n % ring_n
    for i in range(seqs.shape[0]):
        out[i] = ring_slot(seqs[i], n, slot, ring_n)
    return out


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 10**7), st.integers(1, 5000), st.data())
def test_ring_slot_is_the_modulo(n, ring_n, data):
    # packets from none (-1) to the step itself, the recent ones (the usual case) and old ones
    seqs = data.draw(st.lists(st.one_of(st.integers(-1, n), st.integers(max(-1, n - ring_n - 2), n)),
                              min_size=1, max_size=50))
    seqs = seqs + [-1, n, max(-1, n - ring_n), max(-1, n - ring_n + 1), max(-1, n - ring_n - 1)]
    expected = [s % ring_n for s in seqs]
    assert [ring_slot(s, n, n % ring_n, ring_n) for s in seqs] == expected
    assert _slots(np.array(seqs, dtype=np.int64), n, ring_n).tolist() == expected
