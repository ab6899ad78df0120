"""n-DOF teleoperation (docs/ndof.md): n = 1 is the 1-DOF system, axes decouple where the physics
says they must, linear controllers commute with rotations, the passivity invariants hold per axis.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from passivelink.analysis.metrics import vector
from passivelink.controllers import controller_names
from passivelink.engine.simulate import simulate
from passivelink.paper.ndof_study import rotated, rotation_deviation as deviation, rotation_matrix
from passivelink.scenario.loader import builtin_names, load_scenario

DATA = Path(__file__).parent / "data"
PER_AXIS = ("x_m", "v_m", "x_s", "v_s", "f_h", "f_e", "f_fb", "f_s")


def _digest(tr) -> str:
    a = np.ascontiguousarray(tr.array)
    return hashlib.sha256(a.tobytes()).hexdigest()[:16] + f" {a.shape} {tr.diverged}"


def test_one_axis_reproduces_the_golden_traces_bit_for_bit():
    # Every built-in 1-DOF scenario x controller, 2 s, compiled: the sha256 of the trace array
    # (tests/data/golden_1dof.json). Until 2026-12-17 these were the digests 0.2.0 wrote before
    # the n-DOF period (which reproduced them bit for bit); they were regenerated when the period's
    # divisions by parameters became products with reciprocals (blocks/observers.py, "Divisions":
    # the last bits, on purpose). A deliberate change of the 1-DOF arithmetic regenerates the file
    # (python tests/test_ndof.py --write-golden); an accidental one fails here.
    golden = json.loads((DATA / "golden_1dof.json").read_text())
    checked = 0
    for name in builtin_names():
        sc = load_scenario(name, ["simulation.duration_s=2"])
        if sc.simulation.dof != 1:
            continue
        for c in controller_names():
            key = f"{name}/{c}"
            if key in golden:
                assert _digest(simulate(sc, c)) == golden[key], key
                checked += 1
    assert checked == len(golden) == 63


def _three_axes_along_x(sc):
    """The 1-DOF scenario sc as a 3-DOF one: the operator along x, its walls along x."""
    return sc.with_({"simulation.dof": 3, "operator.direction": [1.0, 0.0, 0.0]})


@pytest.mark.parametrize("controller", ["direct", "wave", "tdpa", "r-passivity", "power-pc", "proposed"])
def test_an_axis_aligned_wall_in_3d_gives_the_1dof_trace_on_that_axis(controller):
    sc = load_scenario("random-delay-loss", ["simulation.duration_s=3"])
    one = simulate(sc, controller)
    three = simulate(_three_axes_along_x(sc), controller)
    assert three.diverged == one.diverged
    for c in one.columns:
        mine = f"{c}.0" if f"{c}.0" in three.columns else c
        np.testing.assert_array_equal(three[mine], one[c], err_msg=c)
    for c in PER_AXIS:  # the other axes never move
        for i in (1, 2):
            assert np.all(three[f"{c}.{i}"] == 0.0), f"{c}.{i}"


def _rotation(angles):
    return rotation_matrix(angles)


def rotation_deviation(sc, controller, R) -> float:
    """max |R x_m - x_m'| / max |x_m| of the run and the run of the rotated scenario."""
    return deviation(simulate(sc, controller), simulate(rotated(sc, R), controller), R)


@pytest.mark.parametrize("controller", ["direct", "wave"])
def test_linear_controllers_commute_with_rotations(controller):
    # direct and wave are linear and isotropic per axis, the device and hand isotropic, the walls
    # given by point and normal: rotating the scenario rotates the trace, to rounding. Measured
    # 1e-13 .. 1e-15 relative; tolerance 1e-9.
    sc = load_scenario("oblique-wall-200ms", ["simulation.duration_s=4"])
    R = _rotation((0.3, -0.7, 1.1))
    assert rotation_deviation(sc, controller, R) < 1e-9


