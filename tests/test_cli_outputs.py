"""CLI conventions and researcher-grade outputs: --version, -h, readable help, exit codes on
SIGINT/SIGTERM, tables that keep their units and numbers when piped, JSON files with
schema_version and provenance, and `passivity_violations` null where it does not apply.

Whatever is about the process (exit status, signals, pipes) runs the CLI in a real subprocess;
the rest runs in-process through `main(argv)`.
"""

import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import typer.main

import passivelink
from conftest import sigint_as_a_terminal_gives_it
from passivelink.analysis.metrics import METRIC_LABELS, format_metric
from passivelink.cli import common
from passivelink.cli.main import app
from passivelink.controllers import controller_names
from passivelink.scenario.loader import load_scenario
from test_cli import cli  # run the CLI in-process: (exit code, stdout, stderr)

PY = [sys.executable, "-m", "passivelink"]
SHORT = ["--set", "simulation.duration_s=0.5"]


def proc(argv, **kw):
    return subprocess.run([*PY, *map(str, argv)], capture_output=True, text=True, timeout=300, **kw)


def every_command_path():
    """['run'], ['node', 'master'], ...: every command and sub-command of the CLI."""
    paths = []

    def walk(cmd, prefix):
        for name, sub in getattr(cmd, "commands", {}).items():
            paths.append([*prefix, name])
            walk(sub, [*prefix, name])

    walk(typer.main.get_command(app), [])
    return paths


COMMANDS = every_command_path()


def flat(text):
    return " ".join(text.split())


# --- --version, -h, help text ------------------------------------------------------------------
def test_version_prints_the_package_version_in_a_real_process():
    res = proc(["--version"])
    assert res.returncode == 0, res.stderr
    assert res.stdout == f"passivelink {passivelink.__version__}\n" and res.stderr == ""


def test_the_command_list_is_complete():
    assert {"run", "compare", "reproduce", "sweep", "live", "node", "export"} <= {p[0] for p in COMMANDS}
    assert ["node", "master"] in COMMANDS and ["node", "slave"] in COMMANDS


@pytest.mark.parametrize("path", [[]] + COMMANDS, ids=lambda p: " ".join(p) or "top")
def test_dash_h_is_help_on_every_command_and_metavars_are_readable(path, capsys):
    code, out, err = cli([*path, "-h"], capsys)
    assert code == 0, err
    code_long, out_long, _ = cli([*path, "--help"], capsys)
    assert code_long == 0 and out == out_long
    assert out.startswith("Usage:") and "-h, --help" in out
    assert "list[" not in out and "<list" not in out, out


@pytest.mark.parametrize("path", [["run"], ["compare"], ["sweep"], ["live"], ["node", "master"], ["node", "slave"]],
                         ids=" ".join)
def test_controller_help_lists_the_registered_controllers(path, capsys):
    code, out, _ = cli([*path, "-h"], capsys)
    assert code == 0
    text = flat(out).replace("- ", "-")  # the help wraps "power-pc" at its hyphen
    assert ", ".join(controller_names()) in text
    assert "{controllers}" not in out


def test_compare_takes_dash_c_like_run(tmp_path, capsys):
    code, out, err = cli(["compare", "free-motion", "-c", "direct,wave", *SHORT, "--out", tmp_path, "--json"], capsys)
    assert code == 0, err
    assert list(json.loads(out)["metrics"]) == ["direct", "wave"]


def test_top_level_help_does_not_cut_reproduces_summary():
    res = proc(["--help"], env={**os.environ, "COLUMNS": "80"})
    assert res.returncode == 0
    lines = res.stdout.splitlines()
    i = next(i for i, x in enumerate(lines) if x.strip().startswith("reproduce"))
    # the entry may wrap onto indented continuation lines (a long command name widens the name
    # column), but it must not be cut
    entry = [lines[i].split(None, 1)[1]]
    indent = len(lines[i]) - len(entry[0])
    for x in lines[i + 1:]:
        if not x.strip() or len(x) - len(x.lstrip()) != indent:
            break
        entry.append(x.strip())
    assert " ".join(entry) == "Regenerate the paper's figures, results table and claim checks."


