"""High-level entry point: Scenario -> Trace."""

from __future__ import annotations

from ..scenario.config import Scenario
from ..trace.trace import Trace
from .compiled import simulate_arrays_compiled
from .prepare import prepare
from .reference import simulate_arrays

ENGINES = ("compiled", "reference")


def simulate(sc: Scenario, controller: str | None = None, engine: str = "compiled") -> Trace:
    """Run one scenario with a controller (default: the scenario's) on an engine.

    engine="reference" interprets the loop in Python (the oracle); "compiled" runs the same loop
    compiled by Numba. Both give bit-identical traces (tests/test_engines.py).
    """
    name = controller or sc.controller
    inp = prepare(sc, name)
    if engine == "reference":
        arr, diverged = simulate_arrays(inp)
    elif engine == "compiled":
        arr, diverged = simulate_arrays_compiled(inp)
    else:
        raise ValueError(f"engine {engine!r} is unknown; allowed: {', '.join(ENGINES)}")
    return Trace(array=arr, scenario=sc, controller=name, diverged=diverged, columns=inp.controller.columns)
