"""engine="auto": interpret a run that is over before Numba would be ready, compile a long one.

The reference engine interprets the very loop the compiled engine runs (engine/loop.py), bit for
bit the same trace (tests/test_engines.py), at tens of microseconds per control period. The
compiled engine runs a period in a fraction of a microsecond but first has to import Numba and load
its loop from the on-disk cache (about half a second in a fresh process), or compile it when the
cache does not hold it (seconds per controller). So the cheaper engine of a run follows from
its length and from the cache's state, both known before anything is loaded:

    interpreting:  steps x controllers x INTERPRET_S_PER_STEP
    compiling:     NUMBA_IMPORT_S (0 if Numba is loaded already)
                   + per controller LOAD_S if its loop is cached, else COMPILE_S

and `choose` takes the smaller (a tie compiles). The constants are measured by
`benchmarks/run.py --startup-only` (keys auto_*: fitted from `run` in fresh processes on both
engines at two lengths, and an empty cache), which also reports the break-even these constants
give against the measured one; the README's first-run section shows both. Whether a loop is
cached is read from the cache directory without importing Numba (core/jitcache.is_cached).

A wrong estimate costs time, never a different result: both engines give the same trace.
Approximations, stated: the per-step costs are those of the 1-axis built-in loop (a 3-axis or a
MuJoCo run costs more per step on both engines; for a plant-object run the halves' cache state is
read, the plant's own Python time is not modelled), and a loop already loaded in this process is
counted as a cached one still to load.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

# Measured on the 2-core VM by benchmarks/run.py --startup-only (2026-12-16 20:44 UTC, load average
# 5.6-6.9, CPU seconds; the README's first-run section shows the latest such run and the break-even
# these constants give next to the measured one).
INTERPRET_S_PER_STEP = 33e-6  # what interpreting one control period costs over running it compiled
# (auto_reference_cpu_s_per_step - auto_compiled_cpu_s_per_step: the rest of a step's cost, the
# trace, metrics and file it adds, is the same on both engines)
NUMBA_IMPORT_S = 0.27  # import Numba and register the blocks (auto_numba_import_cpu_s)
LOAD_S = 0.30  # load one cached loop (auto_numba_load_cpu_s - auto_numba_import_cpu_s)
COMPILE_S = 10.8  # compile one loop into an empty cache, Numba's first-compile overhead included
# (auto_compile_cpu_s)


@dataclass(frozen=True)
class Costs:
    interpret_s_per_step: float = INTERPRET_S_PER_STEP
    numba_import_s: float = NUMBA_IMPORT_S
    load_s: float = LOAD_S
    compile_s: float = COMPILE_S

    def break_even_steps(self, cached: bool) -> int:
        """Steps of one controller in a fresh process above which the compiled engine is cheaper."""
        fixed = self.numba_import_s + (self.load_s if cached else self.compile_s)
        return int(fixed / self.interpret_s_per_step)


COSTS = Costs()


@dataclass(frozen=True)
class Choice:
    engine: str  # "reference" or "compiled"
    reason: str  # one line for the status line and the trace's info


def choose(steps: int, cached: list[bool], numba_loaded: bool, costs: Costs = COSTS) -> Choice:
    """The engine for `steps` control periods of each of len(cached) controllers, whose compiled
    loops are (True) or are not (False) in the on-disk cache, in a process that has (or has not)
    imported Numba."""
    n = len(cached)
    total = steps * n
    interpret = total * costs.interpret_s_per_step
    compile_ = ((0.0 if numba_loaded else costs.numba_import_s)
                + sum(costs.load_s if c else costs.compile_s for c in cached))
    state = ("cached" if all(cached) else "not cached" if not any(cached)
             else f"{sum(cached)} of {n} cached")
    loops = "compiled loop" if n == 1 else "compiled loops"
    count = f"{steps:,} steps" + (f" x {n} controllers" if n > 1 else "")
    if interpret < compile_:
        return Choice("reference", f"{count}, {loops} {state}: interpreting ~{interpret:.2g} s "
                                   f"< loading ~{compile_:.2g} s")
    return Choice("compiled", f"{count}, {loops} {state}: loading ~{compile_:.2g} s "
                              f"<= interpreting ~{interpret:.2g} s")


def choose_for(sc, inputs, costs: Costs = COSTS, numba_loaded: bool | None = None) -> Choice:
    """The engine for running scenario `sc` with each prepared RunInputs of `inputs` (numba_loaded:
    default, whether this process has imported Numba)."""
    from ..core import jitcache
    from ..plants.scenario_plants import object_plants_needed

    objects = object_plants_needed(sc)
    per_run = []
    for inp in inputs:
        per_run.append(all(jitcache.is_cached(f) for f in compiled_functions(inp, objects)))
    if numba_loaded is None:
        numba_loaded = "numba" in sys.modules
    return choose(sc.n_steps, per_run, numba_loaded, costs)


def compiled_functions(inp, objects: bool) -> list:
    """The plain functions the compiled engine would load for one prepared run: the loop of
    engine/loop.py (engine/compiled.run_loop_jit), or, for a run around plant objects, the two
    packed halves (engine/compiled.half_jit) and the built-in master's compiled blocks
    (plants/builtin.plant_blocks: its encoder model and its advance)."""
    from ..controllers import get_controller
    from .loop import make_run_loop
    from .period import make_period

    ctrl = get_controller(inp.controller.name).for_mode(inp.controller.axes)
    if objects:
        from ..plants.builtin import device_read, master_advance

        period = make_period(ctrl, inp.ndof)
        return [period.master_packed, period.slave_packed, device_read, master_advance]
    return [make_run_loop(ctrl, inp.ndof)]
