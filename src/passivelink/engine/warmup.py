"""Compile ahead: fill Numba's on-disk cache so the first `run`, `sweep` or live node does not compile.

The compiled functions are cached per source version (core/jitcache.py); an empty cache makes the
first run of each controller compile its loop (seconds per controller, docs/benchmarks.md). A
warm-up runs each requested engine once on a tiny scenario -- with the very argument types the
commands use, so what it caches is what they load -- or, for the live halves, compiles their one
signature. What is already cached is only loaded (fast); the report says how long each took.

A single-run loop is compiled per controller and per (axes, passivity mode) of the devices
(engine/compiled.run_loop_jit); the `run` part compiles each combination the built-in scenarios
use (1 axis and 3 axes, per-axis), so a first `run` of any built-in finds its loop cached. Other
combinations (e.g. `--set passivity.mode=vector`) compile on their first run. The `run` part
also builds matplotlib's font cache, which a first figure would otherwise build.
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
    variant: str = ""  # the run part's devices, e.g. "3 axes, per-axis"


def _tiny_scenario():
    from ..scenario.loader import load_scenario

    # a random channel (uniform delay, Bernoulli loss) so the batch kernel's channel sampler is the
    # path compiled; 10 control periods
    return load_scenario("random-delay-loss", ["simulation.duration_s=0.01"])


def run_variants() -> dict[tuple[int, str], object]:
    """(axes, passivity mode) -> a 10-period built-in scenario of that kind: the compiled
    single-run loops the built-in scenarios need (one per kind and controller)."""
    from ..scenario.loader import builtin_names, load_scenario

    out: dict[tuple[int, str], object] = {}
    for name in builtin_names():
        sc = load_scenario(name)
        key = (sc.simulation.dof, sc.passivity.mode)
        if key not in out:
            out[key] = load_scenario(name, ["simulation.duration_s=0.01"])
    return dict(sorted(out.items()))


def warm_up(controllers: list[str], parts: tuple[str, ...] = PARTS,
            progress: Callable[[Warmed], None] | None = None) -> list[Warmed]:
    """Compile (or load from the cache) every part for every controller; one Warmed per item."""
    from numba import types

    from .batch import simulate_batch
    from .compiled import half_jit
    from .simulate import simulate

    sc = _tiny_scenario()
    variants = run_variants() if "run" in parts else {}
    done = []

    def record(item):
        done.append(item)
        if progress:
            progress(item)

    for c in controllers:
        for part in parts:
            if part == "run":  # one item per kind of devices
                for (ndof, mode), vsc in variants.items():
                    t0 = time.perf_counter()
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")  # r-passivity notes on a tiny run are not the point
                        simulate(vsc, c, engine="compiled")
                    record(Warmed(part, c, time.perf_counter() - t0, f"{ndof} ax{'is' if ndof == 1 else 'es'}, {mode}"))
                continue
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # r-passivity notes on the tiny scenario are not the point
                if part == "batch":
                    simulate_batch([sc], [c])
                elif part == "live":
                    row = types.Array(types.float64, 1, "C")
                    for side in ("master", "slave"):
                        half_jit(c, side).compile((row, row))  # the node's call: half(ws, rows[n])
                else:
                    raise ValueError(f"warm-up part {part!r}: allowed {', '.join(PARTS)}")
            record(Warmed(part, c, time.perf_counter() - t0))
    if "run" in parts:
        t0 = time.perf_counter()
        if _font_cache():
            record(Warmed("run", "", time.perf_counter() - t0, "figure font cache"))
    return done


def _font_cache() -> bool:
    """Build matplotlib's font list (~/.cache/matplotlib) now if it is missing: the first figure a
    `run` draws would otherwise scan the system's fonts. False where matplotlib is not installed."""
    try:
        import matplotlib.font_manager  # noqa: F401  (loads the cached list, or builds and writes it)
    except ImportError:
        return False
    return True
