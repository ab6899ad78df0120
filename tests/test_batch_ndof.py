"""The batch engine and `sweep` in n-DOF: the same loop and the same metric function as simulate().

Tolerance: none where the same code runs (batch vs simulate(), compiled vs interpreted metrics:
bit for bit). The n-DOF metric vector against the 1-DOF one on a run whose motion is along one
axis: 1e-14 relative (the same definitions; the norms of vectors with two zero components are the
absolute values exactly, the tolerance only covers the order of sums being the same).
"""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from passivelink.analysis.metrics import (METRIC_NAMES, NDOF_EXTRA_METRICS, NDOF_METRIC_NAMES, PER_AXIS_ONLY,
                                          axis_array, metric_vector, metrics, ndof_metrics_from_vector,
                                          trace_ndof_metric_vector)
from passivelink.cli.main import main
from passivelink.engine.batch import ChunkSpec, run_chunk, simulate_batch
from passivelink.engine.simulate import simulate
from passivelink.scenario.loader import load_raw, load_scenario
from passivelink.sweep.grid import GridError, parse_grids
from passivelink.sweep.runner import plan_sweep, run_sweep

CONTROLLERS = ("direct", "wave", "tdpa", "r-passivity", "power-pc", "proposed")
MODES = ("per-axis", "vector")


def oblique(duration_s: float = 0.3):
    """oblique-wall-200ms made short and eventful: a 3 Hz sinusoid along x into the 30 deg wall at
    2 mm, a uniform 5-20 ms delay each way, 10 % loss forward (drawn in the kernel)."""
    return load_scenario("oblique-wall-200ms", [f"simulation.duration_s={duration_s}"]).with_({
        "operator.reference": {"kind": "sinusoid", "amplitude_m": 0.006, "frequency_hz": 3.0},
        "environment.walls.0.point_m": [0.002, 0.0, 0.0],
        "channel.forward.delay": {"kind": "uniform", "low_s": 0.005, "high_s": 0.02},
        "channel.backward.delay": {"kind": "uniform", "low_s": 0.005, "high_s": 0.02},
        "channel.forward.loss": {"kind": "bernoulli", "probability": 0.1},
        "channel.max_delay_s": 0.05,
    })


@pytest.fixture(scope="module")
def every_controller_and_mode():
    sc = oblique()
    scs, ctrls = [], []
    for c in CONTROLLERS:
        for mode in MODES:
            scs.append(sc.with_({"passivity.mode": mode, "simulation.seed": len(scs)}))
            ctrls.append(c)
    res = simulate_batch(scs, ctrls, keep=tuple(range(len(scs))))
    return scs, ctrls, res


def test_batch_ndof_runs_equal_simulate_for_every_controller_and_mode(every_controller_and_mode):
    scs, ctrls, res = every_controller_and_mode
    assert res.metrics.shape == (len(scs), len(NDOF_METRIC_NAMES))
    contact = 0
    for i, (sc, c) in enumerate(zip(scs, ctrls)):
        tr = simulate(sc, c)
        assert np.array_equal(res.traces[i], tr.array, equal_nan=True), (c, sc.passivity.mode)
        assert res.rows[i] == tr.array.shape[0] == sc.n_steps
        assert np.array_equal(res.metrics[i], trace_ndof_metric_vector(tr), equal_nan=True), (c, sc.passivity.mode)
        m = metrics(tr)  # the public dict: its scalar keys are the batch row's
        got = ndof_metrics_from_vector(res.metrics[i])
        assert {k: m[k] for k in NDOF_METRIC_NAMES} == got
        assert all(got[k] is None for k in PER_AXIS_ONLY) and len(m["per_axis"]) == 3
        contact += got["contact_onsets"] > 0
    assert contact >= 6  # most runs reach the wall: the contact metrics are exercised


