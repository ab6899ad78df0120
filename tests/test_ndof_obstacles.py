"""Spheres and boxes in the slave's environment (docs/ndof.md, "Obstacles"): the contact force of
a sphere is radial (closed form), a box's face is exactly the plane wall of that face, a sphere's
contact rotates with the scenario, and bad obstacles are one-line errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from passivelink.blocks.environment import environment_force, wall_terms
from passivelink.engine.prepare import pack_params
from passivelink.engine.simulate import simulate
from passivelink.paper.ndof_study import rotated, rotation_matrix
from passivelink.scenario.loader import load_scenario
from passivelink.scenario.overrides import ScenarioError

CENTRE = [0.02, 0.006, -0.002]
RADIUS = 0.01


def _with_obstacle(obstacle, *extra):
    sc = load_scenario("oblique-wall-200ms", ["simulation.duration_s=5", *extra])
    return sc.with_({"environment.walls": [], "environment.obstacles": [obstacle]})


coord = st.floats(-0.009, 0.009)


@settings(max_examples=80, deadline=None)
@given(offset=st.lists(coord, min_size=3, max_size=3), v=st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3),
       model=st.sampled_from(["kelvin-voigt", "hunt-crossley"]))
def test_a_sphere_pushes_radially_with_the_wall_law_of_its_depth(offset, v, model):
    sc = _with_obstacle({"shape": "sphere", "center_m": CENTRE, "radius_m": RADIUS, "stiffness_N_per_m": 3000.0,
                         "damping_Ns_per_m": 2.0, "model": model})
    p = pack_params(sc)
    c = np.array(CENTRE)
    x = c + np.array(offset)
    v = np.array(v)
    r = np.linalg.norm(x - c)
    assume(r > 1e-9)  # at the centre itself the normal is +x by convention (contact_frame)
    f = np.zeros(3)
    environment_force(p, x, v, 3, f)
    d = RADIUS - r
    n = (c - x) / r
    dd = n @ v
    dn = max(d, 0.0) ** 1.5
    mag = 3000.0 * d + 2.0 * dd if model == "kelvin-voigt" else 3000.0 * dn + 2.0 * dn * dd
    expected = n * max(mag, 0.0) if d > 0 else np.zeros(3)
    np.testing.assert_allclose(f, expected, rtol=1e-12, atol=1e-15)
    # the implicit step's linearisation: at the state itself f0 + C v + K x is that force (the
    # tangent plane at x, its normal radial), as for an oblique wall
    f0, C, K, nrm = np.zeros(3), np.zeros((3, 3)), np.zeros((3, 3)), np.zeros(3)
    contact = wall_terms(p, x, v, 3, f0, C, K, nrm)
    assert contact == (d > 0)
    if contact:
        lin = f0 + C @ v + K @ x
        np.testing.assert_allclose(lin, n * mag, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(nrm, n, rtol=1e-15, atol=1e-15)


@pytest.mark.parametrize("controller", ["direct", "tdpa"])
def test_a_box_face_is_the_plane_wall_of_that_face_bit_for_bit(controller):
    # A 10 cm box whose -x face is at x = c - h, reached along x: the same doubles as the plane wall
    # through that face (normal +x), contact and release included.
    c, h = 0.06, 0.05
    box = _with_obstacle({"shape": "box", "center_m": [c, 0.0, 0.0], "half_size_m": [h, h, h]})
    wall = box.with_({"environment.obstacles": [],
                      "environment.walls": [{"normal": [1.0, 0.0, 0.0], "point_m": [c - h, 0.0, 0.0]}]})
    a, b = simulate(box, controller), simulate(wall, controller)
    assert np.max(np.abs(a["f_e.0"])) > 0.2  # it pressed into the face (measured: direct 2.2 N, tdpa 0.46 N)
    np.testing.assert_array_equal(a.array, b.array)


def test_a_sphere_reaction_is_radial_and_couples_the_axes():
    # The hand moves along x; the sphere's centre is off the line, so the slave slides round it and
    # the environment force has a y part. Every contact row's f_e points at the centre from the
    # slave's position at that row (to the motion within the period: measured below 0.1 deg).
    sc = _with_obstacle({"shape": "sphere", "center_m": CENTRE, "radius_m": RADIUS})
    tr = simulate(sc, "direct")
    assert not tr.diverged
    fe = np.stack([tr[f"f_e.{i}"] for i in range(3)], axis=1)
    xs = np.stack([tr[f"x_s.{i}"] for i in range(3)], axis=1)
    on = np.linalg.norm(fe, axis=1) > 1e-3
    assert on.sum() > 1000
    radial = np.asarray(CENTRE) - xs[on]
    cos = np.sum(fe[on] * radial, axis=1) / (np.linalg.norm(fe[on], axis=1) * np.linalg.norm(radial, axis=1))
    assert np.degrees(np.arccos(np.clip(cos.min(), -1, 1))) < 0.5
    assert np.max(np.abs(fe[on, 1])) > 0.2 * np.max(np.abs(fe[on, 0]))


@pytest.mark.parametrize("controller", ["direct", "wave"])
def test_rotating_a_scenario_with_a_sphere_rotates_its_trace(controller):
    R = rotation_matrix()
    sc = _with_obstacle({"shape": "sphere", "center_m": CENTRE, "radius_m": RADIUS}, "simulation.duration_s=3")
    turned = rotated(sc, R).with_({"environment.obstacles.0.center_m": list(R @ np.asarray(CENTRE))})
    a, b = simulate(sc, controller), simulate(turned, controller)
    assert np.max(np.abs(a["f_e.1"])) > 0.05
    for col in ("x_m", "x_s", "f_e"):
        va = np.stack([a[f"{col}.{i}"] for i in range(3)], axis=1)
        vb = np.stack([b[f"{col}.{i}"] for i in range(3)], axis=1)
        assert np.max(np.abs(va @ R.T - vb)) / np.max(np.abs(va)) < 1e-9, col


@pytest.mark.parametrize("obstacle, message", [
    ({"shape": "sphere", "center_m": [0.0, 0.0, 0.0]}, "a sphere needs radius_m"),
    ({"shape": "box", "center_m": [0.0, 0.0, 0.0], "half_size_m": [0.01, 0.01]}, "half_size_m has 2 values, center_m 3"),
    ({"shape": "sphere", "center_m": [0.0, 0.0], "radius_m": 0.01}, "environment.obstacles.0.center_m has 2 coordinates"),
    ({"shape": "sphere", "center_m": [0.0, 0.0, 0.0], "radius_m": 0.0}, "environment.obstacles.0.radius_m"),
])
def test_bad_obstacles_are_one_line_errors_naming_the_field(obstacle, message):
    with pytest.raises(ScenarioError) as err:
        _with_obstacle(obstacle)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_at_most_four_walls_and_obstacles():
    sc = load_scenario("oblique-wall-200ms")
    ob = {"shape": "sphere", "center_m": [0.1, 0.0, 0.0], "radius_m": 0.01}
    with pytest.raises(ScenarioError, match="1 walls and 4 obstacles: at most 4 together"):
        sc.with_({"environment.obstacles": [ob] * 4})
