"""The MuJoCo slave (plants/mujoco.py): its wall is the analytic wall, its sensor reads what a rig's
would, it runs the same controller code and writes the same columns; bad names are one-line errors."""

import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco", reason="MuJoCo is an optional extra: pip install 'passivelink[mujoco]'")

from passivelink.core import layout as L  # noqa: E402
from passivelink.engine.prepare import pack_params  # noqa: E402
from passivelink.engine.simulate import simulate  # noqa: E402
from passivelink.plants import mujoco as pm  # noqa: E402
from passivelink.plants.mujoco_cartesian import MujocoSlavePlant  # noqa: E402
from passivelink.plants.base import PlantConfigError  # noqa: E402
from passivelink.scenario import config as cfg  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SLIDE_WALL = "slide-wall"
K_WALL, B_WALL, X_WALL = 2000.0, 2.0, 0.010  # the wall-contact scenario's analytic wall


def plant(substeps=10, **spec):
    sc = cfg.Scenario(environment=cfg.Environment(kind="mujoco", mujoco=cfg.MujocoModel(model=SLIDE_WALL, **spec)))
    return MujocoSlavePlant(sc.environment.mujoco, pack_params(sc), substeps)


def test_shipped_wall_solref_is_the_matched_kelvin_voigt_wall():
    m = pm.load_model(SLIDE_WALL)
    k_ref, b_ref = pm.kelvin_voigt_solref(m, K_WALL, B_WALL)
    assert m.pair_solref[0] == pytest.approx([k_ref, b_ref], rel=1e-9)
    assert m.pair_solimp[0][:2] == pytest.approx([1e-4, 1e-4])


def test_wall_static_stiffness_and_damping_match_the_analytic_wall():
    """Oracle: a constant push F into a 2 kN/m wall rests at penetration F / K; the sensed force at
    a penetration d and velocity v is K d + B v (to the 1e-4 of MuJoCo's impedance)."""
    p = plant()
    d = p.data
    for _ in range(int(round(0.3 / p.dt))):  # 0.3 s: the contact's time constant is (B + b) / K ~ 6 ms
        p.command(0, 1.0, 0.0, 0.0)
    x, v = p.state()
    assert x - X_WALL == pytest.approx(1.0 / K_WALL, rel=2e-3)
    assert p.force_sensor(0) == pytest.approx(1.0, rel=2e-3)
    d.qpos[p.qadr[0]], d.qvel[p.dofs[0]] = X_WALL + 1e-3, 0.05
    d.qfrc_applied[p.dofs[0]] = 0.0
    p._fresh = False
    assert p.force_sensor(0) == pytest.approx(K_WALL * 1e-3 + B_WALL * 0.05, rel=2e-3)


def test_force_sensor_reads_the_force_the_slave_applies_along_plus_x():
    """Sign convention: pressed into the wall at +x, the slave applies +f_e; the sensor (massless
    tool) equals the constraint force on the joint; out of contact both are 0."""
    p = plant()
    d = p.data
    d.qpos[p.qadr[0]] = X_WALL + 5e-4
    p._fresh = False
    f_sensor = p.force_sensor(0)
    assert f_sensor > 0 and f_sensor == pytest.approx(-d.qfrc_constraint[p.dofs[0]], rel=1e-9)
    q = plant(force_sensor="")
    q.data.qpos[q.qadr[0]] = X_WALL + 5e-4
    q._fresh = False
    assert q.force_sensor(0) == pytest.approx(f_sensor, rel=1e-9)
    d.qpos[p.qadr[0]] = X_WALL - 1e-3
    p._fresh = False
    assert p.force_sensor(0) == 0.0


def test_free_motion_reaches_the_terminal_velocity_of_the_joint_damping():
    """Oracle: in free motion a constant force F on mass m with viscosity b gives v -> F / b."""
    p = plant()
    p.data.qpos[p.qadr[0]] = -0.5  # far from the wall
    for k in range(200):
        p.read(k)
        p.command(k, 0.1, 0.0, 0.0)
    assert p.state()[1] == pytest.approx(0.1 / 10.0, rel=1e-9)
    assert p.log_values()[2] == 0.0