def test_ndof_metric_vector_compiled_equals_interpreted(every_controller_and_mode):
    scs, ctrls, _ = every_controller_and_mode
    direction = pc_energy = 0
    for sc, c in zip(scs, ctrls):
        tr = simulate(sc, c)
        a = trace_ndof_metric_vector(tr, compiled=True)
        b = trace_ndof_metric_vector(tr, compiled=False)
        assert np.array_equal(a, b, equal_nan=True), (c, sc.passivity.mode)
        direction += np.isfinite(a[NDOF_METRIC_NAMES.index("contact_force_direction_error_deg")])
        pc_energy += np.isfinite(a[NDOF_METRIC_NAMES.index("pc_dissipated_energy_J")])
    assert direction >= 6 and pc_energy >= 4  # the n-DOF-only metrics are exercised too


@pytest.mark.parametrize("controller", ["tdpa", "proposed"])
def test_ndof_metrics_of_motion_along_one_axis_are_the_1dof_metrics(controller):
    # Oracle: a wall normal to x and the hand along x leave y and z at rest, so every norm is the
    # absolute value of the x component and the n-DOF metrics are metric_vector's of axis 0 where
    # the definitions agree (the free-motion rate pairs and the clipped force-tracking send row
    # differ by definition and are left out).
    sc = oblique(0.6).with_({"environment.walls.0.normal": [1.0, 0.0, 0.0]})
    tr = simulate(sc, controller)
    assert np.all(tr.array[:, tr.columns.index("x_s.1")] == 0.0)
    vec = trace_ndof_metric_vector(tr)
    m = sc.metrics
    one = metric_vector(np.ascontiguousarray(axis_array(tr, 0)), tr.diverged, tr.controller_info.passivity_code,
                        sc.simulation.dt_s, m.contact_threshold_N, m.free_motion_guard_s, m.energy_eps_J,
                        m.power_eps_W, m.chatter_threshold_N, m.hf_cutoff_hz)
    same = ("rms_position_error_m", "final_position_error_m", "max_position_error_m", "peak_free_motion_feedback_N",
            "peak_feedback_rate_N_per_s", "passivity_violations", "diverged", "operator_energy_min_J",
            "actuator_net_energy_J", "contact_onsets")
    for name in same:
        k = METRIC_NAMES.index(name)
        np.testing.assert_allclose(vec[k], one[k], rtol=1e-14, atol=0, err_msg=name)
    assert vec[METRIC_NAMES.index("contact_onsets")] >= 1
    # the felt force along a wall normal to x is along x: 0 deg off the normal where it has f_e's
    # sign, 180 deg where it has the other, so the mean is 180 x the share of opposed rows
    f_fb, f_e, x_s = (tr.array[:, tr.columns.index(c)] for c in ("f_fb.0", "f_e.0", "x_s.0"))
    rows = (np.abs(f_e) > m.contact_threshold_N) & (x_s > 0.002) & (f_fb != 0.0)
    assert rows.sum() > 50
    np.testing.assert_allclose(vec[NDOF_METRIC_NAMES.index("contact_force_direction_error_deg")],
                               180.0 * np.count_nonzero(f_fb[rows] < 0) / rows.sum(), rtol=1e-12)


def test_one_dof_vector_mode_runs_in_the_batch_as_in_simulate():
    # the kernel is chosen by the variant of passivity.mode also on one axis (as simulate() does)
    sc = load_scenario("wall-contact", ["simulation.duration_s=0.3", "passivity.mode=\"vector\""])
    res = simulate_batch([sc, sc], ["proposed", "tdpa"], keep=(0, 1))
    assert res.metrics.shape == (2, len(METRIC_NAMES))
    for i, c in enumerate(("proposed", "tdpa")):
        tr = simulate(sc, c)
        assert np.array_equal(res.traces[i], tr.array, equal_nan=True), c


def test_a_chunk_may_hold_one_and_three_axis_runs():
    three = oblique(0.2)
    one = load_scenario("wall-contact", ["simulation.duration_s=0.25"])
    res = run_chunk(ChunkSpec(points=(one, three), runs=((0, "tdpa", 1), (1, "tdpa", 2), (1, "proposed", 3))))
    assert res.metrics.shape == (3, len(NDOF_METRIC_NAMES))
    ref1 = simulate(one.with_({"simulation.seed": 1}), "tdpa")
    assert metrics(ref1) == {**{k: v for k, v in ndof_metrics_from_vector(res.metrics[0]).items()
                                if k not in NDOF_EXTRA_METRICS}}
    assert np.all(np.isnan(res.metrics[0, len(METRIC_NAMES):]))
    ref3 = simulate(three.with_({"simulation.seed": 3}), "proposed")
    assert np.array_equal(res.metrics[2], trace_ndof_metric_vector(ref3), equal_nan=True)


