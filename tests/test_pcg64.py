"""channel/pcg64.py is NumPy's default_rng (SeedSequence -> PCG64 -> doubles), bit for bit.

Oracle: NumPy itself, over random entropy words (hypothesis). Tolerance: none.
"""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from passivelink.channel import pcg64 as P

WORD = st.integers(0, 2**32 - 1)


@njit(cache=True)
def _pool(words):
    pool = np.zeros(4, dtype=np.uint64)
    P.seed_pool(words, pool)
    return pool


@njit(cache=True)
def _seeded(words, n):
    st = np.zeros(4, dtype=np.uint64)
    P.pcg_seed(words, st, np.zeros(8, dtype=np.uint64))
    out = np.empty(n)
    s_hi, s_lo = st[0], st[1]
    for k in range(n):
        s_hi, s_lo, out[k] = P.next_double_state(s_hi, s_lo, st[2], st[3])
    return st, out


@njit(cache=True)
def _array_draws(words, n):
    st = np.zeros(4, dtype=np.uint64)
    P.pcg_seed(words, st, np.zeros(8, dtype=np.uint64))
    out = np.empty(n)
    for k in range(n):
        out[k] = P.next_double(st)
    return out


@settings(max_examples=150)
@given(st.lists(WORD, min_size=1, max_size=7), st.integers(1, 300))
def test_seed_pool_state_and_draws_are_numpys(words, n):
    w = np.array(words, dtype=np.uint64)
    ss = np.random.SeedSequence(words)
    assert np.array_equal(_pool(w), ss.pool.astype(np.uint64))
    gen = np.random.default_rng(words)
    state = gen.bit_generator.state["state"]
    st_, got = _seeded(w, n)
    assert (int(st_[0]) << 64 | int(st_[1])) == state["state"]
    assert (int(st_[2]) << 64 | int(st_[3])) == state["inc"]
    expected = gen.random(n)
    assert np.array_equal(got, expected)
    assert np.array_equal(_array_draws(w, n), expected)


def test_fits_words():
    assert P.fits_words(0, 2**32 - 1) and not P.fits_words(2**32) and not P.fits_words(-1)


U64 = st.integers(0, 2**64 - 1)


@njit(cache=True)
def _lcg128_compiled(s_hi, s_lo, inc_hi, inc_lo):
    return P.lcg128(s_hi, s_lo, inc_hi, inc_lo)


@settings(max_examples=300)
@given(U64, U64, U64, U64)
def test_lcg128_compiled_and_interpreted_are_the_128_bit_multiply_add(s_hi, s_lo, inc_hi, inc_lo):
    """lcg128 has two forms (core/jit.jitable_compiled_by): the interpreter's 32-bit products and
    the compiled i128 instructions. Oracle: Python's integers, mod 2^128."""
    exact = (((s_hi << 64) | s_lo) * P.MULTIPLIER_128 + ((inc_hi << 64) | inc_lo)) % 2**128
    want = (exact >> 64, exact & (2**64 - 1))
    args = [np.uint64(w) for w in (s_hi, s_lo, inc_hi, inc_lo)]
    assert tuple(int(w) for w in _lcg128_compiled(*args)) == want
    with np.errstate(over="ignore"):  # NumPy scalars warn on the wrap-around the algorithm relies on
        assert tuple(int(w) for w in P.lcg128(*args)) == want
