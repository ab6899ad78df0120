"""Channel schedules for many runs: the same arrays as engine/prepare.py, built faster.

`prepare` computes what each receiver holds with channel/schedule.held_sequence, whose
`np.maximum.at` costs ~0.6 ms per direction for a 20 s run -- more than the delays themselves.
For sweeps of thousands of runs `held_from_delays` computes the identical array in one compiled
pass, and `fill_schedules` does it for a whole chunk on all cores. The per-packet delays still come from channel/models.link_delays (the one definition of the
channel models and their seeding); tests/test_batch.py checks the arrays equal `prepare`'s.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..engine.jitcache import configure_cache
from ..scenario import config as cfg
from .models import link_delays

configure_cache()

# Streams of the two directions, as engine/prepare.py seeds them (np.random.default_rng([seed, stream, k])).
STREAM_FWD = 1
STREAM_BWD = 2

_RANDOM_DELAYS = (cfg.UniformDelay, cfg.NormalDelay, cfg.ExponentialDelay)


@njit(cache=True, nogil=True)
def held_from_delays(delays_s, dt, ring_n, out):
    """Fill out[n] = newest sequence number arrived by step n (-1 before the first arrival).

    Same rule as channel/schedule.arrival_steps + held_sequence: packet k with delay d arrives at
    step k + max(1, ceil(d/dt - 1e-9)); lost (NaN) packets and packets whose hop count reaches
    ring_n - 1 are dropped. The hop count is compared as a float before any integer conversion,
    so absurd delays are dropped rather than overflowing (schedule.py drops them too, later).
    """
    n = delays_s.shape[0]
    for i in range(n):
        out[i] = -1
    for k in range(n):
        d = delays_s[k]
        if not math.isfinite(d):
            continue
        hops = math.ceil(d / dt - 1e-9)
        if hops < 1.0:
            hops = 1.0
        if hops >= ring_n - 1:
            continue
        a = k + int(hops)
        if a < n and k > out[a]:
            out[a] = k
    newest = -1
    for i in range(n):
        if out[i] > newest:
            newest = out[i]
        out[i] = newest


def link_is_random(link: cfg.Link) -> bool:
    """True if the link's packets depend on the seed (random delay or any loss model)."""
    return isinstance(link.delay, _RANDOM_DELAYS) or not isinstance(link.loss, cfg.NoLoss)


def channel_is_random(sc: cfg.Scenario) -> bool:
    return link_is_random(sc.channel.forward) or link_is_random(sc.channel.backward)


def seeded_delays(sc: cfg.Scenario, seed: int, n: int, delay_fwd, delay_bwd) -> None:
    """Write the per-packet delays of scenario `sc` run with `seed` into the given rows (length >= n).

    Exactly what prepare(sc with simulation.seed = seed) returns as delay_fwd/delay_bwd.
    """
    dt = sc.simulation.dt_s
    limit = sc.channel.max_delay_s
    for link, stream, out in ((sc.channel.forward, STREAM_FWD, delay_fwd), (sc.channel.backward, STREAM_BWD, delay_bwd)):
        d = link_delays(link, seed, stream, n, dt)
        # as prepare does: a packet delayed beyond max_delay_s is dropped by the channel (NaN = lost)
        d[d > limit] = np.nan
        out[:n] = d


@njit(parallel=True, cache=True, nogil=True)
def fill_schedules(delay_fwd, delay_bwd, dt, ring_n, n_steps, held_fwd, held_bwd):
    """held_*[r, :n_steps[r]] from delay_*[r] for every channel row r, rows in parallel."""
    for r in prange(delay_fwd.shape[0]):
        n = n_steps[r]
        held_from_delays(delay_fwd[r, :n], dt[r], ring_n[r], held_fwd[r, :n])
        held_from_delays(delay_bwd[r, :n], dt[r], ring_n[r], held_bwd[r, :n])


def seeded_channel(sc: cfg.Scenario, seed: int, ring_n: int, n: int,
                   held_fwd, held_bwd, delay_fwd, delay_bwd) -> None:
    """All four channel arrays of one run (held sequences included), as prepare gives them."""
    seeded_delays(sc, seed, n, delay_fwd, delay_bwd)
    dt = sc.simulation.dt_s
    held_from_delays(delay_fwd[:n], dt, ring_n, held_fwd[:n])
    held_from_delays(delay_bwd[:n], dt, ring_n, held_bwd[:n])


def empty_rows(count: int, n: int):
    """Storage for `count` channel rows of n steps: (held_fwd, held_bwd, delay_fwd, delay_bwd)."""
    return (np.full((count, n), -1, dtype=np.int64), np.full((count, n), -1, dtype=np.int64),
            np.full((count, n), np.nan), np.full((count, n), np.nan))