def test_command_saturates_at_the_force_limit():
    sc = cfg.Scenario(slave=cfg.Device(force_limit_N=0.5),
                      environment=cfg.Environment(kind="mujoco", mujoco=cfg.MujocoModel(model=SLIDE_WALL)))
    p = MujocoSlavePlant(sc.environment.mujoco, pack_params(sc), 5)
    assert p.command(0, 3.0, 0.0, 0.0) == 0.5
    assert p.command(1, -3.0, 0.0, 0.0) == -0.5
    assert p.command(2, math.nan, 0.0, 0.0) == 0.0


def test_mujoco_slave_writes_the_columns_of_the_analytic_slave(scenario_factory):
    sc = scenario_factory(duration_s=0.3, walls=[cfg.Wall(position_m=X_WALL)])
    twin = sc.model_copy(update={"environment": cfg.Environment(kind="mujoco", mujoco=cfg.MujocoModel(model=SLIDE_WALL))})
    a = simulate(sc, "proposed", engine="reference")
    m = simulate(twin, "proposed", engine="reference")
    c = simulate(twin, "proposed", engine="compiled")
    assert m.columns == a.columns and m.array.shape == a.array.shape
    for col in ("x_s", "v_s", "f_e", "f_s", "x_m", "f_fb"):
        assert np.all(np.isfinite(m[col]))
    assert all(np.array_equal(m[k], c[k], equal_nan=True) for k in m.columns)  # compiled halves: same doubles


@pytest.mark.parametrize("spec, field", [
    ({"model": "no-such-model"}, "environment.mujoco.model"),
    ({"model": "/nonexistent/arm.xml"}, "environment.mujoco.model"),
    ({"model": SLIDE_WALL, "joint": "elbow"}, "environment.mujoco.joint"),
    ({"model": SLIDE_WALL, "force_sensor": "wrist"}, "environment.mujoco.force_sensor"),
])
def test_bad_names_are_one_line_errors_naming_the_field(spec, field):
    sc = cfg.Scenario(environment=cfg.Environment(kind="mujoco", mujoco=cfg.MujocoModel(**spec)))
    with pytest.raises(PlantConfigError) as exc:
        MujocoSlavePlant(sc.environment.mujoco, pack_params(sc), 1)
    msg = str(exc.value)
    assert msg.startswith(field) and "\n" not in msg


def test_cli_run_with_a_missing_joint_exits_2_and_writes_nothing(tmp_path):
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "passivelink", "run", "wall-contact", "--out", str(out),
                        "--set", "environment.kind=mujoco", "--set", "environment.walls=[]",
                        "--set", "environment.mujoco.model=slide-wall", "--set", "environment.mujoco.joint=elbow",
                        "--set", "simulation.duration_s=0.05"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    # exactly one line: the error, no status line before it (prepare builds the plant first)
    assert r.stderr.strip().splitlines() == [r.stderr.strip()], r.stderr
    assert r.stderr.startswith("error: environment.mujoco.joint 'elbow'"), r.stderr
    assert not out.exists() or not any(out.iterdir())


def test_mujoco_kind_validation():
    with pytest.raises(ValueError, match="needs an \\[environment.mujoco\\] table"):
        cfg.Environment(kind="mujoco")
    with pytest.raises(ValueError, match="takes its walls from the MJCF"):
        cfg.Environment(kind="mujoco", walls=[cfg.Wall()], mujoco=cfg.MujocoModel(model=SLIDE_WALL))


@pytest.mark.slow
def _crosscheck_labels():
    from passivelink.paper.plant_check import SETTINGS

    return list(SETTINGS)


