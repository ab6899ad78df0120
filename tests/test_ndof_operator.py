"""The operator's 3-D references (docs/ndof.md, "Operator"): per-axis sinusoids, minimum-jerk
waypoints and CSV paths against their closed forms, their validation, and a master that follows a
circle."""

from __future__ import annotations

import numpy as np
import pytest

from passivelink.blocks.trajectory import min_jerk
from passivelink.channel.models import ChannelInputError
from passivelink.engine.prepare import operator_inputs, prepare
from passivelink.engine.simulate import simulate
from passivelink.scenario.loader import load_scenario
from passivelink.scenario.overrides import ScenarioError


def _ref(sc):
    x, v, f = operator_inputs(sc)
    nd = sc.simulation.dof
    return x.reshape(-1, nd), v.reshape(-1, nd), f.reshape(-1, nd)


def _with_reference(ref, *extra, name="free-motion-3d"):
    return load_scenario(name, ["simulation.duration_s=4", *extra]).with_({"operator.direction": None,
                                                                          "operator.reference": ref})


def test_per_axis_sinusoids_are_the_closed_form_and_its_derivative():
    ref = {"kind": "sinusoids", "amplitude_m": [0.01, 0.005, 0.002], "frequency_hz": [0.5, 1.0, 2.0],
           "phase_rad": [np.pi / 2, 0.0, 1.0], "offset_m": [-0.01, 0.0, 0.003]}
    sc = _with_reference(ref)
    x, v, f = _ref(sc)
    dt = sc.simulation.dt_s
    t = np.arange(sc.n_steps) * dt
    for i in range(3):
        w = 2 * np.pi * ref["frequency_hz"][i]
        arg = w * t + ref["phase_rad"][i]
        np.testing.assert_allclose(x[:, i], ref["offset_m"][i] + ref["amplitude_m"][i] * np.sin(arg), rtol=0, atol=1e-15)
        np.testing.assert_allclose(v[:, i], ref["amplitude_m"][i] * w * np.cos(arg), rtol=0, atol=1e-15)
        # v is the derivative of x: central differences agree to their O((w dt)^2) error
        fd = (x[2:, i] - x[:-2, i]) / (2 * dt)
        assert np.max(np.abs(fd - v[1:-1, i])) < ref["amplitude_m"][i] * w * (w * dt) ** 2
    assert x[0, 0] == 0.0  # offset -a with phase pi/2: the circle starts at the devices' rest position
    assert np.all(f == 0.0)


