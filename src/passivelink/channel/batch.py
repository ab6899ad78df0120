"""Channel schedules for many runs: the same arrays as engine/prepare.py, built faster.

Two ways, both equal to prepare's arrays bit for bit (tests/test_batch.py, tests/test_pcg64.py):

* In the kernel (`kernel_channel`, `sample_run_channel`): the common random links -- a uniform or
  seed-independent delay with no or Bernoulli loss -- are drawn inside the compiled batch kernel,
  run by run, from the very generators channel/models.link_delays uses (default_rng([seed,
  stream, 0|1]), rebuilt in compiled code by channel/pcg64.py). Nothing per run is prepared in
  Python and nothing per run is stored beyond the run's own buffers.
* Before the kernel (`seeded_delays` + `fill_schedules`): every other model (normal, exponential,
  Gilbert-Elliott, ...) through channel/models.direction_delays in NumPy, one row per seed, and
  deterministic channels once per point; the held sequences of those rows on all threads.

Both end in channel/schedule.fill_held, the one rule for what the receiver holds.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..core.jit import jitable
from ..core.jitcache import configure_cache
from ..scenario import config as cfg
from .models import RANDOM_DELAYS, STREAMS, direction_delays, fixed_direction_delays
from .pcg64 import U32_MASK, fits_words, next_double_state, pcg_seed
from .schedule import fill_held

configure_cache()

# Per direction, the compiled sampler's description of a link (a row of floats; CH_WIDTH wide)
CH_DELAY_KIND, CH_LOW, CH_RANGE, CH_LOSS_KIND, CH_LOSS_P, CH_MAX_DELAY, CH_STREAM, CH_WIDTH = range(8)
DELAY_FIXED, DELAY_UNIFORM = 0.0, 1.0  # fixed: the point's seed-independent delays (a base row)
LOSS_NONE, LOSS_BERNOULLI = 0.0, 1.0
SEED_WORDS_MAX = 4  # a seed below 2^64 is at most two SeedSequence words, + stream + part
RNG_WORK = 8  # uint64 scratch words of pcg_seed


def link_is_random(link: cfg.Link) -> bool:
    """True if the link's packets depend on the seed (random delay or any loss model)."""
    return isinstance(link.delay, RANDOM_DELAYS) or not isinstance(link.loss, cfg.NoLoss)


def channel_is_random(sc: cfg.Scenario) -> bool:
    return link_is_random(sc.channel.forward) or link_is_random(sc.channel.backward)


def seeded_delays(sc: cfg.Scenario, seed: int, n: int, delay_fwd, delay_bwd) -> None:
    """Write the per-packet delays of scenario `sc` run with `seed` into the given rows (length >= n).

    Exactly what prepare(sc with simulation.seed = seed) returns as delay_fwd/delay_bwd.
    """
    delay_fwd[:n] = direction_delays(sc, "forward", seed, n)
    delay_bwd[:n] = direction_delays(sc, "backward", seed, n)


@njit(cache=True, nogil=True)
def fill_schedules(lo, hi, delay_fwd, delay_bwd, dt, ring_n, n_steps, held_fwd, held_bwd):
    """held_*[r, :n_steps[r]] from delay_*[r] for the channel rows r of [lo, hi) (engine/batch.py
    calls it on several threads at once, each on its own rows)."""
    for r in range(lo, hi):
        n = n_steps[r]
        fill_held(delay_fwd[r, :n], dt[r], ring_n[r], held_fwd[r, :n])
        fill_held(delay_bwd[r, :n], dt[r], ring_n[r], held_bwd[r, :n])


def seeded_channel(sc: cfg.Scenario, seed: int, ring_n: int, n: int,
                   held_fwd, held_bwd, delay_fwd, delay_bwd) -> None:
    """All four channel arrays of one run (held sequences included), as prepare gives them."""
    seeded_delays(sc, seed, n, delay_fwd, delay_bwd)
    dt = sc.simulation.dt_s
    fill_held(delay_fwd[:n], dt, ring_n, held_fwd[:n])
    fill_held(delay_bwd[:n], dt, ring_n, held_bwd[:n])


def kernel_link(link: cfg.Link, sc: cfg.Scenario, direction: str) -> np.ndarray | None:
    """The compiled sampler's row for one direction, or None if the link needs NumPy's path."""
    row = np.zeros(CH_WIDTH)
    if isinstance(link.delay, cfg.UniformDelay):
        row[CH_DELAY_KIND] = DELAY_UNIFORM
        row[CH_LOW] = link.delay.low_s
        row[CH_RANGE] = link.delay.high_s - link.delay.low_s  # as Generator.uniform computes it
    elif isinstance(link.delay, RANDOM_DELAYS):
        return None
    else:
        row[CH_DELAY_KIND] = DELAY_FIXED
    if isinstance(link.loss, cfg.BernoulliLoss):
        row[CH_LOSS_KIND] = LOSS_BERNOULLI
        row[CH_LOSS_P] = link.loss.probability
    elif not isinstance(link.loss, cfg.NoLoss):
        return None
    row[CH_MAX_DELAY] = sc.channel.max_delay_s
    row[CH_STREAM] = STREAMS[direction]
    return row


def kernel_channel(sc: cfg.Scenario) -> np.ndarray | None:
    """(2, CH_WIDTH) rows (forward, backward) if this scenario's random channel is drawn in the
    kernel, else None (a deterministic channel is shared per point and needs no drawing)."""
    if not channel_is_random(sc):
        return None
    rows = [kernel_link(getattr(sc.channel, d), sc, d) for d in ("forward", "backward")]
    if rows[0] is None or rows[1] is None:
        return None
    return np.stack(rows)