SETS = ("--set", "simulation.duration_s=0.3", "--set", "environment.walls.0.point_m=[0.002,0.0,0.0]",
        "--set", 'operator.reference={kind="sinusoid",amplitude_m=0.006,frequency_hz=3.0}')


def test_sweep_over_an_ndof_grid_via_the_cli(tmp_path):
    out = tmp_path / "sweep"
    with pytest.raises(SystemExit) as exc:
        main(["sweep", "oblique-wall-200ms", "-c", "tdpa,proposed", *SETS,
              "--grid", 'passivity.mode="per-axis","vector"',
              "--grid", "environment.walls.0.normal=[0.866,0.5,0],[0.7071,0.7071,0]",  # a vector per value
              "--trace-run", "5", "--no-plots", "--out", str(out)])
    assert exc.value.code == 0
    table = pq.read_table(out / "results.parquet")
    assert table.num_rows == 8
    names = table.column_names
    assert names[names.index("steps") + 1:] == list(NDOF_METRIC_NAMES)
    rows = table.to_pylist()
    # run 5: proposed (runs 4..7), mode "per-axis", the 45 deg normal (last axis fastest)
    r = rows[5]
    assert (r["controller"], r["passivity.mode"], r["seed"]) == ("proposed", "per-axis", 0)
    assert r["environment.walls.0.normal"] == "[0.7071, 0.7071, 0]"
    sc = load_scenario("oblique-wall-200ms", [*SETS[1::2], "environment.walls.0.normal=[0.7071,0.7071,0]"])
    m = metrics(simulate(sc, "proposed"))
    for k in NDOF_METRIC_NAMES:
        assert r[k] == m[k], k
    assert r["contact_onsets"] >= 1
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["controllers"]) == {"tdpa", "proposed"}
    assert "contact_force_direction_error_deg" in summary["controllers"]["proposed"]
    kept = pq.read_table(out / "traces" / "run-5.parquet")
    assert "x_m.2" in kept.column_names


def test_grid_values_may_be_vectors_and_tables():
    (normal, mixed) = parse_grids(["environment.walls.0.normal=[0.866,0.5,0], [0,1,0]",
                                   'a=1,"x,y",{kind="uniform",low_s=0.01,high_s=0.02}'])
    assert normal.values == ([0.866, 0.5, 0], [0, 1, 0])
    assert mixed.values == (1, "x,y", {"kind": "uniform", "low_s": 0.01, "high_s": 0.02})
    with pytest.raises(GridError, match="a value is repeated"):
        parse_grids(["environment.walls.0.normal=[1,0,0],[1,0,0]"])


def test_a_grid_mixing_one_and_more_axes_is_refused():
    raw = load_raw("wall-contact")  # valid on 1 and on 3 axes (the wall and the hand along x)
    raw["simulation"]["duration_s"] = 0.1
    with pytest.raises(GridError, match="simulation.dof: a sweep runs either 1-DOF or n-DOF"):
        plan_sweep(raw, parse_grids(["simulation.dof=1,3"]), ["wave"], 1)


def test_ndof_sweep_in_chunks_equals_one_chunk():
    raw = load_raw("random-delay-loss-3d")
    raw["simulation"]["duration_s"] = 0.2
    plan = plan_sweep(raw, parse_grids(['passivity.mode="per-axis","vector"']), ["proposed", "wave"], 2)
    a = run_sweep(plan, chunk_runs=3)
    b = run_sweep(plan, chunk_runs=8)
    assert a.metrics.shape == (8, len(NDOF_METRIC_NAMES))
    assert np.array_equal(a.metrics, b.metrics, equal_nan=True)
