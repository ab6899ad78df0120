"""High-level entry point: Scenario -> Trace."""

from __future__ import annotations

from ..plants.scenario_plants import master_plant, object_plants_needed, slave_plant
from ..scenario.config import Scenario
from ..trace.trace import Trace
from .objects import run_with_plants
from .prepare import prepare
from .reference import simulate_arrays

ENGINES = ("compiled", "reference", "auto")


def simulate(sc: Scenario, controller: str | None = None, engine: str = "compiled", inputs=None,
             choice=None) -> Trace:
    """Run one scenario with a controller (default: the scenario's) on an engine.

    engine="reference" interprets the loop in Python (the oracle); "compiled" runs the same loop
    compiled by Numba. Both give bit-identical traces (tests/test_engines.py). "auto" runs the one
    that costs less for this run: the interpreter for a short run, the compiled loop for a long one
    or where it is cached (engine/choice.py). The trace's info records the engine that ran
    (info["engine"]; with "auto" also why, info["engine_choice"]).

    A scenario whose slave is a plant object (environment.kind = "mujoco") runs the period
    functions around plant objects instead (engine/objects.py): the halves interpreted on
    "reference", compiled on "compiled", the plants in Python on both.

    `inputs`: prepare(sc, controller), if the caller has prepared them already (the CLI does, to
    refuse bad inputs before anything runs); they must be of this scenario and controller.
    `choice`: an engine/choice.Choice the caller made already for engine="auto" (the CLI decides
    once for all the controllers it runs).
    """
    name = controller or sc.controller
    if engine not in ENGINES:
        raise ValueError(f"engine {engine!r} is unknown; allowed: {', '.join(ENGINES)}")
    inp = inputs if inputs is not None else prepare(sc, name)
    info = {}
    if engine == "auto":
        if choice is None:
            from .choice import choose_for

            choice = choose_for(sc, [inp])
        engine = choice.engine
        info["engine_choice"] = choice.reason
    info["engine"] = engine
    if object_plants_needed(sc):
        compiled = engine == "compiled"  # the halves and the built-in plant's blocks
        slave = slave_plant(sc, inp.params, compiled)
        master = master_plant(inp.params, inp.x_ref, inp.v_ref, inp.f_script, compiled)
        arr, diverged = run_with_plants(inp, master, slave, compiled=compiled)
    elif engine == "reference":
        arr, diverged = simulate_arrays(inp)
    else:
        from .compiled import simulate_arrays_compiled  # lazy: Numba (~0.5 s) only when it runs

        arr, diverged = simulate_arrays_compiled(inp)
    return Trace(array=arr, scenario=sc, controller=name, diverged=diverged, columns=inp.columns, info=info)
