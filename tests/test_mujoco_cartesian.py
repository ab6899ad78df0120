"""The 3-DOF Cartesian MuJoCo slave (plants/mujoco_cartesian.py) on cartesian3-oblique: free-space
mobility and independence of the axes, the oblique plane is the analytic wall (direction and
magnitude of the sensed force, a static push), it runs the same controller code and writes the
same columns as the analytic 3-DOF slave, on both engines and the CLI; bad names are one-line errors."""

import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco", reason="MuJoCo is an optional extra: pip install 'passivelink[mujoco]'")

from passivelink.engine.prepare import pack_params  # noqa: E402
from passivelink.engine.simulate import simulate  # noqa: E402
from passivelink.plants import mujoco as pm  # noqa: E402
from passivelink.plants.base import PlantConfigError  # noqa: E402
from passivelink.plants.mujoco_cartesian import MujocoCartesianPlant  # noqa: E402
from passivelink.plants.scenario_plants import slave_plant  # noqa: E402
from passivelink.scenario import config as cfg  # noqa: E402
from passivelink.scenario.loader import ScenarioError, load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MODEL = "cartesian3-oblique"
EXAMPLE = ROOT / "docs" / "examples" / "oblique-wall-mujoco-3d.toml"
# the analytic wall of oblique-wall-200ms: normal into the wall, a point of its surface, K, B
NORMAL = np.array([math.cos(math.radians(30)), math.sin(math.radians(30)), 0.0])
POINT = np.array([0.010, 0.0, 0.0])
K_WALL, B_WALL = 2000.0, 2.0
MASS, VISC = 0.01, 10.0  # the default slave device, per axis


def scenario(**mujoco_spec) -> cfg.Scenario:
    spec = {"model": MODEL, "joints": ["x", "y", "z"], **mujoco_spec}
    return cfg.Scenario(simulation=cfg.Simulation(dof=len(spec["joints"])),
                        environment=cfg.Environment(kind="mujoco", mujoco=cfg.MujocoModel(**spec)))


def plant(substeps=2, **spec) -> MujocoCartesianPlant:
    sc = scenario(**spec)
    return MujocoCartesianPlant(sc.environment.mujoco, pack_params(sc), substeps)


def place(p, x, v=(0.0, 0.0, 0.0)):
    p.data.qpos[p.qadr], p.data.qvel[p.dofs] = x, v
    p._fresh = False


