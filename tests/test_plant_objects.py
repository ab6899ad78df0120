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


def _oblique_contact(overrides):
    """oblique-wall-200ms shortened: the wall 2 mm ahead, 20/30 ms delays, the reach at once
    (contact from 0.15 s on)."""
    from passivelink.scenario.loader import load_scenario

    return load_scenario("oblique-wall-200ms", [
        "environment.walls.0.point_m=[0.002, 0, 0]", "channel.forward.delay.value_s=0.02",
        "channel.backward.delay.value_s=0.03", "operator.reference.segments.0.duration_s=0.01",
        "operator.reference.segments.1.duration_s=0.3", *overrides])


@pytest.mark.parametrize("mode", ["per-axis", "vector"])
@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_three_axis_plant_objects_reproduce_the_reference_engine_exactly(controller, mode):
    # The n-DOF plant contract (plants/base.py, "Axes"): the built-in plants of a 3-DOF scenario
    # as objects, driven by the packed halves, are the reference engine bit for bit, with an
    # oblique wall coupling the axes and a lossy random channel.
    sc = _oblique_contact(["simulation.duration_s=0.6", f"passivity.mode={mode}"])
    inp = prepare(sc, controller)
    ref, ref_div = simulate_arrays(inp)
    master, slave = _objects(inp)
    assert master.ndof == slave.ndof == 3
    obj, obj_div = run_with_plants(inp, master, slave)
    assert obj.shape == ref.shape and obj_div == ref_div
    bad = [c for i, c in enumerate(inp.columns) if not np.array_equal(ref[:, i], obj[:, i], equal_nan=True)]
    assert bad == []


def test_compiled_three_axis_halves_around_objects_equal_the_reference_engine():
    sc = _oblique_contact(["simulation.duration_s=0.3", "passivity.mode=vector"])
    inp = prepare(sc, "proposed")
    b, _ = run_with_plants(inp, *_objects(inp), compiled=True)
    ref, _ = simulate_arrays(inp)
    assert np.array_equal(b, ref, equal_nan=True)
    assert np.abs(b[:, inp.columns.index("f_e.1")]).max() > 0.1  # the oblique wall pushed off-axis


def test_a_plant_of_the_wrong_number_of_axes_is_refused(scenario_factory):
    from passivelink.scenario.loader import load_scenario

    inp3 = prepare(load_scenario("oblique-wall-200ms", ["simulation.duration_s=0.1"]), "direct")
    inp1 = prepare(scenario_factory(duration_s=0.1), "direct")
    with pytest.raises(ValueError, match="slave plant has 1 axes; the scenario has 3"):
        run_with_plants(inp3, SimMasterPlant(inp3.params, inp3.x_ref, inp3.v_ref, inp3.f_script),
                        SimSlavePlant(inp1.params))


@pytest.mark.parametrize("mode", ["per-axis", "vector"])
def test_plant_objects_of_full_matrix_devices_on_a_3d_path_reproduce_the_reference_engine(mode):
    # The shipped anisotropic example (full mass and viscosity matrices, a 3-D reference): the
    # objects step the coupled devices with the same functions as the simulated engines.
    from pathlib import Path

    from passivelink.scenario.loader import load_scenario

    example = Path(__file__).resolve().parents[1] / "docs" / "examples" / "anisotropic-3d.toml"
    sc = load_scenario(str(example), ["simulation.duration_s=0.4", f"passivity.mode={mode}"])
    inp = prepare(sc, "proposed")
    ref, _ = simulate_arrays(inp)
    obj, _ = run_with_plants(inp, *_objects(inp))
    assert np.array_equal(ref, obj, equal_nan=True)


@pytest.mark.parametrize("case", ["1-dof, 4 sub-steps", "3-dof oblique wall", "3-dof full matrices"])
def test_compiled_plant_blocks_give_the_interpreted_plants_doubles(scenario_factory, case):
    # plants/builtin.plant_blocks(compiled=True): the objects call the same blocks compiled (the
    # compiled engine's object path, engine/simulate.py); the trace is the reference engine's bit
    # for bit -- on one axis with sub-steps, in contact with an oblique wall (the coupled step) and
    # with full mass and viscosity matrices (the coupled master).
    from pathlib import Path

    from passivelink.scenario.loader import load_scenario

    if case.startswith("1-dof"):
        sc = scenario_factory(duration_s=0.3, walls=[cfg.Wall(position_m=0.004)], fwd=LINK, bwd=LINK)
        sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(update={"physics_substeps": 4})})
    elif case.startswith("3-dof oblique"):
        sc = _oblique_contact(["simulation.duration_s=0.3"])
    else:
        example = Path(__file__).resolve().parents[1] / "docs" / "examples" / "anisotropic-3d.toml"
        sc = load_scenario(str(example), ["simulation.duration_s=0.3"])
    inp = prepare(sc, "proposed")
    master = SimMasterPlant(inp.params, inp.x_ref, inp.v_ref, inp.f_script, compiled=True)
    slave = SimSlavePlant(inp.params, compiled=True)
    assert type(master._blocks["master_advance"]).__name__ == "CPUDispatcher"  # really compiled
    obj, obj_div = run_with_plants(inp, master, slave, compiled=True)
    ref, ref_div = simulate_arrays(inp)
    assert obj_div == ref_div and np.array_equal(obj, ref, equal_nan=True)
    # the force sensor of a compiled slave reads what the interpreted one reads
    interp = SimSlavePlant(inp.params)
    for plant in (slave, interp):
        plant._x[:] = 0.0045
        plant._v[:] = 0.01
    assert np.array_equal(np.atleast_1d(slave.force_sensor(0)), np.atleast_1d(interp.force_sensor(0)))


def test_only_plant_blocks_are_compiled_by_name():
    from passivelink.plants.builtin import PLANT_BLOCKS, plant_blocks

    assert set(plant_blocks(False)) == set(PLANT_BLOCKS)
    with pytest.raises(KeyError, match="not a plant block"):
        plant_blocks(True)["hand_step"]
