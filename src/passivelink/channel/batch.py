"""Channel schedules for many runs: the same arrays as engine/prepare.py, built faster.

Two ways, both equal to prepare's arrays bit for bit (tests/test_batch.py, tests/test_pcg64.py):

* In the kernel (`kernel_channel`, `sample_run_channel`): the common random links -- a uniform or
  seed-independent delay with no or Bernoulli loss -- are drawn inside the compiled batch kernel,
  run by run, from the very generators channel/models.link_delays uses (default_rng([seed,
  stream, 0|1]), rebuilt in compiled code by channel/pcg64.py), both directions in one pass.
  Nothing per run is prepared in Python and nothing per run is stored beyond the run's own buffers.
* Before the kernel (`seeded_delays` + `fill_schedules`): every other model (normal, exponential,
  Gilbert-Elliott, ...) through channel/models.direction_delays in NumPy, one row per seed, and
  deterministic channels once per point; the held sequences of those rows on all threads.

Both end in channel/schedule.held_push (fill_held: it over a whole run), the one rule for what the
receiver holds.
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
from .schedule import fill_held, held_begin, held_push

configure_cache()

# Per direction, the compiled sampler's description of a link (a row of floats; CH_WIDTH wide)
CH_DELAY_KIND, CH_LOW, CH_RANGE, CH_LOSS_KIND, CH_LOSS_P, CH_MAX_DELAY, CH_STREAM, CH_WIDTH = range(8)
DELAY_FIXED, DELAY_UNIFORM = 0.0, 1.0  # fixed: the point's seed-independent delays (a base row)
LOSS_NONE, LOSS_BERNOULLI = 0.0, 1.0
SEED_WORDS_MAX = 4  # a seed below 2^64 is at most two SeedSequence words, + stream + part
RNG_WORK = 8  # uint64 scratch words of pcg_seed
RNG_LINKS = 4  # generators of a run: (delay, loss) x (forward, backward), 4 uint64 of state each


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
def _seed_link(seed, chan, st_d, st_l, work, words):
    """Seed the delay (st_d) and loss (st_l) generators of the link described by chan, as
    channel/models.link_delays does: default_rng([seed, stream, 0]) and ([seed, stream, 1])."""
    stream = int(chan[CH_STREAM])
    if chan[CH_DELAY_KIND] == DELAY_UNIFORM:
        nw = _key_words(seed, stream, 0, words)
        pcg_seed(words[:nw], st_d, work)
    if chan[CH_LOSS_KIND] == LOSS_BERNOULLI:
        nw = _key_words(seed, stream, 1, words)
        pcg_seed(words[:nw], st_l, work)


@jitable
def _packet_delay(k, uniform, low, span, base, bern, p, d_max, dh, dl, di_h, di_l, lh, ll, li_h, li_l):
    """The delay [s] of a link's packet k (NaN = lost) and its two generators' new states:
    (dh, dl, lh, ll, d). base: the seed-independent delays (read only if the delay is not uniform:
    the row is empty then)."""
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
    return dh, dl, lh, ll, d


@jitable
def _draw_packets(uni_f, bern_f, uni_b, bern_b, low_f, span_f, p_f, max_f, low_b, span_b, p_b, max_b,
                  base_fwd, base_bwd, dt, ring_n, delay_fwd, delay_bwd, held_fwd, held_bwd, rng_state, store_delays):
    """sample_run_channel's pass over the packets, from the seeded generators in rng_state. Called
    with literal flags for the common links (uniform delay, Bernoulli loss both ways): inlined, the
    compiler then drops the four flag tests from the loop."""
    n = delay_fwd.shape[0]
    fdh, fdl, fdi_h, fdi_l = rng_state[0, 0], rng_state[0, 1], rng_state[0, 2], rng_state[0, 3]
    flh, fll, fli_h, fli_l = rng_state[1, 0], rng_state[1, 1], rng_state[1, 2], rng_state[1, 3]
    bdh, bdl, bdi_h, bdi_l = rng_state[2, 0], rng_state[2, 1], rng_state[2, 2], rng_state[2, 3]
    blh, bll, bli_h, bli_l = rng_state[3, 0], rng_state[3, 1], rng_state[3, 2], rng_state[3, 3]
    newest_f = held_begin(held_fwd, ring_n)
    newest_b = held_begin(held_bwd, ring_n)
    for k in range(n):
        fdh, fdl, flh, fll, d_f = _packet_delay(k, uni_f, low_f, span_f, base_fwd, bern_f, p_f, max_f,
                                                fdh, fdl, fdi_h, fdi_l, flh, fll, fli_h, fli_l)
        bdh, bdl, blh, bll, d_b = _packet_delay(k, uni_b, low_b, span_b, base_bwd, bern_b, p_b, max_b,
                                                bdh, bdl, bdi_h, bdi_l, blh, bll, bli_h, bli_l)
        if store_delays:
            delay_fwd[k] = d_f
            delay_bwd[k] = d_b
        newest_f = held_push(k, d_f, dt, ring_n, held_fwd, newest_f)
        newest_b = held_push(k, d_b, dt, ring_n, held_bwd, newest_b)


@jitable
def sample_run_channel(seed, chan, base_fwd, base_bwd, dt, ring_n, delay_fwd, delay_bwd, held_fwd, held_bwd,
                       rng_state, work, words, store_delays):
    """All four channel arrays of one run drawn in compiled code (length = delay_fwd.shape[0]):
    what prepare gives for a scenario whose kernel_channel is chan, run with seed -- the delays
    of channel/models.direction_delays and the held sequences of channel/schedule.fill_held.

    One pass over the packets: both directions' delay and loss generators advance together
    (four independent dependency chains: the LCG's multiply latency is what a draw costs) and
    each packet goes into its direction's held sequence as it is drawn (schedule.held_push), so
    each array is written once, in order.
    rng_state: (4, 4) uint64, work: 8 uint64, words: 4 uint64 scratch (blocks allocate nothing).
    store_delays: False leaves delay_fwd/delay_bwd as they were (a run whose rows do not record the
    delays, engine/period.py rows="metrics", needs only the held sequences).
    """
    cf = chan[0]
    cb = chan[1]
    _seed_link(seed, cf, rng_state[0], rng_state[1], work, words)
    _seed_link(seed, cb, rng_state[2], rng_state[3], work, words)
    uni_f = cf[CH_DELAY_KIND] == DELAY_UNIFORM
    bern_f = cf[CH_LOSS_KIND] == LOSS_BERNOULLI
    low_f, span_f, p_f, max_f = cf[CH_LOW], cf[CH_RANGE], cf[CH_LOSS_P], cf[CH_MAX_DELAY]
    uni_b = cb[CH_DELAY_KIND] == DELAY_UNIFORM
    bern_b = cb[CH_LOSS_KIND] == LOSS_BERNOULLI
    low_b, span_b, p_b, max_b = cb[CH_LOW], cb[CH_RANGE], cb[CH_LOSS_P], cb[CH_MAX_DELAY]
    if uni_f and bern_f and uni_b and bern_b:  # the common links: flags the compiler sees as constants
        _draw_packets(True, True, True, True, low_f, span_f, p_f, max_f, low_b, span_b, p_b, max_b,
                      base_fwd, base_bwd, dt, ring_n, delay_fwd, delay_bwd, held_fwd, held_bwd, rng_state, store_delays)
    else:
        _draw_packets(uni_f, bern_f, uni_b, bern_b, low_f, span_f, p_f, max_f, low_b, span_b, p_b, max_b,
                      base_fwd, base_bwd, dt, ring_n, delay_fwd, delay_bwd, held_fwd, held_bwd, rng_state, store_delays)


@njit(cache=True, nogil=True)
def _sample_run_channel_jit(seed, chan, base_fwd, base_bwd, dt, ring_n, delay_fwd, delay_bwd, held_fwd, held_bwd):
    sample_run_channel(seed, chan, base_fwd, base_bwd, dt, ring_n, delay_fwd, delay_bwd, held_fwd, held_bwd,
                       np.zeros((RNG_LINKS, 4), dtype=np.uint64), np.zeros(RNG_WORK, dtype=np.uint64),
                       np.zeros(SEED_WORDS_MAX, dtype=np.uint64), True)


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
