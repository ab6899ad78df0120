"""Plant objects in a simulated run (engine/objects.py): the period functions the live node runs,
around plant objects, reproduce the reference engine bit for bit when the plants are the built-in
ones -- so a MuJoCo or driver plant runs under the same period as every engine."""

import numpy as np
import pytest

from passivelink.controllers import CONTROLLERS
from passivelink.engine.objects import run_with_plants
from passivelink.engine.prepare import prepare
from passivelink.engine.reference import simulate_arrays
from passivelink.plants.builtin import SimMasterPlant, SimSlavePlant
from passivelink.scenario import config as cfg

LINK = cfg.Link(delay=cfg.UniformDelay(low_s=0.02, high_s=0.08), loss=cfg.BernoulliLoss(probability=0.1))


def _objects(inp):
    return SimMasterPlant(inp.params, inp.x_ref, inp.v_ref, inp.f_script), SimSlavePlant(inp.params)


@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_built_in_plants_as_objects_reproduce_the_reference_engine_exactly(scenario_factory, controller):
    sc = scenario_factory(duration_s=0.5, walls=[cfg.Wall(position_m=0.004)], fwd=LINK, bwd=LINK)
    inp = prepare(sc, controller)
    ref, ref_div = simulate_arrays(inp)
    obj, obj_div = run_with_plants(inp, *_objects(inp))
    # Tolerance: none -- the same functions on the same doubles in the same order.
    assert obj.shape == ref.shape and obj_div == ref_div
    bad = [c for i, c in enumerate(inp.controller.columns) if not np.array_equal(ref[:, i], obj[:, i], equal_nan=True)]
    assert bad == []


@pytest.mark.parametrize("rendering", ["ideal-servo", "sampled"])
def test_compiled_halves_around_objects_equal_the_interpreted_ones(scenario_factory, rendering):
    sc = scenario_factory(duration_s=0.3, walls=[cfg.Wall(position_m=0.004)], fwd=LINK, bwd=LINK)
    sc = sc.model_copy(update={"control": cfg.Control(rendering=rendering),
                               "simulation": sc.simulation.model_copy(update={"physics_substeps": 4})})
    inp = prepare(sc, "proposed")
    a, _ = run_with_plants(inp, *_objects(inp))
    b, _ = run_with_plants(inp, *_objects(inp), compiled=True)
    ref, _ = simulate_arrays(inp)
    assert np.array_equal(a, b, equal_nan=True) and np.array_equal(a, ref, equal_nan=True)


def test_a_diverging_run_stops_where_the_reference_engine_stops(scenario_factory):
    sc = scenario_factory(duration_s=1.0, walls=[cfg.Wall(position_m=0.004)])
    sc = sc.model_copy(update={"control": cfg.Control(rendering="sampled"),  # diverges at 1 kHz
                               "simulation": sc.simulation.model_copy(update={"dt_s": 1e-3, "physics_substeps": 1})})
    inp = prepare(sc, "direct")
    ref, ref_div = simulate_arrays(inp)
    obj, obj_div = run_with_plants(inp, *_objects(inp))
    assert ref_div and obj_div and obj.shape == ref.shape
    assert np.array_equal(ref, obj, equal_nan=True)
