"""Sweeps: grid specs, clean errors, the results table, and interrupted sweeps keeping their rows."""

import os
import signal
import threading

import numpy as np
import pyarrow.parquet as pq
import pytest

from passivelink.analysis.metrics import METRIC_NAMES, metrics, metrics_from_vector
from passivelink.cli.main import main
from passivelink.engine.simulate import simulate
from passivelink.scenario.loader import load_raw
from passivelink.sweep import runner
from passivelink.sweep.grid import GridError, grid_points, parse_grid, parse_grids
from passivelink.sweep.results import write_results
from passivelink.sweep.runner import plan_sweep, run_sweep

DELAY = "channel.forward.delay.value_s+channel.backward.delay.value_s"
SHORT = ["--set", "simulation.duration_s=0.3"]


def small_raw(duration=0.3):
    raw = load_raw("stiff-wall-200ms")
    raw["simulation"]["duration_s"] = duration
    return raw


# --- grid specs ------------------------------------------------------------------------------------
def test_range_includes_stop_and_rounds_to_the_written_values():
    ax = parse_grid("channel.forward.delay.value_s=0:0.3:0.1")
    assert ax.values == (0.0, 0.1, 0.2, 0.3)
    assert parse_grid("a.b=1:0:-0.25").values == (1.0, 0.75, 0.5, 0.25, 0.0)
    assert parse_grid("a.b=0:1:0.3").values == (0.0, 0.3, 0.6, 0.9)  # stop off the grid: not included


def test_value_lists_use_set_syntax_and_plus_sets_several_keys():
    ax = parse_grid("controller=\"wave\",\"tdpa\"")
    assert ax.values == ("wave", "tdpa")
    ax = parse_grid(f"{DELAY}=0.05,0.1")
    assert ax.keys == ("channel.forward.delay.value_s", "channel.backward.delay.value_s")
    assert ax.values == (0.05, 0.1) and ax.name == DELAY
    axes = parse_grids(["a.b=1,2", "c.d=1:3:1"])
    assert grid_points(axes) == [(1, 1.0), (1, 2.0), (1, 3.0), (2, 1.0), (2, 2.0), (2, 3.0)]


@pytest.mark.parametrize("spec, needle", [
    ("foo", "no '='"),
    ("a=1:0:0.1", "does not lead from start 1 to stop 0"),
    ("a=0:1:0", "step must be non-zero"),
    ("a=x:1:0.1", "start 'x' is not a number"),
    ("a=0:1", "three numbers"),
    ("a=", "no values"),
    ("a=1,,2", "empty value"),
    ("=1", "empty key"),
    ("a..b=1", "empty part"),
    ("a=1,1", "repeated"),
    ("a=0:1:1e-9", "at most"),
])
def test_bad_grid_specs_are_rejected_with_the_spec_named(spec, needle):
    with pytest.raises(GridError) as exc:
        parse_grid(spec)
    msg = str(exc.value)
    assert needle in msg and repr(spec) in msg and "\n" not in msg


def test_the_same_key_in_two_grids_is_rejected():
    with pytest.raises(GridError, match="already swept"):
        parse_grids(["a.b=1,2", "c.d+a.b=3,4"])