# one test per settings (the doc's two tables), so that the two ~20 s halves run on two workers
@pytest.mark.parametrize("label", _crosscheck_labels())
def test_crosscheck_against_the_analytic_wall_holds_and_the_doc_table_is_current(label):
    """The issue's criterion per controller (paper/plant_check.py), and docs/plants.md shows these
    numbers (scripts/make_plants_doc.py writes them)."""
    from passivelink.paper.plant_check import SETTINGS, crosscheck, doc_section

    by_controller = crosscheck(settings=SETTINGS[label])
    for name, r in by_controller.items():
        # the MuJoCo twin diverges exactly where the analytic run does; where neither does the
        # criterion holds (grazing touches at the 1 mN threshold aside, listed in the table)
        assert r["diverged_analytic"] == r["diverged_mujoco"], (label, name, r)
        if not r["diverged"]:
            assert r["holds_above_grazing"], (label, name, r)
            assert r["max_onset_difference_s"] <= 0.002 and r["rms_over_peak"] < 0.05, (label, name, r)
    if label == next(iter(SETTINGS)):
        assert not any(r["diverged"] for r in by_controller.values())  # ideal-servo: none
    doc = (ROOT / "docs" / "plants.md").read_text()
    section = re.search(r"<!-- BEGIN crosscheck -->\n(.*?)<!-- END crosscheck -->", doc, re.S)
    assert section is not None
    # the section is one table per settings, in SETTINGS' order (doc_section); this one is current
    assert re.findall(r"^\*\*(.+)\*\*$", section.group(1), re.M) == list(SETTINGS)
    assert doc_section({label: by_controller}) in section.group(1)


def _mujoco_raw():
    from passivelink.scenario.loader import load_raw

    return load_raw("wall-contact", ["environment.kind=mujoco", "environment.walls=[]",
                                     "environment.mujoco.model=slide-wall", "simulation.duration_s=0.4",
                                     "operator.reference.segments.1.duration_s=0.2"])


def test_object_sweep_chunk_gives_the_metrics_of_single_runs():
    from passivelink.analysis.metrics import trace_metric_vector
    from passivelink.engine.object_sweep import run_chunk_objects
    from passivelink.sweep.grid import parse_grids
    from passivelink.sweep.runner import chunk_spec, plan_sweep

    plan = plan_sweep(_mujoco_raw(), parse_grids(["gains.k_pr_Ns_per_m=16,32"]), ["proposed", "direct"], 1,
                      trace_runs=(1,))
    assert plan.plant_objects and plan.n_runs == 4
    res = run_chunk_objects(chunk_spec(plan, 0, plan.n_runs))
    for i in range(plan.n_runs):
        _, ctrl, _ = plan.runs[i]
        tr = simulate(plan.run_scenario(i), ctrl, engine="compiled")
        np.testing.assert_array_equal(res.metrics[i], trace_metric_vector(tr))
        assert res.rows[i] == tr.array.shape[0]
    np.testing.assert_array_equal(res.traces[1], simulate(plan.run_scenario(1), plan.runs[1][1]).array)


@pytest.mark.slow
def test_sweep_of_mujoco_runs_in_a_process_pool_equals_the_chunk_in_process():
    from passivelink.engine.object_sweep import run_chunk_objects
    from passivelink.sweep.grid import parse_grids
    from passivelink.sweep.runner import chunk_spec, plan_sweep, run_sweep

    plan = plan_sweep(_mujoco_raw(), parse_grids(["gains.k_pr_Ns_per_m=16,32"]), ["proposed"], 1)
    res = run_sweep(plan, workers=2)
    assert res.done.all() and not res.interrupted
    np.testing.assert_array_equal(res.metrics, run_chunk_objects(chunk_spec(plan, 0, plan.n_runs)).metrics)


@pytest.mark.parametrize("command", [["sweep", "wall-contact", "--grid", "gains.k_pr_Ns_per_m=16,32"],
                                     ["node", "slave", "wall-contact", "--dry-run"]])
def test_sweep_and_node_with_a_missing_mjcf_name_exit_2_and_write_nothing(tmp_path, command):
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "passivelink", *command, "--out", str(out),
                        "--set", "environment.kind=mujoco", "--set", "environment.walls=[]",
                        "--set", "environment.mujoco.model=slide-wall", "--set", "environment.mujoco.joint=elbow"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    # exactly one line: the error, no status line before it (the dry run builds the plant first)
    assert r.stderr.strip().splitlines() == [r.stderr.strip()], r.stderr
    assert r.stderr.startswith("error: environment.mujoco.joint 'elbow'"), r.stderr
    assert not out.exists()
