"""High-level entry point: Scenario -> Trace."""

from __future__ import annotations

from ..plants.scenario_plants import master_plant, object_plants_needed, slave_plant
from ..scenario.config import Scenario
from ..trace.trace import Trace
from .compiled import simulate_arrays_compiled
from .objects import run_with_plants
from .prepare import prepare
from .reference import simulate_arrays

ENGINES = ("compiled", "reference")


def simulate(sc: Scenario, controller: str | None = None, engine: str = "compiled", inputs=None) -> Trace:
    """Run one scenario with a controller (default: the scenario's) on an engine.

    engine="reference" interprets the loop in Python (the oracle); "compiled" runs the same loop
    compiled by Numba. Both give bit-identical traces (tests/test_engines.py).

    A scenario whose slave is a plant object (environment.kind = "mujoco") runs the period
    functions around plant objects instead (engine/objects.py): the halves interpreted on
    "reference", compiled on "compiled", the plants in Python on both.

    `inputs`: prepare(sc, controller), if the caller has prepared them already (the CLI does, to
    refuse bad inputs before anything runs); they must be of this scenario and controller.
    """
    name = controller or sc.controller
    inp = inputs if inputs is not None else prepare(sc, name)
    if engine not in ENGINES:
        raise ValueError(f"engine {engine!r} is unknown; allowed: {', '.join(ENGINES)}")
    if object_plants_needed(sc):
        slave = slave_plant(sc, inp.params)
        master = master_plant(inp.params, inp.x_ref, inp.v_ref, inp.f_script)
        arr, diverged = run_with_plants(inp, master, slave, compiled=engine == "compiled")
    elif engine == "reference":
        arr, diverged = simulate_arrays(inp)
    else:
        arr, diverged = simulate_arrays_compiled(inp)
    return Trace(array=arr, scenario=sc, controller=name, diverged=diverged, columns=inp.columns)