def test_shipped_plane_is_the_matched_kelvin_voigt_wall_and_the_stage_is_the_default_slave():
    """The file's solref is kelvin_voigt_solref's (probed along the contact normal); the carriage's
    mass matrix is m I (no inertial coupling) with the default slave's mass and viscosity per axis;
    the plane's normal and position are the analytic wall's (its contact distance at qpos0 is the
    analytic distance n . (p - x))."""
    m = pm.load_model(MODEL)
    k_ref, b_ref = pm.kelvin_voigt_solref(m, K_WALL, B_WALL)
    assert m.pair_solref[0] == pytest.approx([k_ref, b_ref], rel=1e-9)
    assert m.pair_solimp[0][:2] == pytest.approx([1e-4, 1e-4])
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    np.testing.assert_allclose(M, MASS * np.eye(3), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(m.dof_damping, [VISC] * 3)
    assert cfg.Device().mass_kg == MASS and cfg.Device().viscosity_Ns_per_m == VISC
    wall = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "wall")
    np.testing.assert_allclose(-d.geom_xmat[wall].reshape(3, 3)[:, 2], NORMAL, atol=1e-15)  # plane z = -n
    dist = mujoco.mj_geomDistance(m, d, int(m.pair_geom1[0]), int(m.pair_geom2[0]), 1.0, None)
    assert dist == pytest.approx(NORMAL @ POINT, rel=1e-12)
    # the built-in scenario's wall is this one
    w = load_scenario("oblique-wall-200ms").environment.walls[0]
    point, normal = w.geometry(3)
    np.testing.assert_allclose(normal, NORMAL, atol=1e-15)
    np.testing.assert_allclose(point, POINT, atol=1e-15)
    assert (w.stiffness_N_per_m, w.damping_Ns_per_m) == (K_WALL, B_WALL)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_free_space_mobility_per_axis_and_no_coupling(axis, tmp_path):
    """Oracle, in free space from rest, a force F on one axis for one period of N sub-steps:
    without joint damping MuJoCo's semi-implicit Euler gives v = a dt and x = a dt^2 (N + 1) / (2N)
    with a = F / m; with the joint's damping b (integrated implicitly) v_j+1 = (v_j + h F / m) /
    (1 + h b / m), x_j+1 = x_j + h v_j+1. The other axes do not move (exactly 0)."""
    F, n_sub = 0.3, 4
    undamped = tmp_path / "undamped.xml"
    undamped.write_text(pm.model_path(MODEL).read_text().replace('damping="10"', 'damping="0"'))
    for model, b in ((str(undamped), 0.0), (MODEL, VISC)):
        p = plant(substeps=n_sub, model=model)
        start = np.array([-0.05, -0.02, 0.01])  # 5 cm clear of the plane
        place(p, start)
        f0 = np.zeros(3)
        f0[axis] = F
        applied = p.command(0, f0, np.zeros(3), np.zeros(3))
        np.testing.assert_array_equal(applied, f0)
        x, v = p.state()
        h = p.dt / n_sub
        vj = xj = 0.0
        for _ in range(n_sub):
            vj = (vj + h * F / MASS) / (1.0 + h * b / MASS)
            xj += h * vj
        if b == 0.0:
            a = F / MASS
            assert vj == pytest.approx(a * p.dt, rel=1e-12)
            assert xj == pytest.approx(a * p.dt ** 2 * (n_sub + 1) / (2 * n_sub), rel=1e-12)
        assert v[axis] == pytest.approx(vj, rel=1e-9)
        assert x[axis] - start[axis] == pytest.approx(xj, rel=1e-9)
        others = [i for i in range(3) if i != axis]
        np.testing.assert_array_equal(x[others], start[others])
        np.testing.assert_array_equal(v[others], 0.0)
        np.testing.assert_array_equal(p.log_values()[2], 0.0)  # no contact force


def test_axes_superpose_in_free_space():
    """Forces on all three axes at once move each axis exactly as that force alone does (ideal-servo
    commands with damping and spring per axis too)."""
    f0, c, k = np.array([0.2, -0.1, 0.05]), np.array([31.0, 5.0, 0.0]), np.array([100.0, 0.0, 400.0])
    start = np.array([-0.05, -0.02, 0.01])
    together = plant(substeps=3)
    place(together, start)
    for n in range(20):
        together.command(n, f0, c, k)
    for i in range(3):
        alone = plant(substeps=3)
        place(alone, start)
        mask = np.eye(3)[i]
        for n in range(20):
            alone.command(n, f0 * mask, c * mask, k * mask)
        assert together.state()[0][i] == pytest.approx(alone.state()[0][i], rel=1e-12, abs=1e-18)
        assert together.state()[1][i] == pytest.approx(alone.state()[1][i], rel=1e-12, abs=1e-18)


@pytest.mark.parametrize("force_sensor", ["tool_ft", ""])
def test_contact_force_is_along_the_normal_and_is_the_analytic_wall_force(force_sensor):
    """Oracle: at a penetration d along the normal (plus any tangential offset) and a normal
    velocity u the analytic wall pushes back K d + B u along its normal; the sensed force (the force
    the slave applies, world axes) is that along +n within 0.2 % and 1e-3 deg, whether read by the
    tool's force sensor or as the constraint force on the joints."""
    p = plant(force_sensor=force_sensor)
    tangent = np.array([-NORMAL[1], NORMAL[0], 0.0])
    for depth, u, slide in ((1e-3, 0.0, 0.0), (2.5e-4, 0.0, 3e-3), (1e-3, 0.05, -2e-3), (5e-4, 0.0, 0.0)):
        x = POINT + depth * NORMAL + slide * tangent + np.array([0.0, 0.0, 4e-3])
        place(p, x, u * NORMAL)
        f = p.force_sensor(0)
        mag = np.linalg.norm(f)
        angle = math.degrees(math.acos(min(1.0, f @ NORMAL / mag)))
        assert angle < 1e-3, (depth, u, angle)
        assert mag == pytest.approx(K_WALL * depth + B_WALL * u, rel=2e-3)
        e0, ec, ek = p.contact(0)
        np.testing.assert_array_equal(e0, f)
        np.testing.assert_array_equal(ec, 0.0)
        np.testing.assert_array_equal(ek, 0.0)
    place(p, POINT - 1e-3 * NORMAL)
    np.testing.assert_array_equal(p.force_sensor(0), 0.0)


