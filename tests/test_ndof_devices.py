"""n-DOF devices with per-axis and full mass and viscosity matrices (docs/ndof.md, "Devices").

Oracles: a diagonal device integrated through the coupled solve gives the doubles of the per-axis
step; a diagonal device's axis is the 1-DOF device of that axis's parameters; a full matrix device
R diag(m) R^T is the diagonal device seen in a rotated frame (free response, and a whole run with
the scenario rotated); the zero-order-hold damping limit of a matrix device is the closed form on
one axis and the smallest eigen-axis limit for a rotated diagonal one.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from passivelink.blocks.device import device_zoh_damping_limit, zoh_damping_limit, zoh_damping_limit_matrix
from passivelink.controllers.base import master_damping_cap
from passivelink.core import layout as L
from passivelink.engine.prepare import check_r_passivity, pack_params
from passivelink.engine.simulate import simulate
from passivelink.paper.ndof_study import rotated, rotation_matrix
from passivelink.plants.builtin import master_advance, plant_work, slave_advance
from passivelink.scenario.config import Scenario
from passivelink.scenario.loader import load_scenario
from passivelink.scenario.overrides import ScenarioError

# Axis 1 has the smallest zero-order-hold damping limit: the master PC cap of a diagonal device is
# that of its weakest axis (controllers/base.master_damping_cap), so axis 1 has the 1-DOF cap.
MASSES = [0.02, 0.01, 0.015]
VISCOSITIES = [10.0, 4.0, 7.0]
R = rotation_matrix()


def _anisotropic(sc, *, masses=MASSES, viscosities=VISCOSITIES):
    """sc (3-DOF) with diagonal devices of the given per-axis masses and viscosities."""
    changes = {}
    for side in ("master", "slave"):
        changes[f"{side}.mass_per_axis_kg"] = list(masses)
        changes[f"{side}.viscosity_per_axis_Ns_per_m"] = list(viscosities)
    return sc.with_(changes)


def _rotated_devices(sc, Rm):
    """sc with each per-axis device D replaced by the full matrices Rm D Rm^T (the same device
    seen in a frame rotated by Rm)."""
    changes = {}
    for side in ("master", "slave"):
        dev = getattr(sc, side)
        changes[f"{side}.mass_per_axis_kg"] = None
        changes[f"{side}.viscosity_per_axis_Ns_per_m"] = None
        changes[f"{side}.mass_matrix_kg"] = (Rm @ np.asarray(dev.mass_matrix(3)) @ Rm.T).tolist()
        changes[f"{side}.viscosity_matrix_Ns_per_m"] = (Rm @ np.asarray(dev.viscosity_matrix(3)) @ Rm.T).tolist()
    return sc.with_(changes)


# --- the parameter vector ---------------------------------------------------------------------------
def test_per_axis_values_and_matrices_fill_the_device_blocks():
    sc = _rotated_devices(_anisotropic(load_scenario("free-motion-3d")), R)
    p = pack_params(sc)
    M = np.asarray(sc.master.mass_matrix(3))
    for i in range(3):
        assert p[L.P_MASTER + i * L.DEVICE_STRIDE + L.D_MASS] == M[i, i]
    c = L.COUPLING.view(p[L.P_MASTER_COUPLING:L.P_MASTER_COUPLING + L.COUPLING.width])
    assert c["coupled"] == 1.0
    np.testing.assert_array_equal(c["mass_offdiag"], [M[0, 1], M[0, 2], M[1, 2]])
    iso = pack_params(load_scenario("free-motion-3d"))
    assert iso[L.P_MASTER_COUPLING + L.DC_COUPLED] == 0.0 and iso[L.P_SLAVE_COUPLING + L.DC_COUPLED] == 0.0


# --- a diagonal device through the coupled solve -----------------------------------------------------
finite = st.floats(-1.0, 1.0)


@settings(max_examples=60, deadline=None)
@given(x=st.lists(st.floats(-0.02, 0.02), min_size=3, max_size=3), v=st.lists(finite, min_size=3, max_size=3),
       f0=st.lists(st.floats(-5, 5), min_size=3, max_size=3), c=st.lists(st.floats(0, 20), min_size=3, max_size=3),
       k=st.lists(st.floats(0, 300), min_size=3, max_size=3), limit=st.sampled_from([float("inf"), 0.5]),
       ref=st.lists(finite, min_size=6, max_size=6))
def test_a_diagonal_device_through_the_coupled_solve_gives_the_per_axis_doubles(x, v, f0, c, k, limit, ref):
    # The coupled path (taken by a device with off-diagonal entries) on a diagonal device: the same
    # arithmetic in the same order as the per-axis steps, so the same doubles -- hand, actuator
    # saturation and an axis-aligned wall in contact included.
    sc = _anisotropic(load_scenario("free-motion-3d")).with_({
        "master.force_limit_N": limit, "slave.force_limit_N": limit,
        "environment.walls": [{"position_m": 0.0, "axis": 1, "stiffness_N_per_m": 2000.0}]})
    p_diag = pack_params(sc)
    p_coupled = p_diag.copy()
    p_coupled[L.P_MASTER_COUPLING + L.DC_COUPLED] = 1.0
    p_coupled[L.P_SLAVE_COUPLING + L.DC_COUPLED] = 1.0
    arrays = [np.array(a, dtype=float) for a in (x, v, f0, c, k)]
    fs, xr, vr = np.array(ref[:3]) * 0.1, np.array(ref[3:]) * 0.01, np.array(ref[:3])
    outs = []
    for p in (p_diag, p_coupled):
        m = [np.zeros(3) for _ in range(4)]
        s = [np.zeros(3) for _ in range(4)]
        master_advance(p, 3, *arrays[:2], fs, xr, vr, *arrays[2:], *m, plant_work())
        slave_advance(p, 3, *arrays[:2], *arrays[2:], *s, plant_work())
        outs.append(np.concatenate(m + s))
    np.testing.assert_array_equal(outs[1], outs[0])


def test_an_axis_of_a_diagonal_device_is_the_1dof_device_of_that_axis():
    # Per-axis masses and viscosities, the operator and the wall along y: axis 1 is exactly the
    # 1-DOF run with axis 1's mass and viscosity (the axes of a diagonal device never couple; the
    # PC's cap is the weakest axis's, which is axis 1's here).
    sc1 = load_scenario("random-delay-loss", ["simulation.duration_s=1"])
    sc1 = sc1.with_({f"{s}.{f}": v for s in ("master", "slave")
                     for f, v in (("mass_kg", MASSES[1]), ("viscosity_Ns_per_m", VISCOSITIES[1]))})
    walls = [{**w.model_dump(), "axis": 1} for w in sc1.environment.walls]
    sc3 = _anisotropic(load_scenario("random-delay-loss", ["simulation.duration_s=1"]).with_(
        {"simulation.dof": 3, "operator.direction": [0.0, 1.0, 0.0], "environment.walls": walls}))
    for controller in ("direct", "tdpa"):
        one, three = simulate(sc1, controller), simulate(sc3, controller)
        for col in ("x_m", "v_m", "x_s", "f_e", "f_fb", "f_s"):
            np.testing.assert_array_equal(three[f"{col}.1"], one[col], err_msg=f"{controller} {col}")
            assert np.all(three[f"{col}.0"] == 0.0) and np.all(three[f"{col}.2"] == 0.0)


# --- a full matrix is a rotated diagonal device -------------------------------------------------------
def test_free_response_of_a_full_matrix_device_is_the_rotated_diagonal_response():
    # M = R diag(m) R^T, B = R diag(b) R^T: in the frame y = R^T x the device is diagonal, so from
    # the initial velocity R v0 it moves as R times the diagonal device from v0 (to rounding).
    base = _anisotropic(load_scenario("free-motion-3d", ["simulation.physics_substeps=1"]))
    p_diag, p_full = pack_params(base), pack_params(_rotated_devices(base, R))
    assert p_full[L.P_SLAVE_COUPLING + L.DC_COUPLED] == 1.0
    zeros = np.zeros(3)
    xd, vd = np.zeros(3), np.array([0.3, -0.2, 0.5])
    xf, vf = R @ xd, R @ vd
    w = plant_work()
    peak = scale = 0.0
    for n in range(2000):
        out_d = [np.zeros(3) for _ in range(4)]
        out_f = [np.zeros(3) for _ in range(4)]
        slave_advance(p_diag, 3, xd, vd, zeros, zeros, zeros, *out_d, w)
        slave_advance(p_full, 3, xf, vf, zeros, zeros, zeros, *out_f, w)
        xd, vd, xf, vf = out_d[0], out_d[1], out_f[0], out_f[1]
        peak = max(peak, float(np.max(np.abs(R @ xd - xf))))
        scale = max(scale, float(np.max(np.abs(xd))))
        if n == 9:  # after 2 ms the axes have decayed at their own rates b_i/m_i: really anisotropic
            assert np.ptp(vd / np.array([0.3, -0.2, 0.5])) > 0.05  # measured 0.078
    assert peak < 1e-10 * scale


@pytest.mark.parametrize("controller", ["direct", "wave"])
def test_rotating_a_scenario_with_a_full_matrix_device_rotates_its_trace(controller):
    # The diagonal devices of per-axis masses on the oblique wall, against the same scenario seen in
    # a frame rotated by R: the devices are then full matrices R D R^T, the operator direction and
    # the wall rotated. direct and wave act per axis with isotropic gains, the hand is isotropic,
    # so the trace rotates, to rounding (in contact the wall and the mass matrix are coupled).
    sc = _anisotropic(load_scenario("oblique-wall-200ms", ["simulation.duration_s=3"]))
    a = simulate(sc, controller)
    b = simulate(_rotated_devices(rotated(sc, R), R), controller)
    assert not a.diverged and not b.diverged
    assert np.max(np.abs(a["f_e.0"])) > 0.1  # it reached the wall
    for col in ("x_m", "x_s", "f_e", "f_fb"):
        va = np.stack([a[f"{col}.{i}"] for i in range(3)], axis=1)
        vb = np.stack([b[f"{col}.{i}"] for i in range(3)], axis=1)
        dev = float(np.max(np.abs(va @ R.T - vb)) / np.max(np.abs(va)))
        assert dev < 1e-9, (col, dev)


# --- the zero-order-hold damping limit of a matrix device ---------------------------------------------
def test_the_zoh_damping_limit_of_a_matrix_device():
    dt = 2e-4
    for m, b in ((0.01, 10.0), (0.2, 2.0), (0.05, 0.0)):
        assert zoh_damping_limit_matrix([[m]], [[b]], dt) == pytest.approx(zoh_damping_limit(m, b, dt), rel=1e-9)
    M = R @ np.diag(MASSES) @ R.T
    B = R @ np.diag(VISCOSITIES) @ R.T
    smallest = min(zoh_damping_limit(m, b, dt) for m, b in zip(MASSES, VISCOSITIES))
    assert zoh_damping_limit_matrix(M, B, dt) == pytest.approx(smallest, rel=1e-9)
    assert device_zoh_damping_limit(M, B, dt) == pytest.approx(smallest, rel=1e-9)
    assert device_zoh_damping_limit(np.diag(MASSES), np.diag(VISCOSITIES), dt) == smallest
    # the master PC cap follows the device: isotropic as before, per-axis the smallest axis's
    iso = load_scenario("free-motion-3d")
    assert master_damping_cap(iso) == 0.5 * zoh_damping_limit(0.01, 10.0, dt)
    assert master_damping_cap(_anisotropic(iso)) == 0.5 * smallest


def test_r_passivity_of_a_matrix_device_is_checked_on_its_eigenvalues():
    sc = _rotated_devices(_anisotropic(load_scenario("free-motion-3d")), R)
    assert check_r_passivity(sc, "proposed") == []  # b_i >= lambda m_i on every eigen-axis
    weak = sc.with_({"gains.lambda_per_s": 500.0})  # lambda m = 5 > b = 4 on the 10 g axis
    warnings = check_r_passivity(weak, "proposed")
    assert len(warnings) == 2 and "smallest eigenvalue" in warnings[0]


# --- validation ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("changes, message", [
    ({"master.mass_matrix_kg": [[0.01, 0.02, 0], [0.02, 0.01, 0], [0, 0, 0.01]]}, "'master': mass_matrix_kg must be positive definite"),
    ({"slave.viscosity_matrix_Ns_per_m": [[1, 2, 0], [2.5, 1, 0], [0, 0, 1]]}, "'slave': viscosity_matrix_Ns_per_m must be symmetric"),
    ({"slave.viscosity_matrix_Ns_per_m": [[1, 2, 0], [2, 1, 0], [0, 0, 1]]}, "viscosity_matrix_Ns_per_m must be positive semidefinite"),
    ({"master.mass_matrix_kg": [[0.01, 0], [0, 0.01]]}, "master.mass_matrix_kg has 2 rows; simulation.dof = 3 needs 3"),
    ({"master.mass_matrix_kg": [[0.01, 0, 0], [0, 0.01], [0, 0, 0.01]]}, "mass_matrix_kg must be square"),
    ({"slave.local_damping_per_axis_Ns_per_m": [1.0, 2.0]}, "slave.local_damping_per_axis_Ns_per_m has 2 values"),
    ({"master.mass_per_axis_kg": [0.01, 0.01, 0.01], "master.mass_matrix_kg": np.eye(3).tolist()}, "give mass_per_axis_kg or mass_matrix_kg, not both"),
    ({"master.mass_per_axis_kg": [0.01, -1.0, 0.01]}, "master.mass_per_axis_kg.1"),
])
def test_bad_device_matrices_are_one_line_errors_naming_the_field(changes, message):
    with pytest.raises(ScenarioError) as err:
        load_scenario("free-motion-3d").with_(changes)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_the_cli_refuses_a_bad_matrix_with_exit_2_and_one_line(tmp_path):
    r = subprocess.run([sys.executable, "-m", "passivelink", "run", "free-motion-3d", "--out", str(tmp_path / "o"),
                        "--set", "master.mass_matrix_kg=[[0.01, 0.02, 0], [0.02, 0.01, 0], [0, 0, 0.01]]"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "mass_matrix_kg must be positive definite" in r.stderr
    assert not (tmp_path / "o").exists()


def test_isotropic_scenarios_have_no_per_axis_fields():
    sc = Scenario()
    assert sc.master.isotropic and sc.master.mass_matrix(2) == [[0.01, 0.0], [0.0, 0.01]]


def test_the_shipped_anisotropic_example_runs():
    # docs/examples/anisotropic-3d.toml: a full-matrix master, a per-axis slave, waypoints into an
    # oblique wall; every controller stays bounded (measured rms position error 1.5-2.0 mm).
    from pathlib import Path

    sc = load_scenario(str(Path(__file__).resolve().parent.parent / "docs" / "examples" / "anisotropic-3d.toml"))
    p = pack_params(sc)
    assert p[L.P_MASTER_COUPLING + L.DC_COUPLED] == 1.0 and p[L.P_SLAVE_COUPLING + L.DC_COUPLED] == 0.0
    for mode in ("per-axis", "vector"):
        tr = simulate(sc.with_({"passivity.mode": mode}), "proposed")
        assert not tr.diverged
        assert np.max(np.abs(tr["f_e.0"])) > 0.1  # it reached the wall
        assert np.max(np.abs(tr["x_m.2"])) > 0.003  # and the third waypoint's z