def kernel_seed_ok(seed: int) -> bool:
    """Seeds the compiled sampler keys exactly as NumPy does (0 <= seed < 2^63, an int64)."""
    return 0 <= seed < 2**63 and fits_words(seed & 0xFFFFFFFF, seed >> 32)


def fixed_rows(sc: cfg.Scenario, n: int, out_fwd, out_bwd) -> None:
    """The seed-independent delays of each direction drawn in the kernel (DELAY_FIXED) into the
    point's base rows (NaN elsewhere; a uniform direction does not read its row)."""
    for direction, out in (("forward", out_fwd), ("backward", out_bwd)):
        if not isinstance(getattr(sc.channel, direction).delay, RANDOM_DELAYS):
            out[:n] = fixed_direction_delays(sc, direction, n)


@jitable
def _key_words(seed, stream, part, words):
    """The entropy words of default_rng([seed, stream, part]) into words; returns their count.

    SeedSequence splits each int into 32-bit words, least significant first (0 is one word).
    """
    s = np.uint64(seed)
    nw = 0
    words[nw] = s & U32_MASK
    nw += 1
    hi = s >> np.uint64(32)
    if hi != np.uint64(0):
        words[nw] = hi
        nw += 1
    words[nw] = np.uint64(stream)
    words[nw + 1] = np.uint64(part)
    return nw + 2


@jitable
def _draw_direction(seed, chan, base, delays, st_d, st_l, work, words):
    """delays[:] = direction_delays of the link described by chan, run with seed (NaN = lost).

    The delay and the loss generators advance in one loop (two independent dependency chains
    instead of one after the other: the LCG's multiply latency is what a draw costs).
    """
    n = delays.shape[0]
    stream = int(chan[CH_STREAM])
    uniform = chan[CH_DELAY_KIND] == DELAY_UNIFORM
    bern = chan[CH_LOSS_KIND] == LOSS_BERNOULLI
    low = chan[CH_LOW]
    span = chan[CH_RANGE]
    p = chan[CH_LOSS_P]
    d_max = chan[CH_MAX_DELAY]
    if uniform:
        nw = _key_words(seed, stream, 0, words)
        pcg_seed(words[:nw], st_d, work)
    if bern:
        nw = _key_words(seed, stream, 1, words)
        pcg_seed(words[:nw], st_l, work)
    dh, dl, di_h, di_l = st_d[0], st_d[1], st_d[2], st_d[3]
    lh, ll, li_h, li_l = st_l[0], st_l[1], st_l[2], st_l[3]
    for k in range(n):
        if uniform:
            dh, dl, u = next_double_state(dh, dl, di_h, di_l)
            d = low + span * u
        else:
            d = base[k]
        if bern:
            lh, ll, u = next_double_state(lh, ll, li_h, li_l)
            if u < p:
                d = math.nan
        if d > d_max:
            d = math.nan
        delays[k] = d


@jitable
def sample_run_channel(seed, chan, base_fwd, base_bwd, dt, ring_n, delay_fwd, delay_bwd, held_fwd, held_bwd,
                       rng_state, work, words):
    """All four channel arrays of one run drawn in compiled code (length = delay_fwd.shape[0]):
    what prepare gives for a scenario whose kernel_channel is chan, run with seed.

    rng_state: (2, 4) uint64, work: 8 uint64, words: 4 uint64 scratch (blocks allocate nothing).
    """
    _draw_direction(seed, chan[0], base_fwd, delay_fwd, rng_state[0], rng_state[1], work, words)
    _draw_direction(seed, chan[1], base_bwd, delay_bwd, rng_state[0], rng_state[1], work, words)
    fill_held(delay_fwd, dt, ring_n, held_fwd)
    fill_held(delay_bwd, dt, ring_n, held_bwd)


@njit(cache=True, nogil=True)
def _sample_run_channel_jit(seed, chan, base_fwd, base_bwd, dt, ring_n, delay_fwd, delay_bwd, held_fwd, held_bwd):
    sample_run_channel(seed, chan, base_fwd, base_bwd, dt, ring_n, delay_fwd, delay_bwd, held_fwd, held_bwd,
                       np.zeros((2, 4), dtype=np.uint64), np.zeros(RNG_WORK, dtype=np.uint64),
                       np.zeros(SEED_WORDS_MAX, dtype=np.uint64))


def kernel_run_channel(sc: cfg.Scenario, seed: int, ring_n: int, n: int):
    """(held_fwd, held_bwd, delay_fwd, delay_bwd) of one run as the batch kernel draws them
    (for the tests and for reading back a run's channel); the scenario must have a kernel_channel."""
    chan = kernel_channel(sc)
    if chan is None or not kernel_seed_ok(seed):
        raise ValueError("kernel_run_channel: this channel or seed is prepared in NumPy")
    base_f, base_b = np.full(n, np.nan), np.full(n, np.nan)
    fixed_rows(sc, n, base_f, base_b)
    df, db = np.empty(n), np.empty(n)
    hf, hb = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    _sample_run_channel_jit(seed, chan, base_f, base_b, sc.simulation.dt_s, ring_n, df, db, hf, hb)
    return hf, hb, df, db


def empty_rows(count: int, n: int):
    """Storage for `count` channel rows of n steps: (held_fwd, held_bwd, delay_fwd, delay_bwd)."""
    return (np.full((count, n), -1, dtype=np.int64), np.full((count, n), -1, dtype=np.int64),
            np.full((count, n), np.nan), np.full((count, n), np.nan))
