"""NumPy's default generator, compiled: SeedSequence -> PCG64 -> doubles, bit for bit.

channel/models.link_delays draws a run's packets from `np.random.default_rng([seed, stream, part])`
(a SeedSequence of those words feeding a PCG64). Building those generators and drawing from them
in Python costs ~0.5 ms per run, more than the batch kernel spends on some runs, so the batch
engine draws the same numbers inside its compiled loop with the functions below. They follow
NumPy's published algorithms exactly (numpy/random/bit_generator.pyx: SeedSequence's hash-mix of
the entropy words into a 4-word pool and `generate_state`; numpy/random/src/pcg64: PCG64's
128-bit LCG with the XSL-RR output, seeded by `pcg64_set_seed`; `next_double` = top 53 bits / 2^53),
so `uniform(low, high)` = low + (high - low) u and `random()` = u are the values NumPy returns.
tests/test_pcg64.py checks pool, state and draws against NumPy over random seeds.

Only non-negative entropy words below 2^32 are supported (a seed up to 2^32 - 1, the stream and
part words); `fits_words` says whether a key qualifies, and callers fall back to NumPy if not.

All arithmetic is on np.uint64 / np.uint32 (NumPy and Numba both wrap modulo 2^64 there; a Python
int mixed into uint64 maths would turn it into float64 in Numba, hence the typed constants).
"""

from __future__ import annotations

import numpy as np

from ..core.jit import jitable, jitable_compiled_by

U32_MASK = np.uint64(0xFFFFFFFF)
_S16 = np.uint64(16)
_S32 = np.uint64(32)
# SeedSequence constants (bit_generator.pyx)
INIT_A = np.uint64(0x43B0D7E5)
MULT_A = np.uint64(0x931E8875)
INIT_B = np.uint64(0x8B51F9DD)
MULT_B = np.uint64(0x58F38DED)
MIX_MULT_L = np.uint64(0xCA01F9DD)
MIX_MULT_R = np.uint64(0x4973F715)
POOL_SIZE = 4
# PCG64: PCG_DEFAULT_MULTIPLIER_128 = 2549297995355413924 * 2^64 + 4865540595714422341
MUL_HI = np.uint64(2549297995355413924)
MUL_LO = np.uint64(4865540595714422341)
_ONE = np.uint64(1)
_S11 = np.uint64(11)
_S58 = np.uint64(58)
_S63 = np.uint64(63)
_S64 = np.uint64(64)
_TWO_M53 = 1.0 / 9007199254740992.0
MULTIPLIER_128 = (int(MUL_HI) << 64) | int(MUL_LO)


def fits_words(*words: int) -> bool:
    """True if each entropy word is an int in [0, 2^32) (one SeedSequence word each)."""
    return all(0 <= int(w) < 2**32 for w in words)


@jitable
def _hashmix(value, hash_const):
    """SeedSequence's hashmix: (mixed value, next hash constant), both 32-bit in a uint64."""
    value = (value ^ hash_const) & U32_MASK
    hash_const = (hash_const * MULT_A) & U32_MASK
    value = (value * hash_const) & U32_MASK
    value ^= value >> _S16
    return value, hash_const


@jitable
def _mix(x, y):
    result = (MIX_MULT_L * x - MIX_MULT_R * y) & U32_MASK
    return result ^ (result >> _S16)


@jitable
def seed_pool(words, pool):
    """SeedSequence(words).pool into pool[0:4] (uint64 holding 32-bit words); len(words) >= 1."""
    n = words.shape[0]
    hc = INIT_A
    for i in range(POOL_SIZE):
        w = words[i] if i < n else np.uint64(0)
        pool[i], hc = _hashmix(w, hc)
    for i_src in range(POOL_SIZE):
        for i_dst in range(POOL_SIZE):
            if i_src != i_dst:
                h, hc = _hashmix(pool[i_src], hc)
                pool[i_dst] = _mix(pool[i_dst], h)
    for i_src in range(POOL_SIZE, n):
        for i_dst in range(POOL_SIZE):
            h, hc = _hashmix(words[i_src], hc)
            pool[i_dst] = _mix(pool[i_dst], h)


@jitable
def generate_state64(pool, out):
    """SeedSequence.generate_state(out.shape[0], np.uint64) from its pool, into out."""
    hc = INIT_B
    for i in range(out.shape[0]):
        word = np.uint64(0)
        for half in range(2):  # two 32-bit words per uint64, low word first (little-endian view)
            v = (pool[(2 * i + half) % POOL_SIZE] ^ hc) & U32_MASK
            hc = (hc * MULT_B) & U32_MASK
            v = (v * hc) & U32_MASK
            v ^= v >> _S16
            word |= v << (_S32 * np.uint64(half))
        out[i] = word