@pytest.mark.parametrize("grid, needle", [
    ("channel.forward.delay.valu_s=0.1,0.2", "unknown key"),
    ("channel.forward.delay.value_s=-0.1,0.1", "must be in [0, 3600] s"),
    ("simulation.duration_s.x=1,2", "not a table"),
    ("environment.walls.0.stiffness_N_per_m=1000,\"stiff\"", "stiffness_N_per_m"),
])
def test_cli_rejects_bad_grid_values_before_running(tmp_path, capsys, grid, needle):
    out = tmp_path / "sw"
    with pytest.raises(SystemExit) as exc:
        main(["sweep", "stiff-wall-200ms", *SHORT, "--grid", grid, "--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and needle in err and len(err.splitlines()) == 1
    assert not out.exists()  # nothing written


def test_unreadable_delay_trace_of_a_grid_point_is_an_error_before_running(tmp_path, capsys):
    good = tmp_path / "d.csv"
    good.write_text("delay_s\n0.05\n0.07\n")
    out = tmp_path / "sw"
    with pytest.raises(SystemExit) as exc:
        main(["sweep", "wall-contact", *SHORT, "--set", "channel.forward.delay={kind=\"trace\", path=\"x\"}",
              "--grid", f"channel.forward.delay.path=\"{good}\",\"{tmp_path / 'missing.csv'}\"",
              "--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "missing.csv" in err and "cannot read" in err
    assert not out.exists()


def test_cli_rejects_unknown_controller_and_bad_seeds(tmp_path, capsys):
    for args, needle in ((["-c", "nope"], "allowed"), (["--seeds", "0"], "--seeds"),
                         (["--trace-run", "99"], "--trace-run 99")):
        with pytest.raises(SystemExit) as exc:
            main(["sweep", "wall-contact", *SHORT, *args, "--out", str(tmp_path / "x")])
        assert exc.value.code == 2
        assert needle in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


# --- runs and results ------------------------------------------------------------------------------
def test_cli_sweep_writes_one_row_per_run_equal_to_single_runs(tmp_path):
    out = tmp_path / "sw"
    main_args = ["sweep", "random-delay-loss", "--set", "simulation.duration_s=0.4", "-c", "tdpa,proposed",
                 "--grid", "channel.forward.loss.probability=0,0.2", "--grid", "gains.k_pr_Ns_per_m=20,40",
                 "--seeds", "3", "--out", str(out), "--trace-run", "5", "--chunk", "5"]
    with pytest.raises(SystemExit) as exc:
        main(main_args)
    assert exc.value.code == 0
    for f in ("results.parquet", "results.csv", "summary.json", "distributions.png",
              "heatmap-diverged.png", "heatmap-rms_position_error_m.png", "traces/run-5.parquet"):
        assert (out / f).exists(), f
    t = pq.read_table(out / "results.parquet").to_pylist()
    assert len(t) == 2 * 2 * 2 * 3
    assert [r["run"] for r in t] == list(range(24))
    assert set(t[0]) >= {"controller", "seed", "channel.forward.loss.probability", "gains.k_pr_Ns_per_m", *METRIC_NAMES}
    # seeds: scenario seed (1) + 0..2; the last axis varies fastest, then the seeds
    assert [r["seed"] for r in t[:6]] == [1, 2, 3, 1, 2, 3]
    assert [r["gains.k_pr_Ns_per_m"] for r in t[:6]] == [20.0] * 3 + [40.0] * 3
    # a row equals metrics(simulate(...)) of the same scenario, bit for bit
    raw = load_raw("random-delay-loss")
    raw["simulation"]["duration_s"] = 0.4
    plan = plan_sweep(raw, parse_grids(["channel.forward.loss.probability=0,0.2", "gains.k_pr_Ns_per_m=20,40"]),
                      ["tdpa", "proposed"], 3)
    for i in (0, 5, 23):
        expected = metrics(simulate(plan.run_scenario(i), plan.runs[i][1]))
        row = t[i]
        for k in METRIC_NAMES:
            assert row[k] == expected[k], k
    csv_lines = (out / "results.csv").read_text().splitlines()
    assert len(csv_lines) == 25 and "controller" in csv_lines[0]


def test_stop_flag_keeps_the_finished_chunks(tmp_path):
    plan = plan_sweep(small_raw(), parse_grids([f"{DELAY}=0:0.2:0.05"]), ["direct", "wave"], 2)
    stop = threading.Event()
    seen = []

    def progress(done, steps):
        seen.append(done)
        stop.set()  # as if Ctrl-C arrived during the first chunk

    res = run_sweep(plan, chunk_runs=4, stop=stop, progress=progress)
    assert res.interrupted and res.n_done == 4 and seen == [4]
    assert res.done[:4].all() and not res.done[4:].any()
    write_results(res, tmp_path)
    t = pq.read_table(tmp_path / "results.parquet").to_pylist()
    assert [r["run"] for r in t] == [0, 1, 2, 3]
    full = run_sweep(plan, chunk_runs=4)
    assert np.array_equal(full.metrics[:4], res.metrics[:4], equal_nan=True)


def test_cli_ctrl_c_stops_cleanly_and_writes_the_finished_rows(tmp_path, capsys, monkeypatch):
    """A real SIGINT during the sweep: the chunk in flight finishes, its rows are written, exit 130."""
    add = runner._Collector.add

    def add_then_interrupt(self, start, stop, res):
        add(self, start, stop, res)
        if start == 0:
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(runner._Collector, "add", add_then_interrupt)
    out = tmp_path / "sw"
    # The disposition to restore is whatever the process had: a test run started in the background
    # by a non-interactive shell inherits SIGINT ignored, not Python's default handler.
    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(SystemExit) as exc:
        main(["sweep", "stiff-wall-200ms", *SHORT, "-c", "direct,proposed", "--grid", f"{DELAY}=0:0.2:0.05",
              "--chunk", "3", "--out", str(out), "--no-plots"])
    assert exc.value.code == 130
    t = pq.read_table(out / "results.parquet").to_pylist()
    assert 3 <= len(t) < 10 and [r["run"] for r in t] == list(range(len(t)))
    captured = capsys.readouterr()
    assert "interrupted: kept the" in captured.out
    assert signal.getsignal(signal.SIGINT) is before  # handler restored


def test_metrics_of_a_sweep_do_not_depend_on_chunking_or_threads():
    plan = plan_sweep(small_raw(), parse_grids([f"{DELAY}=0.05,0.15", "environment.walls.0.stiffness_N_per_m=1000,5000"]),
                      ["power-pc", "wave"], 2)
    a = run_sweep(plan, chunk_runs=3, workers=1)
    b = run_sweep(plan)
    assert not a.interrupted and np.array_equal(a.metrics, b.metrics, equal_nan=True)
    assert np.array_equal(a.rows, b.rows)
    got = metrics_from_vector(a.metrics[5])
    expected = metrics(simulate(plan.run_scenario(5), plan.runs[5][1]))
    assert got["diverged"] == expected["diverged"] and got["final_position_error_m"] == expected["final_position_error_m"]
