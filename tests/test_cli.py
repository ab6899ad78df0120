"""CLI: run / compare / scenarios / controllers / show / export, --set overrides, and bad input.

Bad input must give exactly one line on stderr starting with `error:` that names the field and
what is allowed, exit code 2, no traceback, and write nothing. Most cases run in-process through
`main(argv)` (fast); a few run the installed `passivelink` in a subprocess to check the real
process end to end (exit status, no traceback, pipes).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from passivelink.controllers import CONTROLLERS
from passivelink.cli import common
from passivelink.cli.main import main
from passivelink.engine.simulate import simulate
from passivelink.scenario.loader import builtin_names, load_scenario
from passivelink.trace import read_trace

DATA = Path(__file__).parent / "data"
EXE = Path(sys.executable).with_name("passivelink")
SHORT = ["--set", "simulation.duration_s=0.5"]


def cli(argv, capsys):
    """Run the CLI in-process. Returns (exit code, stdout, stderr)."""
    with pytest.raises(SystemExit) as exc:
        main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return exc.value.code, out, err


@pytest.fixture
def wide_console(monkeypatch):
    # Rich wraps tables to the terminal width (80 when captured); widen so names stay whole.
    monkeypatch.setattr(common.console, "width", 250)


# --- good paths ----------------------------------------------------------------------------------
def test_run_writes_trace_metrics_and_figure(tmp_path, capsys):
    out = tmp_path / "o"
    code, stdout, _ = cli(["run", "wall-contact", "-c", "wave", *SHORT, "--out", out], capsys)
    assert code == 0
    assert sorted(p.name for p in out.iterdir()) == ["figure.png", "metrics.json", "trace.parquet"]
    assert (out / "figure.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    tr = read_trace(out / "trace.parquet")
    assert tr.controller == "wave" and tr.scenario == load_scenario("wall-contact", ["simulation.duration_s=0.5"])
    assert "wrote" in stdout


def test_run_json_prints_the_metrics_file_and_writes_what_its_help_says(tmp_path, capsys):
    out = tmp_path / "o"
    code, stdout, err = cli(["run", "free-motion", *SHORT, "--out", out, "--json"], capsys)
    assert code == 0
    assert json.loads(stdout) == json.loads((out / "metrics.json").read_text())  # stdout is only the JSON
    assert sorted(p.name for p in out.iterdir()) == ["figure.png", "metrics.json", "trace.parquet"]
    assert f"wrote {out / 'trace.parquet'}, {out / 'metrics.json'}, {out / 'figure.png'}" in err
    _, help_text, _ = cli(["run", "--help"], capsys)
    flat = " ".join(help_text.split())
    assert "The files are written all the same: trace.parquet, metrics.json, figure.png" in flat


def test_run_uses_the_scenarios_controller_and_default_output_folder(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, _ = cli(["run", "free-motion", *SHORT], capsys)
    assert code == 0
    controller = load_scenario("free-motion").controller
    assert (tmp_path / "out" / "free-motion" / controller / "trace.parquet").exists()


def test_run_exports_csv_and_mat(tmp_path, capsys):
    from scipy.io import loadmat

    out = tmp_path / "o"
    code, _, _ = cli(["run", "free-motion", "-c", "tdpa", *SHORT, "--out", out, "--export", "csv,mat"], capsys)
    assert code == 0
    tr = read_trace(out / "trace.parquet")
    assert loadmat(out / "trace.mat")["x_s"].ravel().tolist() == tr["x_s"].tolist()
    assert (out / "trace.csv").read_text().splitlines()[0].startswith("t,x_m,v_m,x_s")


def test_compare_writes_one_trace_per_controller_and_metrics_keyed_by_controller(tmp_path, capsys):
    out = tmp_path / "c"
    code, stdout, _ = cli(["compare", "wall-contact", "--controllers", "direct,wave,tdpa", *SHORT,
                           "--out", out, "--json"], capsys)
    assert code == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert json.loads(stdout) == doc
    m = doc["metrics"]
    assert list(m) == ["direct", "wave", "tdpa"]
    for c in m:
        assert read_trace(out / f"{c}.parquet").controller == c
    assert (out / "compare.png").stat().st_size > 0


def test_compare_adds_a_saved_trace(tmp_path, capsys):
    cli(["run", "free-motion", "-c", "wave", *SHORT, "--out", tmp_path / "r"], capsys)
    out = tmp_path / "c"
    code, _, _ = cli(["compare", "free-motion", "--controllers", "direct", *SHORT,
                      "--trace", tmp_path / "r" / "trace.parquet", "--out", out, "--json"], capsys)
    assert code == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert list(doc["metrics"]) == ["direct", "wave (simulation: trace)"]
    assert doc["provenance"]["traces"] == [str(tmp_path / "r" / "trace.parquet")]


def test_scenarios_lists_every_builtin(capsys, wide_console):
    code, out, _ = cli(["scenarios"], capsys)
    assert code == 0
    for name in builtin_names():
        assert name in out


def test_controllers_lists_every_architecture(capsys, wide_console):
    code, out, _ = cli(["controllers"], capsys)
    assert code == 0
    for name in CONTROLLERS:
        assert name in out


def test_show_prints_a_scenario_file_that_runs_to_the_same_trace(tmp_path, capsys):
    code, toml_text, _ = cli(["show", "random-delay-loss", *SHORT], capsys)
    assert code == 0
    path = tmp_path / "s.toml"
    path.write_text(toml_text)
    code, _, _ = cli(["run", path, "-c", "tdpa", "--out", tmp_path / "from-file"], capsys)
    assert code == 0
    code, _, _ = cli(["run", "random-delay-loss", "-c", "tdpa", *SHORT, "--out", tmp_path / "builtin"], capsys)
    a = read_trace(tmp_path / "from-file" / "trace.parquet")
    b = read_trace(tmp_path / "builtin" / "trace.parquet")
    assert a.scenario == b.scenario
    assert np.array_equal(a.array, b.array, equal_nan=True)


def test_show_piped_into_run_through_stdin_gives_the_same_trace(tmp_path):
    # The real shell round trip: passivelink show X | passivelink run /dev/stdin.
    cmd = (f"'{EXE}' show random-delay-loss --set simulation.duration_s=0.5 | "
           f"'{EXE}' run /dev/stdin -c wave --out '{tmp_path / 'o'}' --json")
    res = subprocess.run(["bash", "-o", "pipefail", "-c", cmd], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    direct = simulate(load_scenario("random-delay-loss", ["simulation.duration_s=0.5"]), "wave")
    piped = read_trace(tmp_path / "o" / "trace.parquet")
    assert np.array_equal(piped.array, direct.array, equal_nan=True)


def test_set_overrides_list_items_by_index(capsys):
    code, out, _ = cli(["show", "wall-contact", "--set", "environment.walls.0.stiffness_N_per_m=5000"], capsys)
    assert code == 0
    sc = load_scenario("wall-contact", ["environment.walls.0.stiffness_N_per_m=5000"])
    assert sc.environment.walls[0].stiffness_N_per_m == 5000.0
    assert "stiffness_N_per_m = 5000" in out
    # Index == length appends a new item (a second wall with defaults apart from the given key).
    sc = load_scenario("wall-contact", ["environment.walls.1.position_m=-0.01", "environment.walls.1.side=-1"])
    assert [(w.position_m, w.side) for w in sc.environment.walls] == [(0.01, 1), (-0.01, -1)]


def test_set_values_are_toml_and_later_overrides_win():
    sc = load_scenario("free-motion", [
        "channel.forward.delay={kind=\"uniform\",low_s=0.01,high_s=0.02}",
        "simulation.seed=4", "simulation.seed=9", "name=renamed",
    ])
    assert sc.channel.forward.delay.kind == "uniform" and sc.channel.forward.delay.high_s == 0.02
    assert sc.simulation.seed == 9 and sc.name == "renamed"


def test_set_list_index_beyond_the_end_is_an_error(capsys, tmp_path):
    code, _, err = cli(["show", "wall-contact", "--set", "environment.walls.3.stiffness_N_per_m=1"], capsys)
    assert code == 2 and "environment.walls" in err and "out of range" in err


def test_export_writes_csv_and_mat_next_to_the_trace(tmp_path, capsys):
    cli(["run", "free-motion", "-c", "direct", *SHORT, "--out", tmp_path], capsys)
    code, _, _ = cli(["export", tmp_path / "trace.parquet", "--to", "csv,mat"], capsys)
    assert code == 0
    assert (tmp_path / "trace.csv").exists() and (tmp_path / "trace.mat").exists()
    code, _, _ = cli(["export", tmp_path / "trace.parquet", "--to", "csv", "--out", tmp_path / "x"], capsys)
    assert code == 0 and (tmp_path / "x" / "trace.csv").exists()


# --- bad input -----------------------------------------------------------------------------------
BAD = [
    # (id, argv, text that must appear: the field, then what is allowed)
    ("unknown key", ["run", "free-motion", "--set", "master.foo=1"], ["'master.foo'", "unknown key"]),
    ("wrong type", ["run", "free-motion", "--set", "master.mass_kg=abc"], ["'master.mass_kg'", "valid number"]),
    ("wrong type table", ["run", "free-motion", "--set", "slave=3"], ["'slave'", "dictionary"]),
    ("negative mass", ["run", "free-motion", "--set", "slave.mass_kg=-0.01"], ["'slave.mass_kg'", "must be in [1e-09, 1e+06] kg"]),
    ("dt zero", ["run", "free-motion", "--set", "simulation.dt_s=0"], ["'simulation.dt_s'", "must be in [1e-09, 10] s"]),
    ("dt negative", ["run", "free-motion", "--set", "simulation.dt_s=-0.001"], ["'simulation.dt_s'", "must be in [1e-09, 10] s"]),
    ("delay negative", ["run", "free-motion", "--set", "channel.forward.delay.value_s=-0.1"],
     ["'channel.forward.delay.value_s'", "must be in [0, 3600] s"]),
    ("uniform delay negative", ["run", "free-motion", "--set",
                                "channel.backward.delay={kind=\"uniform\",low_s=-0.01,high_s=0.1}"],
     ["'channel.backward.delay.low_s'", "must be in [0, 3600] s"]),
    ("loss above 1", ["run", "free-motion", "--set", "channel.backward.loss={kind=\"bernoulli\",probability=1.5}"],
     ["'channel.backward.loss.probability'", "must be in [0, 1]"]),
    ("loss below 0", ["run", "free-motion", "--set", "channel.forward.loss={kind=\"gilbert-elliott\",loss_bad=-0.1}"],
     ["'channel.forward.loss.loss_bad'", "must be in [0, 1]"]),
    ("unknown loss kind", ["run", "free-motion", "--set", "channel.forward.loss.kind=burst"],
     ["'channel.forward.loss'", "'burst'", "'none', 'bernoulli', 'gilbert-elliott'"]),
    ("unknown scenario", ["run", "no-such-scenario"], ["'no-such-scenario'", "free-motion"]),
    ("unknown controller", ["run", "free-motion", "-c", "pid"], ["controller 'pid'", "direct, wave, tdpa"]),
    ("unknown controller compare", ["compare", "free-motion", "--controllers", "wave,pid"],
     ["controller 'pid'", "direct, wave, tdpa"]),
    ("unreadable delay csv", ["run", "free-motion", "--set",
                              f"channel.forward.delay={{kind=\"trace\",path=\"{DATA / 'missing.csv'}\"}}"],
     ["channel delay trace", "missing.csv", "cannot read"]),
    ("non-numeric delay csv", ["run", "free-motion", "--set",
                               f"channel.forward.delay={{kind=\"trace\",path=\"{DATA / 'delay_non_numeric.csv'}\"}}"],
     ["channel delay trace", "non-numeric"]),
    ("unreadable reference csv", ["run", "free-motion", "--set",
                                  f"operator.reference={{kind=\"csv\",path=\"{DATA / 'missing.csv'}\"}}"],
     ["operator.reference.path", "cannot read"]),
    ("bad header reference csv", ["compare", "free-motion", "--controllers", "direct", "--set",
                                  f"operator.reference={{kind=\"csv\",path=\"{DATA / 'reference_bad_header.csv'}\"}}"],
     ["operator.reference.path", "columns 't' and 'x'"]),
    ("bad --set syntax", ["run", "free-motion", "--set", "simulation.seed"], ["--set", "dotted.key=value"]),
    ("unknown engine", ["run", "free-motion", "--engine", "gpu"], ["--engine 'gpu'", "compiled, reference"]),
    ("unknown export", ["run", "free-motion", "--export", "xlsx"], ["--export 'xlsx'", "csv, mat"]),
    ("missing scenario file", ["run", "nowhere/scenario.toml"], ["'nowhere/scenario.toml'", "cannot read"]),
    ("unreadable trace", ["compare", "free-motion", "--trace", DATA / "reference.csv"], ["reference.csv", "Parquet"]),
]


def assert_one_line_error(code, out, err, must):
    assert code == 2
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ")
    assert "Traceback" not in err and "Traceback" not in out
    for text in must:
        assert text in lines[0], (text, lines[0])


@pytest.mark.parametrize("argv, must", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, monkeypatch, argv, must):
    monkeypatch.chdir(tmp_path)  # the default output folder (out/) would appear here
    out_dir = tmp_path / "o"
    code, out, err = cli([*argv, "--out", out_dir], capsys)
    assert_one_line_error(code, out, err, must)
    assert list(tmp_path.iterdir()) == []  # neither --out nor anything else was created


def test_bad_input_in_a_real_process_has_no_traceback(tmp_path):
    for argv, must in ((["run", "free-motion", "--set", "simulation.dt_s=0"], ["'simulation.dt_s'"]),
                       (["run", "free-motion", "--set",
                         f"channel.forward.delay={{kind=\"trace\",path=\"{tmp_path / 'nope.csv'}\"}}"],
                        ["nope.csv"])):
        res = subprocess.run([str(EXE), *argv, "--out", str(tmp_path / "o")], capture_output=True, text=True,
                             timeout=120, env={**os.environ, "COLUMNS": "60"})
        assert_one_line_error(res.returncode, res.stdout, res.stderr, must)
        assert not (tmp_path / "o").exists()


def test_export_of_a_file_that_is_not_a_trace_is_a_clean_error(tmp_path, capsys):
    code, out, err = cli(["export", DATA / "reference.csv", "--out", tmp_path / "x"], capsys)
    assert_one_line_error(code, out, err, ["reference.csv", "cannot read as Parquet"])
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("argv, must", [
    (["run", "free-motion", "--bogus"], ["--bogus"]),
    (["run"], ["SCENARIO"]),
    (["frobnicate"], ["frobnicate"]),
], ids=["unknown option", "missing argument", "unknown command"])
def test_usage_errors_are_one_line_exit_2(argv, must, capsys, tmp_path, monkeypatch):
    # (Typer vendors click as typer._click: run_cli must catch those exceptions, not click's.)
    monkeypatch.chdir(tmp_path)
    code, out, err = cli([*argv], capsys)
    assert_one_line_error(code, out, err, must)
    assert list(tmp_path.iterdir()) == []


def test_unknown_key_error_lists_the_allowed_keys(capsys, tmp_path):
    code, out, err = cli(["run", "free-motion", "--set", "master.foo=1", "--out", tmp_path / "o"], capsys)
    assert_one_line_error(code, out, err, ["'master.foo'", "mass_kg", "viscosity_Ns_per_m"])


def test_unreadable_delay_trace_error_names_the_dotted_field(capsys, tmp_path):
    code, out, err = cli(["run", "free-motion", "--set",
                          f"channel.backward.delay={{kind=\"trace\",path=\"{tmp_path / 'x.csv'}\"}}",
                          "--out", tmp_path / "o"], capsys)
    assert_one_line_error(code, out, err, ["channel.backward.delay.path"])


@pytest.mark.parametrize("override, field", [
    ("simulation.duration_s=inf", "simulation.duration_s"),
    ("simulation.dt_s=inf", "simulation.dt_s"),
    ("simulation.duration_s=0.00009", "simulation.duration_s"),
    ("operator.reference.amplitude_m=nan", "operator.reference.amplitude_m"),
], ids=["infinite duration", "infinite dt", "no step", "nan amplitude"])
def test_non_finite_or_empty_runs_are_rejected(override, field, capsys, tmp_path):
    code, out, err = cli(["run", "free-motion", "--set", override, "--out", tmp_path / "o"], capsys)
    assert_one_line_error(code, out, err, [field])
    assert not (tmp_path / "o").exists()


def test_compare_writes_only_the_traces_it_simulated(tmp_path, capsys):
    cli(["run", "free-motion", "-c", "wave", *SHORT, "--out", tmp_path / "r"], capsys)
    out = tmp_path / "c"
    cli(["compare", "free-motion", "--controllers", "direct", *SHORT,
         "--trace", tmp_path / "r" / "trace.parquet", "--out", out], capsys)
    assert sorted(p.name for p in out.glob("*.parquet")) == ["direct.parquet"]