def _mulhi64(a, b):
    """High 64 bits of the 128-bit product a * b (uint64), from four 32 x 32-bit products (what the
    interpreter's lcg128 runs)."""
    a_lo = a & U32_MASK
    a_hi = a >> _S32
    b_lo = b & U32_MASK
    b_hi = b >> _S32
    lo_lo = a_lo * b_lo
    hi_lo = a_hi * b_lo
    lo_hi = a_lo * b_hi
    hi_hi = a_hi * b_hi
    cross = (lo_lo >> _S32) + (hi_lo & U32_MASK) + lo_hi
    return hi_hi + (hi_lo >> _S32) + (cross >> _S32)


def _lcg128_native():
    """The compiled lcg128: (state * MULTIPLIER_128 + inc) mod 2^128 on LLVM's i128 (a numba
    intrinsic, built at registration, when Numba is imported)."""
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic

    u64 = types.uint64

    @intrinsic
    def lcg128_i128(typingctx, s_hi, s_lo, inc_hi, inc_lo):
        if not all(a == u64 for a in (s_hi, s_lo, inc_hi, inc_lo)):
            return None  # the callers' typed constants keep every word uint64
        sig = types.UniTuple(u64, 2)(u64, u64, u64, u64)

        def codegen(context, builder, signature, args):
            i64, i128 = ir.IntType(64), ir.IntType(128)
            w64 = ir.Constant(i128, 64)

            def join(hi, lo):
                return builder.or_(builder.shl(builder.zext(hi, i128), w64), builder.zext(lo, i128))

            nxt = builder.add(builder.mul(join(args[0], args[1]), ir.Constant(i128, MULTIPLIER_128)),
                              join(args[2], args[3]))
            return context.make_tuple(builder, signature.return_type,
                                      (builder.trunc(builder.lshr(nxt, w64), i64), builder.trunc(nxt, i64)))

        return sig, codegen

    def lcg128_compiled(s_hi, s_lo, inc_hi, inc_lo):
        return lcg128_i128(s_hi, s_lo, inc_hi, inc_lo)

    return lcg128_compiled


@jitable_compiled_by(_lcg128_native)
def lcg128(s_hi, s_lo, inc_hi, inc_lo):
    """PCG64's LCG step, (state * MULTIPLIER_128 + inc) mod 2^128, on 128-bit numbers as (hi, lo)
    uint64 halves: (new hi, new lo). The interpreter runs this body; compiled callers get
    _lcg128_native's three i128 instructions (x86-64: one widening mul, two imuls), not the
    high half of a product from four 32-bit ones. tests/test_pcg64.py compares both with NumPy."""
    lo = s_lo * MUL_LO
    hi = _mulhi64(s_lo, MUL_LO) + s_hi * MUL_LO + s_lo * MUL_HI
    n_lo = lo + inc_lo
    n_hi = hi + inc_hi + (_ONE if n_lo < lo else np.uint64(0))
    return n_hi, n_lo


@jitable
def pcg_step(st):
    """One LCG step of the state st = [state_hi, state_lo, inc_hi, inc_lo] (in place)."""
    st[0], st[1] = lcg128(st[0], st[1], st[2], st[3])


@jitable
def pcg_seed(words, st, work):
    """st = the PCG64 state of np.random.default_rng(list(words)) (words: uint64 array of 32-bit
    values; work: 8 uint64 of scratch, as the blocks allocate nothing)."""
    pool = work[:POOL_SIZE]
    seed_pool(words, pool)
    val = work[POOL_SIZE:POOL_SIZE + 4]
    generate_state64(pool, val)
    # pcg64_set_seed: initstate = (val[0] << 64) | val[1], initseq = (val[2] << 64) | val[3];
    # inc = (initseq << 1) | 1; state = 0; step; state += initstate; step
    st[2] = (val[2] << _ONE) | (val[3] >> _S63)
    st[3] = (val[3] << _ONE) | _ONE
    st[0] = np.uint64(0)
    st[1] = np.uint64(0)
    pcg_step(st)
    lo = st[1] + val[1]
    carry = _ONE if lo < st[1] else np.uint64(0)
    st[0] = st[0] + val[0] + carry
    st[1] = lo
    pcg_step(st)


@jitable
def next_uint64(st):
    """PCG64's next 64-bit output (XSL-RR of the stepped state)."""
    pcg_step(st)
    hi = st[0]
    v = hi ^ st[1]
    rot = hi >> _S58
    return (v >> rot) | (v << ((_S64 - rot) & _S63))


@jitable
def next_double(st):
    """Generator.random(): a double in [0, 1) from the top 53 bits."""
    return np.float64(next_uint64(st) >> _S11) * _TWO_M53


@jitable
def next_double_state(s_hi, s_lo, inc_hi, inc_lo):
    """next_double with the state in scalars: (new s_hi, new s_lo, the double).

    What a sampling loop calls, so that the state stays in registers (an array state would be
    stored and reloaded at every draw: the compiler cannot prove the output does not alias it).
    """
    n_hi, n_lo = lcg128(s_hi, s_lo, inc_hi, inc_lo)
    v = n_hi ^ n_lo
    rot = n_hi >> _S58
    v = (v >> rot) | (v << ((_S64 - rot) & _S63))
    return n_hi, n_lo, np.float64(v >> _S11) * _TWO_M53
