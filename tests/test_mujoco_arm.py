"""The 7-DOF arm slave (plants/mujoco_arm.py on plants/models/arm7-wall.xml): its tool is driven by
task-space impedance, gravity compensated; it moves along +axis under +F, holds still under F = 0,
and pressed into the wall its F/T sensor reads the commanded push; the example scenario runs."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco", reason="MuJoCo is an optional extra: pip install 'passivelink[mujoco]'")

from passivelink.engine.prepare import pack_params  # noqa: E402
from passivelink.engine.simulate import simulate  # noqa: E402
from passivelink.plants import mujoco_arm as pa  # noqa: E402
from passivelink.plants.base import PlantConfigError  # noqa: E402
from passivelink.scenario import config as cfg  # noqa: E402
from passivelink.scenario.loader import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "docs" / "examples" / "arm-wall-contact.toml"
X_WALL = 0.010  # the wall's face is 10 mm + the tip radius ahead of the home tip: contact at x = 10 mm
DT = 0.001


def arm(substeps=2, force_limit=math.inf, **spec):
    spec = {"model": "arm7-wall", "site": "tool_tip", **spec}
    sc = cfg.Scenario(simulation=cfg.Simulation(dt_s=DT, physics_substeps=substeps),
                      slave=cfg.Device(force_limit_N=force_limit),
                      environment=cfg.Environment(kind="mujoco", mujoco=cfg.MujocoModel(**spec)))
    return pa.MujocoArmPlant(sc.environment.mujoco, pack_params(sc), substeps)


def periods(p, n, f, start=0):
    for k in range(start, start + n):
        p.read(k)
        p.contact(k)
        p.command(k, f, 0.0, 0.0)


def off_axis_error(p):
    """(position error off the axis [m], orientation error [rad]) of the tool from home."""
    p.state()  # forwards the kinematics to the current state
    d = p.data
    dp = d.site_xpos[p.site] - p.p_home
    return (float(np.linalg.norm(dp - p.axis * (p.axis @ dp))),
            float(np.linalg.norm(pa.orientation_error(d.site_xmat[p.site].reshape(3, 3), p.R_home))))


def test_home_pose_and_wall_position():
    """The documented home tip (the Panda's ready pose), the tool pointing down; the tip sphere
    touches the wall exactly when x passes 10 mm."""
    p = arm()
    assert p.p_home == pytest.approx([0.30689, 0.0, 0.49028], abs=1e-5)
    assert p.R_home[:, 2] == pytest.approx([0, 0, -1], abs=1e-9)  # the tool's z axis points down
    m, d = p.model, p.data
    wall = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "wall")
    tip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "tip")
    face = m.geom_pos[wall][0] - m.geom_size[wall][0]
    assert face - m.geom_size[tip][0] - p.p_home[0] == pytest.approx(X_WALL, abs=1e-6)
    assert mujoco.mj_geomDistance(m, d, tip, wall, 1.0, None) == pytest.approx(X_WALL, abs=1e-6)


def test_plus_force_moves_plus_x_with_the_task_space_mobility():
    """Oracle: from rest, F along the axis for one period (held) accelerates the tip at
    a = (J M^-1 J^T)_11 F (the held rows' PD has not yet reacted): v(dt) = a dt and, integrated by
    MuJoCo's semi-implicit Euler in N sub-steps (q' = q + h v'), x(dt) = a dt^2 (N + 1) / (2 N)."""
    n = 10
    for f in (+2.0, -2.0):
        p = arm(substeps=n)
        M = np.zeros((p.model.nv, p.model.nv))
        mujoco.mj_fullM(p.model, p.data, M)
        J = p._jacobian().copy()
        mobility = float((J @ np.linalg.solve(M, J.T))[0, 0])
        periods(p, 1, f)
        x, v = p.state()
        assert x == pytest.approx(mobility * f * DT**2 * (n + 1) / (2 * n), rel=0.01)
        assert v == pytest.approx(mobility * f * DT, rel=0.01)
        periods(p, 50, f, start=1)
        x, v = p.state()
        assert math.copysign(1, x) == math.copysign(1, f) and math.copysign(1, v) == math.copysign(1, f)
        pos_err, rot_err = off_axis_error(p)
        assert pos_err < 1e-4 and rot_err < 2e-3  # the held rows hold (0.1 mm, 2 mrad) while the tip moves


def test_other_axis_is_a_change_of_configuration():
    """The axis is configuration: along world +y the same +F moves the tip toward +y."""
    p = arm(axis=[0.0, 0.5, 0.0])  # normalized by the plant
    periods(p, 50, 2.0)
    x, _ = p.state()  # forwards the kinematics to the current state
    dp = p.data.site_xpos[p.site] - p.p_home
    assert dp[1] > 0 and x == pytest.approx(dp[1], rel=1e-12)
    assert abs(dp[0]) < 1e-4 and abs(dp[2]) < 1e-4


def test_gravity_is_compensated_and_the_tool_holds_still_with_zero_force():
    """F = 0 at home for 2 s: drift below 1 um along the axis and off it, 1 urad in orientation.
    Without qfrc_bias in (A1) the same arm sags by centimetres in 0.5 s (gravity is there)."""
    p = arm()
    periods(p, 2000, 0.0)
    x, v = p.state()
    pos_err, rot_err = off_axis_error(p)
    assert abs(x) < 1e-6 and abs(v) < 1e-6 and pos_err < 1e-6 and rot_err < 1e-6
    q = arm()
    q._bias = np.zeros(q.model.nv)
    periods(q, 500, 0.0)
    q.state()
    assert np.linalg.norm(q.data.site_xpos[q.site] - q.p_home) > 0.01


@pytest.mark.parametrize("push", [1.0, 5.0, 20.0])
def test_steady_push_on_the_wall_reads_the_commanded_force(push):
    """Steady contact: the F/T sensor along the axis, the logged contact force and the plain
    contact-force reading (force_sensor = "") equal the commanded push within 0.5 %."""
    p = arm()
    q = arm(force_sensor="")
    for plant in (p, q):
        periods(plant, 2500, push)
    assert p.state()[0] > X_WALL
    assert p.force_sensor(0) == pytest.approx(push, rel=5e-3)
    assert p.log_values()[2] == pytest.approx(push, rel=5e-3)
    assert q.force_sensor(0) == pytest.approx(push, rel=5e-3)
    pos_err, rot_err = off_axis_error(p)
    assert pos_err < 1e-4 and rot_err < 1e-3
    assert p.force_sensor(0) > 0  # sign: pressing toward +x, the tool applies +f_e


@pytest.mark.parametrize("bad", [False, True])
def test_first_substep_without_a_second_forward_is_mj_step_to_the_bit(bad, tmp_path, monkeypatch):
    """The plant's first physics sub-step (MujocoArmPlant._step_forwarded: mj_step2 on the state
    read's mj_forward computed) is mj_step from that state to the last bit, pressed into the wall
    (a contact in the constraint solver); with a NaN in qpos, MuJoCo's reset is reproduced too."""
    p = arm()
    periods(p, 1500, 20.0)  # the tip on the wall
    p.read(1500)
    assert p.data.ncon > 0
    p.data.qfrc_applied[:] = np.linspace(-1.0, 1.0, p.model.nv)  # a new command since the forward
    if bad:
        p.data.qpos[2] = math.nan
        monkeypatch.chdir(tmp_path)  # MuJoCo writes its warning to MUJOCO_LOG.TXT in the working directory
    ref = mujoco.MjData(p.model)
    mujoco.mj_copyData(ref, p.model, p.data)
    mujoco.mj_step(p.model, ref)
    p._step_forwarded()
    for name in ("qpos", "qvel", "qacc", "qacc_warmstart", "sensordata", "qfrc_applied"):
        assert np.array_equal(getattr(p.data, name), getattr(ref, name)), name
    assert p.data.time == ref.time
    assert np.all(np.isfinite(p.data.qpos))  # a NaN was reset, as mj_step resets it


def test_command_saturates_at_the_force_limit():
    p = arm(force_limit=3.0)
    assert p.command(0, 30.0, 0.0, 0.0) == 3.0
    assert p.command(1, -30.0, 0.0, 0.0) == -3.0
    assert p.command(2, math.nan, 0.0, 0.0) == 0.0


def test_ideal_servo_spring_renders_on_the_axis():
    """Ideal-servo: F = f0 - k x rendered per sub-step; a spring k with a push f0 settles at
    x = f0 / k (in free motion, short of the wall)."""
    p = arm(substeps=4)
    for k in range(4000):
        p.read(k)
        p.command(k, 1.0, 40.0, 200.0)
    assert p.state()[0] == pytest.approx(1.0 / 200.0, rel=1e-3)


@pytest.mark.parametrize("spec, field", [
    ({"site": "wrist"}, "environment.mujoco.site"),
    ({"force_sensor": "tool_ft_torque"}, "environment.mujoco.force_sensor"),
    ({"force_sensor": "nope"}, "environment.mujoco.force_sensor"),
    ({"model": "slide-wall", "site": "tool_ft"}, "environment.mujoco.model"),
])
def test_bad_names_are_one_line_errors(spec, field):
    with pytest.raises(PlantConfigError) as exc:
        arm(**spec)
    assert str(exc.value).startswith(field) and "\n" not in str(exc.value)


@pytest.mark.parametrize("axis, text", [([0, 0, 0], "must be a direction"), ([1, 0], "at least 3"),
                                        ([2, 0, 0], "must be in [-1, 1]")])
def test_bad_axis_is_refused(axis, text):
    from passivelink.scenario.overrides import ScenarioError
    from passivelink.scenario.loader import load_raw, validate

    raw = load_raw(str(EXAMPLE), [f"environment.mujoco.axis={axis}"])
    with pytest.raises(ScenarioError) as exc:
        validate(raw)
    msg = str(exc.value)
    assert "environment.mujoco.axis" in msg and text in msg and "\n" not in msg


def test_example_scenario_slave_mass_is_the_arm_task_space_inertia():
    sc = load_scenario(str(EXAMPLE))
    p = pa.MujocoArmPlant(sc.environment.mujoco, pack_params(sc), sc.simulation.physics_substeps)
    assert p.effective_mass_kg() == pytest.approx(sc.slave.mass_kg, rel=0.01)


def test_example_scenario_runs_on_both_engines_and_in_the_dry_run(tmp_path):
    """Same columns as an analytic run; compiled halves equal the reference; the slave node's dry
    run equals simulate() to the last bit."""
    from passivelink.live.dryrun import dry_run

    sc = load_scenario(str(EXAMPLE), ["simulation.duration_s=1.0"])
    ref = simulate(sc, "wave", engine="reference")
    comp = simulate(sc, "wave", engine="compiled")
    analytic = simulate(load_scenario("wall-contact", ["simulation.duration_s=0.01"]), "wave")
    assert ref.columns == analytic.columns
    assert all(np.array_equal(ref[c], comp[c], equal_nan=True) for c in ref.columns)
    assert np.all(np.isfinite(ref["x_s"])) and np.nanmax(ref["x_s"]) > 0
    rep = dry_run(sc, "wave", "slave", tmp_path / "dry")
    assert rep["dry_run"]["equal_to_simulate"], rep["dry_run"]
    assert (tmp_path / "dry" / "slave.parquet").exists()


def test_cli_run_and_compare_on_the_example_and_a_bad_site_is_one_line(tmp_path):
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "passivelink", "run", str(EXAMPLE), "--out", str(out),
                        "--set", "simulation.duration_s=0.2"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert any(out.glob("*.parquet"))
    cmp_out = tmp_path / "cmp"
    r = subprocess.run([sys.executable, "-m", "passivelink", "compare", str(EXAMPLE), "-c", "wave,direct",
                        "--out", str(cmp_out), "--set", "simulation.duration_s=0.2"], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert (cmp_out / "wave.parquet").exists() and (cmp_out / "direct.parquet").exists()
    bad = tmp_path / "bad"
    r = subprocess.run([sys.executable, "-m", "passivelink", "run", str(EXAMPLE), "--out", str(bad),
                        "--set", "environment.mujoco.site=wrist"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("error: environment.mujoco.site 'wrist'"), r.stderr
    assert not bad.exists() or not any(bad.iterdir())


def test_the_arm_node_measurement_in_the_doc_is_the_saved_one_of_the_current_example():
    """docs/plants.md shows benchmarks/arm_node.json (scripts/measure_arm_node.py --check), measured on
    the example as it is now (rate, sub-steps, controller). Times are reported, never asserted."""
    import json

    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "measure_arm_node.py"), "--check"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    data = json.loads((ROOT / "benchmarks" / "arm_node.json").read_text())
    sc = load_scenario(str(EXAMPLE))
    assert (data["period_s"], data["physics_substeps"], data["controller"]) == \
        (sc.simulation.dt_s, sc.simulation.physics_substeps, sc.controller)
    assert data["live"]["steps"] == round(10.0 / sc.simulation.dt_s) and data["lockstep_cpu"]["equal_to_simulate"]
