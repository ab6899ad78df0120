"""Compile ahead: fill Numba's on-disk cache so the first `run`, `sweep` or live node does not compile.

The compiled functions are cached per source version (core/jitcache.py); an empty cache makes the
first run of each controller compile its loop (seconds per controller, docs/benchmarks.md). A
warm-up runs each requested engine once on a tiny scenario -- with the very argument types the
commands use, so what it caches is what they load -- or, for the live halves, compiles their one
signature. What is already cached is only loaded (fast); the report says how long each took.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import Callable

PARTS = ("run", "batch", "live")  # the single-run compiled loop, the batch kernel, the live node's halves


@dataclass(frozen=True)
class Warmed:
    part: str
    controller: str
    seconds: float


def _tiny_scenario():
    from ..scenario.loader import load_scenario

    # a random channel (uniform delay, Bernoulli loss) so the batch kernel's channel sampler is the
    # path compiled; 10 control periods
    return load_scenario("random-delay-loss", ["simulation.duration_s=0.01"])


def warm_up(controllers: list[str], parts: tuple[str, ...] = PARTS,
            progress: Callable[[Warmed], None] | None = None) -> list[Warmed]:
    """Compile (or load from the cache) every part for every controller; one Warmed per item."""
    from numba import types

    from .batch import simulate_batch
    from .compiled import half_jit
    from .simulate import simulate

    sc = _tiny_scenario()
    done = []
    for c in controllers:
        for part in parts:
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # r-passivity notes on the tiny scenario are not the point
                if part == "run":
                    simulate(sc, c, engine="compiled")
                elif part == "batch":
                    simulate_batch([sc], [c])
                elif part == "live":
                    row = types.Array(types.float64, 1, "C")
                    for side in ("master", "slave"):
                        half_jit(c, side).compile((row, row))  # the node's call: half(ws, rows[n])
                else:
                    raise ValueError(f"warm-up part {part!r}: allowed {', '.join(PARTS)}")
            item = Warmed(part, c, time.perf_counter() - t0)
            done.append(item)
            if progress:
                progress(item)
    return done