@pytest.mark.parametrize("controller", ["tdpa", "power-pc", "proposed"])
def test_vector_mode_commutes_with_rotations(controller):
    # One observer and PC per port on dot products, dissipation along v or f: frame-free.
    # Measured on 10 s: 1.6e-13 (tdpa), 8e-15, 1.5e-14 relative; tolerance 1e-9.
    sc = load_scenario("oblique-wall-200ms", ["simulation.duration_s=4", "passivity.mode=vector"])
    assert rotation_deviation(sc, controller, _rotation((0.3, -0.7, 1.1))) < 1e-9


@pytest.mark.parametrize("controller", ["tdpa", "power-pc", "proposed"])
def test_per_axis_passivity_controllers_are_not_rotation_invariant(controller):
    # Per axis, a PC acts when its own axis's power or energy goes negative: which axis that is
    # depends on the frame. The deviation is a finding (docs/ndof.md reports it), not a tolerance:
    # measured 2.6-8 % of the peak position on 10 s.
    sc = load_scenario("oblique-wall-200ms", ["simulation.duration_s=4"])
    dev = rotation_deviation(sc, controller, _rotation((0.3, -0.7, 1.1)))
    assert dev > 1e-3


unit = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(lambda v: sum(c * c for c in v) > 0.05)


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(direction=unit, normal=unit, delay=st.floats(0.0, 0.2))
def test_passivity_invariants_hold_per_axis_in_3d(direction, normal, delay):
    # The 1-DOF invariants (tests/test_wave.py, tests/test_tdpa.py), axis by axis, for random
    # operator directions, wall normals and delays: wave's channel energy E_m - E_s never below
    # -eps on any axis; tdpa's slave energy never below -eps, and its master energy falls below
    # -eps only in rows where that axis's PC gain sits at the sampled actuator's cap.
    from passivelink.blocks.passivity import master_pc_bound
    from passivelink.controllers.base import master_damping_cap

    sc = load_scenario("oblique-wall-200ms", ["simulation.duration_s=2"]).with_({
        "operator.direction": list(direction), "environment.walls.0.normal": list(normal),
        "channel.forward.delay.value_s": delay, "channel.backward.delay.value_s": delay})
    eps = sc.metrics.energy_eps_J
    wave = simulate(sc, "wave")
    assert not wave.diverged
    assert np.all(vector(wave, "E_m") - vector(wave, "E_s") >= -eps)
    tdpa = simulate(sc, "tdpa")
    assert not tdpa.diverged
    assert np.all(vector(tdpa, "E_s") >= -eps)
    cap = master_pc_bound(sc.gains.alpha_max_Ns_per_m, master_damping_cap(sc), sc.master.local_damping_Ns_per_m)
    e, alpha = vector(tdpa, "E_m"), vector(tdpa, "alpha")
    falls = (e[1:] < -eps) & (e[1:] < e[:-1] - 1e-15)
    np.testing.assert_allclose(alpha[1:][falls], cap, rtol=1e-12)


def test_oblique_wall_reaction_has_the_wall_normal_direction():
    # A static push into the 30 deg wall with direct coupling, no delay: in contact the
    # environment force f_e is along the wall normal (a frictionless wall), to rounding.
    sc = load_scenario("oblique-wall-200ms", ["simulation.duration_s=4", "channel.forward.delay.value_s=0",
                                              "channel.backward.delay.value_s=0"])
    tr = simulate(sc, "direct")
    f_e = vector(tr, "f_e")
    on = np.linalg.norm(f_e, axis=1) > 1e-3
    assert on.any()
    n = np.asarray(sc.environment.walls[0].geometry(3)[1])
    cross = np.linalg.norm(np.cross(f_e[on], n), axis=1) / np.linalg.norm(f_e[on], axis=1)
    assert cross.max() < 1e-12
    assert np.all(f_e[on] @ n > 0)


def test_ndof_scenarios_validate_their_vectors():
    from passivelink.scenario.overrides import ScenarioError

    sc = load_scenario("oblique-wall-200ms")
    with pytest.raises(ScenarioError, match="operator.direction has 2 components"):
        sc.with_({"operator.direction": [1.0, 0.0]})
    with pytest.raises(ScenarioError, match="normal must not be the zero vector"):
        sc.with_({"environment.walls.0.normal": [0.0, 0.0, 0.0]})
    with pytest.raises(ScenarioError, match="axis = 2 must be below simulation.dof = 1"):
        load_scenario("wall-contact").with_({"environment.walls.0.axis": 2})