# --- exit codes: Ctrl-C 130, SIGTERM 143, nothing half-written ----------------------------------
def _signal_and_collect(p, sig):
    """Send `sig`, wait for the exit; (stdout, stderr) left after what the test already read."""
    p.send_signal(sig)
    p.wait(timeout=120)
    return p.stdout.read().decode(), p.stderr.read().decode()


def _reap(p):
    p.kill()
    p.wait()
    for f in (p.stdin, p.stdout, p.stderr):
        if f is not None:
            f.close()


@pytest.mark.parametrize("sig, code, word", [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated")],
                         ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("command", ["run", "compare"])
def test_a_signal_mid_run_exits_128_plus_signal_and_writes_nothing(tmp_path, sig, code, word, command):
    # The interpreted engine takes ~8 s here to simulate 200 s after its status line; the signal is
    # sent as soon as that line is read. The test judges what was recorded: the exit code, the one
    # stderr line and that no file (whole, half or temporary) exists; a run that finished first
    # would fail it (exit 0, files), not pass it.
    out = tmp_path / "o"
    ctrl = ["-c", "tdpa"] if command == "run" else ["-c", "direct,tdpa"]
    p = subprocess.Popen([*PY, command, "free-motion", *ctrl, "--engine", "reference",
                          "--set", "simulation.duration_s=200", "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=sigint_as_a_terminal_gives_it)
    try:
        first = p.stderr.readline().decode()  # printed once the inputs are valid, just before simulating
        assert first.startswith("simulating free-motion (200 s)"), first
        stdout, rest = _signal_and_collect(p, sig)
    finally:
        _reap(p)
    assert p.returncode == code, rest
    assert rest == word + "\n" and stdout == ""
    assert not out.exists() or list(out.rglob("*")) == []


def _waiting_on_a_pipe(pid: int) -> bool:
    """The process's main thread sleeps in a read of a pipe (Linux /proc)."""
    try:
        return "pipe" in Path(f"/proc/{pid}/wchan").read_text()
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/wchan").exists(), reason="needs Linux /proc/PID/wchan")
@pytest.mark.parametrize("sig, code, word", [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated")],
                         ids=["SIGINT", "SIGTERM"])
def test_a_signal_while_reading_the_scenario_from_stdin_exits_128_plus_signal(tmp_path, sig, code, word):
    # Deterministic: the command waits for its scenario on a pipe that stays open and empty, for as
    # long as it takes; the signal is sent once it is waiting there (nothing else reads a pipe).
    out = tmp_path / "o"
    p = subprocess.Popen([*PY, "run", "/dev/stdin", "--out", str(out)], stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=sigint_as_a_terminal_gives_it)
    try:
        while p.poll() is None and not _waiting_on_a_pipe(p.pid):
            time.sleep(0.02)
        stdout, err = _signal_and_collect(p, sig)
    finally:
        _reap(p)
    assert p.returncode == code, err
    assert err == word + "\n" and stdout == "" and not out.exists()


def test_keyboard_interrupt_inside_a_command_exits_130(tmp_path, capsys, monkeypatch):
    # Typer returns KeyboardInterrupt as exit code 130 in non-standalone mode: run_cli must use it.
    import passivelink.engine.simulate as sim

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(sim, "simulate", interrupted)
    code, out, err = cli(["run", "free-motion", *SHORT, "--out", tmp_path / "o"], capsys)
    assert code == 130 and err.splitlines()[-1] == "interrupted"
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("exc", [KeyboardInterrupt, common.Terminated])
def test_an_interrupted_figure_leaves_no_file(tmp_path, exc):
    from passivelink.analysis.plots import plt, save_figure

    fig = plt.figure()

    def half_then_interrupt(path, **kw):
        Path(path).write_bytes(b"\x89PNG half")
        raise exc

    fig.savefig = half_then_interrupt
    with pytest.raises(exc):
        save_figure(fig, tmp_path / "f.png", dpi=50)
    assert list(tmp_path.iterdir()) == []


def test_a_figure_is_written_whole_under_its_name(tmp_path):
    from passivelink.analysis.plots import plt, save_figure

    fig = plt.figure()
    fig.add_subplot().plot([0, 1], [1, 0])
    path = save_figure(fig, tmp_path / "sub" / "f.png", dpi=50)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and [p.name for p in path.parent.iterdir()] == ["f.png"]


# --- tables: units and full numbers when piped --------------------------------------------------
def test_piped_tables_keep_units_and_full_numbers(tmp_path):
    names = controller_names(teleoperation_only=True)  # six columns: wider than 80
    res = proc(["compare", "stiff-wall-200ms", "-c", ",".join(names), "--set", "simulation.duration_s=1",
                "--out", tmp_path], env={**os.environ, "COLUMNS": "80"})
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert "…" not in res.stdout and max(len(x) for x in lines) > 80
    rows = json.loads((tmp_path / "metrics.json").read_text())["metrics"]
    for key, label, scale in METRIC_LABELS:
        if key in ("peak_free_motion_feedback_rate_N_per_s", "diverged"):
            continue  # not in the terminal table
        line = next((x for x in lines if x.strip("│┃ ").startswith(label + " ")), None)
        assert line is not None, label  # the unit in brackets ([mm], [steps], [s]) is there
        cells = [c.strip() for c in line.strip("│┃").split("│")][1:]
        expected = []
        for c in names:
            v = rows[c][key]
            expected.append(format_metric(v * scale if scale is not None and isinstance(v, float) else v, dash="–"))
        assert cells == expected, (label, cells, expected)
    for unit in ("[mm]", "[steps]", "[s]", "[N/s]", "[J]"):
        assert unit in res.stdout


def test_piped_scenarios_table_keeps_units_and_whole_descriptions():
    res = proc(["scenarios"], env={**os.environ, "COLUMNS": "80"})
    assert res.returncode == 0
    assert "duration [s]" in res.stdout and "…" not in res.stdout
    assert load_scenario("paper-simulation").description in res.stdout


# --- JSON: schema_version, provenance, null -----------------------------------------------------
def canonical_sha256(sc):
    # independent of cli/common: the validated scenario as sorted, compact JSON
    return hashlib.sha256(json.dumps(sc.model_dump(mode="python"), sort_keys=True, separators=(",", ":"),
                                     default=str).encode()).hexdigest()


def assert_provenance(doc, sc, argv):
    assert doc["schema_version"] == common.SCHEMA_VERSION == 1
    assert list(doc)[:2] == ["schema_version", "provenance"]
    p = doc["provenance"]
    assert p["passivelink"] == passivelink.__version__
    assert p["scenario"] == sc.name and p["seed"] == sc.simulation.seed
    assert p["scenario_sha256"] == canonical_sha256(sc) and re.fullmatch(r"[0-9a-f]{64}", p["scenario_sha256"])
    assert p["command"] == "passivelink " + " ".join(map(str, argv))


def test_run_metrics_json_has_schema_version_and_provenance(tmp_path, capsys):
    argv = ["run", "free-motion", "-c", "wave", "--set", "simulation.duration_s=0.5", "--set", "simulation.seed=7",
            "--out", tmp_path / "a", "--no-figure"]
    assert cli(argv, capsys)[0] == 0
    doc = json.loads((tmp_path / "a" / "metrics.json").read_text())
    sc = load_scenario("free-motion", ["simulation.duration_s=0.5", "simulation.seed=7"])
    assert_provenance(doc, sc, argv)
    assert doc["provenance"]["seed"] == 7
    # another scenario, another hash
    assert cli(["run", "free-motion", "-c", "wave", *SHORT, "--out", tmp_path / "b", "--no-figure"], capsys)[0] == 0
    other = json.loads((tmp_path / "b" / "metrics.json").read_text())["provenance"]["scenario_sha256"]
    assert other != doc["provenance"]["scenario_sha256"]


def test_compare_metrics_json_has_schema_version_and_provenance(tmp_path, capsys):
    argv = ["compare", "wall-contact", "-c", "direct,tdpa", *SHORT, "--out", tmp_path]
    assert cli(argv, capsys)[0] == 0
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert_provenance(doc, load_scenario("wall-contact", ["simulation.duration_s=0.5"]), argv)


def test_sweep_summary_has_schema_version_provenance_and_skips_inapplicable_violations(tmp_path, capsys):
    argv = ["sweep", "stiff-wall-200ms", "-c", "direct,tdpa", "--set", "simulation.duration_s=0.3", "--seeds", "2",
            "--out", tmp_path, "--no-plots"]
    assert cli(argv, capsys)[0] == 0
    doc = json.loads((tmp_path / "summary.json").read_text())
    assert_provenance(doc, load_scenario("stiff-wall-200ms", ["simulation.duration_s=0.3"]), argv)
    direct = doc["controllers"]["direct"]["passivity_violations"]
    assert direct == {"n": 0, "mean": None, "median": None, "p95": None, "min": None, "max": None}  # not -1.0
    tdpa = doc["controllers"]["tdpa"]["passivity_violations"]
    assert tdpa["n"] == 2 and tdpa["min"] >= 0
    rows = pq.read_table(tmp_path / "results.parquet").to_pylist()
    assert [r["passivity_violations"] is None for r in rows] == [r["controller"] == "direct" for r in rows]
    csv_rows = (tmp_path / "results.csv").read_text().splitlines()
    col = csv_rows[0].split(",").index('"passivity_violations"')
    assert all(r.split(",")[col] == "" for r in csv_rows[1:3])  # the direct runs: empty, not -1


def test_passivity_violations_of_direct_is_null_in_json_and_a_dash_in_the_table(tmp_path, capsys):
    code, out, _ = cli(["run", "free-motion", "-c", "direct", *SHORT, "--out", tmp_path, "--no-figure"], capsys)
    assert code == 0
    text = (tmp_path / "metrics.json").read_text()
    assert '"passivity_violations": null' in text
    line = next(x for x in out.splitlines() if "violations [steps]" in x)
    assert line.strip("│┃ ").endswith("–")
    code, out, _ = cli(["run", "free-motion", "-c", "tdpa", *SHORT, "--out", tmp_path / "t", "--json"], capsys)
    assert isinstance(json.loads(out)["metrics"]["passivity_violations"], int)


def test_reproduce_passes_schema_version_and_provenance_to_results_json(tmp_path, capsys, monkeypatch):
    # The reproduction itself takes minutes; what the CLI hands it is checked here, and the report
    # puts it at the head of results.json (paper/report.reproduce).
    import passivelink.paper.report as report

    seen = {}

    def fake(out, progress, quick, provenance, schema_version, **figure_options):
        seen.update(provenance=provenance, schema_version=schema_version)
        return Path(out) / "results.md"

    monkeypatch.setattr(report, "reproduce", fake)
    assert cli(["reproduce", "--out", tmp_path, "--quick"], capsys)[0] == 0
    assert seen["schema_version"] == 1
    p = seen["provenance"]
    assert p["passivelink"] == passivelink.__version__ and p["command"] == f"passivelink reproduce --out {tmp_path} --quick"
    sc = load_scenario("paper-simulation")
    assert p["scenarios"]["paper-simulation"] == {"scenario_sha256": canonical_sha256(sc), "seed": sc.simulation.seed}


# --- sweep: an unreachable scheduler fails before the progress bar ------------------------------
def test_refused_scheduler_is_a_one_line_error_before_the_progress_bar(tmp_path):
    import socket

    with socket.socket() as s:  # a port nobody listens on: bound, then closed
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    res = proc(["sweep", "free-motion", "--set", "simulation.duration_s=0.1", "--scheduler", f"tcp://127.0.0.1:{port}",
                "--out", tmp_path / "o"])
    assert res.returncode == 2
    assert res.stderr.splitlines() == [f"error: --scheduler 'tcp://127.0.0.1:{port}': cannot connect (Connection refused)"]
    assert not (tmp_path / "o").exists()


def test_scheduler_with_a_bad_port_is_a_clean_error(tmp_path, capsys):
    code, _, err = cli(["sweep", "free-motion", "--scheduler", "tcp://127.0.0.1:http", "--out", tmp_path / "o"], capsys)
    assert code == 2 and err.startswith("error: --scheduler 'tcp://127.0.0.1:http'") and len(err.splitlines()) == 1
