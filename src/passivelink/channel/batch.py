"""Channel schedules for many runs: the same arrays as engine/prepare.py, built faster.

The per-packet delays come from channel/models.direction_delays and the held sequences from
channel/schedule.fill_held -- the same functions prepare uses; `fill_schedules` runs the latter
for a whole chunk on all cores. tests/test_batch.py checks the arrays equal `prepare`'s.
"""

from __future__ import annotations


import numpy as np
from numba import njit, prange

from ..core.jitcache import configure_cache
from ..scenario import config as cfg
from .models import direction_delays
from .schedule import fill_held

configure_cache()

_RANDOM_DELAYS = (cfg.UniformDelay, cfg.NormalDelay, cfg.ExponentialDelay)


def link_is_random(link: cfg.Link) -> bool:
    """True if the link's packets depend on the seed (random delay or any loss model)."""
    return isinstance(link.delay, _RANDOM_DELAYS) or not isinstance(link.loss, cfg.NoLoss)


def channel_is_random(sc: cfg.Scenario) -> bool:
    return link_is_random(sc.channel.forward) or link_is_random(sc.channel.backward)


def seeded_delays(sc: cfg.Scenario, seed: int, n: int, delay_fwd, delay_bwd) -> None:
    """Write the per-packet delays of scenario `sc` run with `seed` into the given rows (length >= n).

    Exactly what prepare(sc with simulation.seed = seed) returns as delay_fwd/delay_bwd.
    """
    delay_fwd[:n] = direction_delays(sc, "forward", seed, n)
    delay_bwd[:n] = direction_delays(sc, "backward", seed, n)


@njit(parallel=True, cache=True, nogil=True)
def fill_schedules(delay_fwd, delay_bwd, dt, ring_n, n_steps, held_fwd, held_bwd):
    """held_*[r, :n_steps[r]] from delay_*[r] for every channel row r, rows in parallel."""
    for r in prange(delay_fwd.shape[0]):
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


def empty_rows(count: int, n: int):
    """Storage for `count` channel rows of n steps: (held_fwd, held_bwd, delay_fwd, delay_bwd)."""
    return (np.full((count, n), -1, dtype=np.int64), np.full((count, n), -1, dtype=np.int64),
            np.full((count, n), np.nan), np.full((count, n), np.nan))