@pytest.mark.parametrize("controller", ["tdpa", "power-pc", "proposed"])
def test_vector_mode_equals_per_axis_mode_on_an_axis_aligned_wall(controller):
    # Along one axis a port's dot products are that axis's products, so the vector observers and
    # PCs act as the per-axis ones. tdpa: bit for bit (its PC gain beta to rounding: computed as
    # (u - v . f/|f|)/|f| instead of (v_cmd - v_sd)/f). power-pc and proposed: to rounding (the
    # slave PC solves for the force's scale s instead of the force; measured: 1 ulp in 2 of
    # 15,000 rows); tolerance 1e-9 relative.
    sc = _three_axes_along_x(load_scenario("random-delay-loss", ["simulation.duration_s=3"]))
    per_axis = simulate(sc, controller)
    vec = simulate(sc.with_({"passivity.mode": "vector"}), controller)
    assert vec.diverged == per_axis.diverged
    exact = controller == "tdpa"
    compared = 0
    for c in per_axis.columns:
        if c in vec.columns:
            mine = c
        elif c.endswith(".0") and c[:-2] in vec.columns:
            mine = c[:-2]  # a per-port column of the vector mode
        else:
            continue  # axes 1, 2 of a per-port quantity
        compared += 1
        if exact and not c.startswith("beta"):
            np.testing.assert_array_equal(vec[mine], per_axis[c], err_msg=c)
        else:
            np.testing.assert_allclose(vec[mine], per_axis[c], rtol=1e-9, atol=1e-12, err_msg=c)
    assert compared > 30


@pytest.mark.slow
def test_the_oblique_wall_table_of_the_docs_is_current_and_its_reading_holds():
    # docs/ndof.md's table is paper/ndof_study's output (scripts/make_ndof_doc.py), and what the
    # text reads from it holds.
    from passivelink.paper.ndof_study import doc_section, run_study

    results = run_study()
    doc = (Path(__file__).parent.parent / "docs" / "ndof.md").read_text()
    section = doc.split("<!-- BEGIN ndof-table -->\n", 1)[1].split("<!-- END ndof-table -->", 1)[0]
    assert section == doc_section(results), "run: .venv/bin/python scripts/make_ndof_doc.py"
    for angle, by_c in results.items():
        prop = by_c["proposed"]
        # "the felt force is 8-12 deg off the normal in vector mode against 20-26 deg per axis"
        assert 8.0 <= prop["vector"]["contact_force_direction_error_deg"] <= 12.5
        assert 20.0 <= prop["per-axis"]["contact_force_direction_error_deg"] <= 26.0
        for c, by_mode in by_c.items():
            # "the per-axis runs by 2-8 % of the motion; the vector runs by 1e-13"
            assert 0.02 <= by_mode["per-axis"]["rotation_deviation"] <= 0.08, (angle, c)
            assert by_mode["vector"]["rotation_deviation"] < 1e-12, (angle, c)
            assert not by_mode["per-axis"]["diverged"] and not by_mode["vector"]["diverged"]
    # "vector mode has fewer at 45 deg (12 k vs 34 k rows)"
    t45 = results[45.0]["tdpa"]
    assert t45["vector"]["passivity_violations"] < t45["per-axis"]["passivity_violations"]


def _write_golden() -> None:
    """Regenerate the digests of tests/data/golden_1dof.json (its 63 scenario/controller keys, the
    1-DOF pairs of 0.2.0) from the current code: for a deliberate change only."""
    path = DATA / "golden_1dof.json"
    out = {}
    for key in json.loads(path.read_text()):
        name, c = key.split("/")
        out[key] = _digest(simulate(load_scenario(name, ["simulation.duration_s=2"]), c))
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {len(out)} digests to {path}")


if __name__ == "__main__":
    import sys

    if sys.argv[1:] == ["--write-golden"]:
        _write_golden()