def test_waypoints_are_minimum_jerk_moves_that_stop_at_each_waypoint():
    a, b, c = np.zeros(3), np.array([0.01, 0.005, 0.0]), np.array([0.0, 0.012, -0.004])
    ref = {"kind": "waypoints", "points": [{"to_m": b.tolist(), "move_s": 0.8, "hold_s": 0.5},
                                              {"to_m": c.tolist(), "move_s": 1.2, "hold_s": 0.3},
                                              {"to_m": [0.0, 0.0, 0.0], "move_s": 1.0}]}
    sc = _with_reference(ref)
    x, v, _ = _ref(sc)
    dt = sc.simulation.dt_s
    k = lambda t_s: int(round(t_s / dt))  # noqa: E731 -- the control period at time t_s
    # at the waypoints, the holds and the end: exactly there, at rest
    for t_s, where in ((0.0, a), (0.8, b), (1.0, b), (1.3, b), (2.5, c), (2.8, c), (3.8, a), (3.99, a)):
        np.testing.assert_allclose(x[k(t_s)], where, rtol=0, atol=1e-15, err_msg=f"t = {t_s}")
        np.testing.assert_allclose(v[k(t_s)], 0.0, rtol=0, atol=1e-15, err_msg=f"t = {t_s}")
    # the midpoint of a move: halfway, at the peak speed 15/8 |b - a|/T (the blend's closed form)
    np.testing.assert_allclose(x[k(0.4)], (a + b) / 2, rtol=0, atol=1e-15)
    np.testing.assert_allclose(v[k(0.4)], 15 / 8 * (b - a) / 0.8, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(v[k(1.9)], 15 / 8 * (c - b) / 1.2, rtol=1e-12, atol=1e-15)
    # straight lines: during the first move x stays on the segment a-b
    seg = x[:k(0.8)]
    assert np.max(np.abs(np.cross(seg - a, b - a))) < 1e-18
    # v is the derivative of x everywhere (holds and joins included)
    fd = (x[2:] - x[:-2]) / (2 * dt)
    assert np.max(np.abs(fd - v[1:-1])) < 1e-6 * np.max(np.abs(v))
    s, ds = min_jerk(np.array([0.0, 0.5, 1.0]))
    np.testing.assert_array_equal(s, [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(ds, [0.0, 1.875, 0.0])


def test_a_csv_path_is_interpolated_and_differenced_or_given_velocities_used(tmp_path):
    t = np.linspace(0.0, 4.0, 401)
    x0, x1, x2 = 0.01 * np.sin(t), 0.02 * t, np.zeros_like(t)
    lines = ["t,x0,x1,x2"] + [f"{a:.17g},{b:.17g},{c:.17g},{d:.17g}" for a, b, c, d in zip(t, x0, x1, x2)]
    (tmp_path / "path.csv").write_text("\n".join(lines) + "\n")
    sc = _with_reference({"kind": "csv-path", "path": str(tmp_path / "path.csv")})
    x, v, _ = _ref(sc)
    tt = np.arange(sc.n_steps) * sc.simulation.dt_s
    np.testing.assert_allclose(x[:, 0], np.interp(tt, t, x0), rtol=0, atol=1e-18)
    np.testing.assert_allclose(v[:, 1], 0.02, rtol=1e-9)  # a straight line differenced: its slope
    # with velocity columns they are used as given
    lines = ["t,x0,x1,x2,v0,v1,v2"] + [f"{a:.17g},{b:.17g},{c:.17g},0,7,8,9" for a, b, c in zip(t, x0, x1)]
    (tmp_path / "pv.csv").write_text("\n".join(lines) + "\n")
    x, v, _ = _ref(_with_reference({"kind": "csv-path", "path": str(tmp_path / "pv.csv")}))
    np.testing.assert_array_equal(v[0], [7.0, 8.0, 9.0])


@pytest.mark.parametrize("text, message", [
    ("t,x0,x1\n0,0,0\n1,0,0\n", "needs a header with columns 't' and 'x0' and 'x1' and 'x2'"),
    ("t,x0,x1,x2\n0,0,0,0\n0,0,0,0\n", "t must increase"),
    ("t,x0,x1,x2,v0\n0,0,0,0,1\n1,0,0,0,1\n", "give all of the velocity columns v0, v1, v2 or none"),
])
def test_a_bad_csv_path_is_a_one_line_error(tmp_path, text, message):
    (tmp_path / "bad.csv").write_text(text)
    sc = _with_reference({"kind": "csv-path", "path": str(tmp_path / "bad.csv")})
    with pytest.raises(ChannelInputError) as err:
        prepare(sc, "direct")
    assert message in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("ref, message", [
    ({"kind": "sinusoids", "amplitude_m": [0.01, 0.01], "frequency_hz": [1.0, 1.0]},
     "operator.reference (sinusoids) gives 2 axes; simulation.dof = 3 needs 3"),
    ({"kind": "sinusoids", "amplitude_m": [0.01, 0.01, 0.0], "frequency_hz": [1.0]},
     "'operator.reference': frequency_hz has 1 values, amplitude_m 3"),
    ({"kind": "waypoints", "points": [{"to_m": [0.01, 0.0, 0.0], "move_s": 1.0}, {"to_m": [0.0, 0.0], "move_s": 1.0}]},
     "points.1.to_m has 2 coordinates, points.0.to_m 3"),
    ({"kind": "waypoints", "points": [{"to_m": [0.01, 0.0, 0.0], "move_s": 0.0}]},
     "operator.reference.points.0.move_s"),
    ({"kind": "waypoints", "points": []}, "operator.reference.points"),
])
def test_bad_3d_references_are_one_line_errors_naming_the_field(ref, message):
    with pytest.raises(ScenarioError) as err:
        _with_reference(ref)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_1d_reference_along_a_direction_is_unchanged():
    # the 1-D reference moved along operator.direction is what it was (x_ref = s(t) u)
    sc = load_scenario("free-motion-3d", ["simulation.duration_s=1"])
    x, _, _ = _ref(sc)
    u = np.ones(3) / np.sqrt(3.0)
    t = np.arange(sc.n_steps) * sc.simulation.dt_s
    np.testing.assert_array_equal(x, np.outer(0.01 * np.sin(2 * np.pi * 0.5 * t), u))


def test_the_master_follows_a_circle():
    # A circle of radius 10 mm at 0.5 Hz in the x-y plane, starting at the rest position; free
    # motion, 50 ms each way, direct. The devices, the hand and the controller are isotropic and
    # linear: after the transient the master runs on a circle (constant radius, a lag), and axis x
    # is the 1-DOF run of the x sinusoid (the same period, its v_ref differenced: 1e-7 of it).
    r, f = 0.01, 0.5
    ref = {"kind": "sinusoids", "amplitude_m": [r, r, 0.0], "frequency_hz": [f, f, f],
           "phase_rad": [np.pi / 2, 0.0, 0.0], "offset_m": [-r, 0.0, 0.0]}
    sc = _with_reference(ref, "simulation.duration_s=6")
    tr = simulate(sc, "direct")
    assert not tr.diverged
    x = np.stack([tr[f"x_m.{i}"] for i in range(3)], axis=1)
    late = tr["t"] > 3.0
    radius = np.hypot(x[late, 0] + r, x[late, 1])
    assert np.all(x[:, 2] == 0.0)
    assert 0.8 * r < radius.mean() < 1.02 * r  # measured 0.97 r
    assert np.ptp(radius) < 0.01 * r  # a circle: measured ptp/r below 1e-3
    one = simulate(load_scenario("free-motion", ["simulation.duration_s=6"]).with_(
        {"operator.reference": {"kind": "sinusoid", "amplitude_m": r, "frequency_hz": f, "phase_rad": np.pi / 2,
                                "offset_m": -r}}), "direct")
    assert np.max(np.abs(one["x_m"] - tr["x_m.0"])) < 1e-6 * r