def test_sensor_reads_the_constraint_force_of_a_massless_tool():
    p, q = plant(), plant(force_sensor="")
    x = POINT + 7e-4 * NORMAL
    place(p, x)
    place(q, x)
    np.testing.assert_allclose(p.force_sensor(0), q.force_sensor(0), rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(p.sensed_force_world(), -p.data.qfrc_constraint, rtol=1e-9, atol=1e-15)


def test_static_push_into_the_plane_balances_and_a_push_along_x_slides_along_it():
    """Oracle: a constant push F along the normal rests at penetration |F| / K, and the sensor reads
    F (within 0.2 %); a push F along x splits into a normal part held by the wall (penetration
    F . n / K) and a tangential part the frictionless wall lets through: the slave slides along the
    plane at the terminal velocity F_t / b."""
    for push in (1.0 * NORMAL, np.array([0.5, 0.0, 0.0])):
        p = plant()
        x_start = POINT - 1e-4 * NORMAL
        place(p, x_start)
        for n in range(int(round(0.3 / p.dt))):  # 0.3 s: the contact's time constants are <= 6 ms
            p.command(n, push, np.zeros(3), np.zeros(3))
        x, v = p.state()
        f_n = push @ NORMAL
        f_t = push - f_n * NORMAL
        assert (x - POINT) @ NORMAL == pytest.approx(f_n / K_WALL, rel=2e-3)
        np.testing.assert_allclose(v, f_t / VISC, rtol=2e-3, atol=1e-9)
        np.testing.assert_allclose(p.force_sensor(0), f_n * NORMAL, rtol=2e-3, atol=1e-6)
        np.testing.assert_allclose(p.log_values()[2], f_n * NORMAL, rtol=2e-3, atol=1e-6)


def test_command_saturates_each_axis_at_the_force_limit():
    sc = scenario().with_({"slave.force_limit_N": 0.5})
    p = MujocoCartesianPlant(sc.environment.mujoco, pack_params(sc), 2)
    np.testing.assert_array_equal(p.command(0, np.array([3.0, -3.0, 0.2]), np.zeros(3), np.zeros(3)), [0.5, -0.5, 0.2])
    np.testing.assert_array_equal(p.command(1, np.array([math.nan, 0.1, -0.1]), np.zeros(3), np.zeros(3)), [0.0, 0.1, -0.1])


def test_one_axis_of_the_stage_plant_equals_the_one_axis_plant_on_slide_wall():
    """joints = ["x"] on slide-wall: the Cartesian plant on one axis (floats) is the 1-DOF MuJoCo
    plant to the last bit, on a run into the wall (both renderings)."""
    base = load_scenario("wall-contact", ["simulation.duration_s=0.6", "operator.reference.segments.0.duration_s=0.05",
                                          "operator.reference.segments.1.duration_s=0.2",
                                          "channel.forward.delay.value_s=0.02", "channel.backward.delay.value_s=0.02"])
    for rendering in ("ideal-servo", "sampled"):
        sc = base.with_({"control.rendering": rendering, "environment.walls": []})
        one = sc.model_copy(update={"environment": cfg.Environment(kind="mujoco", mujoco=cfg.MujocoModel(model="slide-wall"))})
        stage = sc.model_copy(update={"environment": cfg.Environment(
            kind="mujoco", mujoco=cfg.MujocoModel(model="slide-wall", joints=["x"]))})
        assert type(slave_plant(stage, pack_params(stage))) is MujocoCartesianPlant
        a, b = simulate(one, "proposed"), simulate(stage, "proposed")
        assert np.nanmax(a["f_e"]) > 0.05  # it pressed the wall
        assert a.columns == b.columns
        assert all(np.array_equal(a[c], b[c], equal_nan=True) for c in a.columns)


def short_oblique(**changes):
    """oblique-wall-200ms on the MuJoCo stage, shortened: the slave presses the plane from ~0.25 s."""
    sc = load_scenario(str(EXAMPLE), ["simulation.duration_s=0.5", "operator.reference.segments.0.duration_s=0.05",
                                      "operator.reference.segments.1.duration_s=0.2",
                                      "channel.forward.delay.value_s=0.02", "channel.backward.delay.value_s=0.02"])
    return sc.with_(changes) if changes else sc


@pytest.mark.parametrize("controller, mode", [("proposed", "vector"), pytest.param("tdpa", "per-axis", marks=pytest.mark.slow),
                                              pytest.param("direct", "per-axis", marks=pytest.mark.slow)])
def test_runs_in_simulate_on_both_engines_bit_identical_with_the_analytic_columns(controller, mode):
    sc = short_oblique(**{"passivity.mode": mode})
    assert type(slave_plant(sc, pack_params(sc))) is MujocoCartesianPlant
    ref = simulate(sc, controller, engine="reference")
    comp = simulate(sc, controller, engine="compiled")
    analytic = simulate(load_scenario("oblique-wall-200ms", ["simulation.duration_s=0.01", f"passivity.mode={mode}"]),
                        controller)
    assert ref.columns == analytic.columns
    assert all(np.array_equal(ref[c], comp[c], equal_nan=True) for c in ref.columns)
    f_e = np.stack([ref[f"f_e.{i}"] for i in range(3)], axis=1)
    assert not ref.diverged and np.max(np.linalg.norm(f_e, axis=1)) > 0.1  # it pressed the plane
    assert np.all(np.isfinite(ref["x_s.1"])) and np.nanmax(np.abs(ref["x_s.1"])) > 1e-4  # the wall pushed it along y


def test_cli_run_and_compare_on_the_example(tmp_path):
    """(0.7 s: the n-DOF metrics need a run longer than twice metrics.free_motion_guard_s.)"""
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "passivelink", "run", str(EXAMPLE), "--out", str(out),
                        "--set", "simulation.duration_s=0.7"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert (out / "trace.parquet").exists()
    cmp_out = tmp_path / "cmp"
    r = subprocess.run([sys.executable, "-m", "passivelink", "compare", str(EXAMPLE), "-c", "tdpa,direct",
                        "--out", str(cmp_out), "--set", "simulation.duration_s=0.7"], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert (cmp_out / "tdpa.parquet").exists() and (cmp_out / "direct.parquet").exists()


@pytest.mark.parametrize("override, field", [
    (["environment.mujoco.joints=[]"], "environment.mujoco.joints"),
    (['environment.mujoco.joints=["x","y"]'], "environment.mujoco.joints"),
    (["environment.mujoco.joints=[]", "environment.mujoco.site=tool_ft"], "environment.mujoco.site"),
    (["environment.mujoco.site=tool_ft"], "'environment.mujoco': joints (a Cartesian stage's slide joints) and site"),
])
def test_config_refuses_a_mujoco_slave_without_one_joint_per_axis(override, field):
    with pytest.raises(ScenarioError) as exc:
        load_scenario(str(EXAMPLE), override)
    assert field in str(exc.value) and "\n" not in str(exc.value).strip()


@pytest.mark.parametrize("spec, field", [
    ({"model": "slide-wall"}, "environment.mujoco.joints.1 'y'"),  # a one-axis model on three axes
    ({"joints": ["x", "y", "wrist"]}, "environment.mujoco.joints.2 'wrist'"),
    ({"joints": ["x", "x", "z"]}, "environment.mujoco.joints.1 'x'"),
    ({"force_sensor": "wrist"}, "environment.mujoco.force_sensor 'wrist'"),
])
def test_bad_names_are_one_line_errors_naming_the_field(spec, field):
    with pytest.raises(PlantConfigError) as exc:
        plant(**spec)
    msg = str(exc.value)
    assert msg.startswith(field) and "\n" not in msg


def test_cli_a_one_axis_model_on_three_axes_exits_2_and_writes_nothing(tmp_path):
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "passivelink", "run", str(EXAMPLE), "--out", str(out),
                        "--set", "environment.mujoco.model=slide-wall"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("error: environment.mujoco.joints.1 'y'"), r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists() or not any(out.iterdir())
    r = subprocess.run([sys.executable, "-m", "passivelink", "run", str(EXAMPLE), "--out", str(out),
                        "--set", "environment.mujoco.joints=[]"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "environment.mujoco.joints" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.slow
# the table's runs in two halves, so that they run on two workers (each ~20 s of CPU)
@pytest.mark.parametrize("half", [0, 1])
def test_crosscheck_against_the_analytic_oblique_wall_and_the_doc_table_is_current(half):
    """The cross-check of docs/plants.md (paper/plant_check_ndof.py): per controller and mode the
    MuJoCo plane and the analytic wall agree (onsets within 2 ms, rms |f_e| difference < 5 % of its
    peak, f_e along the normal within 1 deg), and the doc shows these numbers."""
    from passivelink.paper.plant_check_ndof import RUNS, crosscheck, doc_section

    runs = RUNS[:3] if half == 0 else RUNS[3:]
    results = crosscheck(runs)
    for key, r in results.items():
        assert not r["diverged"], (key, r)
        assert r["holds_above_grazing"], (key, r)
        assert r["max_onset_difference_s"] <= 0.002 and r["rms_over_peak"] < 0.05, (key, r)
        assert r["direction_error_mujoco_deg"] < 1.0 and r["direction_error_analytic_deg"] < 1.0, (key, r)
    doc = (ROOT / "docs" / "plants.md").read_text()
    section = re.search(r"<!-- BEGIN crosscheck-3dof -->\n(.*?)<!-- END crosscheck-3dof -->", doc, re.S)
    assert section is not None
    # the doc's table is doc_section of all RUNS: its header, then one row per run in RUNS' order
    mine = doc_section(results).splitlines()
    table = section.group(1).splitlines()
    head = len(mine) - len(runs)
    assert table[:head] == mine[:head] and len(table) == head + len(RUNS)
    first = 0 if half == 0 else 3
    assert table[head + first:head + first + len(runs)] == mine[head:]


def test_a_sweep_of_the_3d_mujoco_slave_gives_the_ndof_metrics_of_single_runs():
    # The batch engine cannot call MuJoCo: sweep runs such chunks through engine/object_sweep, which
    # must fill the same n-DOF metric vector (NDOF_METRIC_NAMES) as the batch kernel does.
    from passivelink.analysis.metrics import NDOF_METRIC_NAMES, trace_ndof_metric_vector
    from passivelink.engine.object_sweep import run_chunk_objects
    from passivelink.scenario.loader import load_raw
    from passivelink.sweep.grid import parse_grids
    from passivelink.sweep.runner import chunk_spec, plan_sweep

    raw = load_raw(str(EXAMPLE), ["simulation.duration_s=0.5", "operator.reference.segments.0.duration_s=0.01",
                                  "operator.reference.segments.1.duration_s=0.3",
                                  "channel.forward.delay.value_s=0.02", "channel.backward.delay.value_s=0.02"])
    plan = plan_sweep(raw, parse_grids(["passivity.mode=per-axis,vector"]), ["proposed"], 1)
    assert plan.plant_objects and plan.metric_names == NDOF_METRIC_NAMES
    res = run_chunk_objects(chunk_spec(plan, 0, plan.n_runs))
    assert res.metrics.shape == (2, len(NDOF_METRIC_NAMES))
    for i in range(plan.n_runs):
        tr = simulate(plan.run_scenario(i), "proposed", engine="compiled")
        np.testing.assert_array_equal(res.metrics[i], trace_ndof_metric_vector(tr))
    assert np.isfinite(res.metrics[:, NDOF_METRIC_NAMES.index("rms_position_error_m")]).all()


def test_the_live_slave_node_drives_the_3d_mujoco_slave_in_a_dry_run(tmp_path):
    # The node's n-DOF loop (live/node.py) around this plant, in lockstep: the dry run compares the
    # merged trace with simulate() to the last bit and says so.
    r = subprocess.run([sys.executable, "-m", "passivelink", "node", "slave", str(EXAMPLE), "--dry-run",
                        "--set", "simulation.duration_s=0.4", "--set", "operator.reference.segments.0.duration_s=0.01",
                        "--out", str(tmp_path / "dry")], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "merged trace equal to simulate() to the last bit" in r.stdout
    assert (tmp_path / "dry" / "slave.parquet").exists()
