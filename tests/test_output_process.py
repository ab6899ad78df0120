"""`run`'s output process (cli/output_process.py): a forked child draws the figure; the files are the
same as made in-process, and every way the child can fail ends with the parent drawing it. Fresh
interpreters (subprocesses): only a single-threaded process forks."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the output process forks on Linux only")

RUN = [sys.executable, "-m", "passivelink", "run"]


def _run(args, tmp_path, name, **env):
    out = tmp_path / name
    res = subprocess.run(RUN + args + ["--out", str(out)], capture_output=True, text=True, timeout=600,
                         env=dict(os.environ, **env))
    return res, out


# main() forks before parsing when the words ask for a figure (cli/main._fork_early); the last case
# fools that guess (the later flag wins), so run() forks the child itself; without a figure, nothing
@pytest.mark.parametrize("scenario,seconds,extra", [("free-motion", 0.2, []), ("free-motion-3d", 0.05, []),
                                                     ("free-motion", 0.2, ["--no-figure"]),
                                                     ("free-motion", 0.05, ["--no-figure", "--figure"])])
def test_the_child_makes_the_same_files_as_the_parent(tmp_path, scenario, seconds, extra):
    args = [scenario, "--set", f"simulation.duration_s={seconds}", *extra]
    a, out_a = _run(args, tmp_path, "out-forked", PASSIVELINK_OUTPUT_PROCESS="1")
    b, out_b = _run(args, tmp_path, "out-serial", PASSIVELINK_OUTPUT_PROCESS="0")
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    names = sorted(p.name for p in out_a.iterdir())
    assert names == sorted(p.name for p in out_b.iterdir())
    assert ("figure.png" in names) == (extra != ["--no-figure"])
    for n in set(names) - {"metrics.json"}:
        assert (out_a / n).read_bytes() == (out_b / n).read_bytes(), n
    ja, jb = (json.loads((o / "metrics.json").read_text()) for o in (out_a, out_b))
    assert ja["provenance"].pop("command").replace("out-forked", "out-serial") == jb["provenance"].pop("command")
    assert ja == jb
    assert a.stdout.replace("out-forked", "out-serial") == b.stdout
    assert not [p for p in tmp_path.iterdir() if "partial" in p.name]  # nothing staged is left


PROBE = r"""
import os, signal, sys
from pathlib import Path
import passivelink.cli.output_process as op
from passivelink.scenario.loader import load_scenario
from passivelink.engine.simulate import simulate

job, how, out = sys.argv[1], sys.argv[2], Path(sys.argv[3])
tr = simulate(load_scenario("free-motion", ["simulation.duration_s=0.05"]), engine="reference")
if how == "too large":
    op.MAX_HANDED_BYTES = tr.array.nbytes - 1
if how == "child exits":
    op._child = lambda *a: 3  # the child answers nothing and ends
w = op.OutputProcess.start(job)
assert w is not None
pid = w.pid
if how == "child killed":
    os.kill(pid, signal.SIGKILL)
    os.waitpid(pid, 0)
    w.pid = 0  # reaped here, as if it had died on its own
if how == "abandoned":  # the command failed before its output: close() ends and reaps the child
    w.close()
    try:
        os.waitpid(pid, os.WNOHANG)
        raise SystemExit("child not reaped")
    except ChildProcessError:
        pass
    print("REAPED", "matplotlib" in sys.modules)
    raise SystemExit(0)
path = out / "figure.png"
w.hand(tr, path)
stray = out / f".{path.name}.half{path.suffix}"  # as a child ended inside core/io.atomic_write leaves it
if how == "child exits":
    stray.write_bytes(b"half")
w.finish()
assert not stray.exists()
w.close()
print("RESULT", w.child_error is None, "matplotlib" in sys.modules, path.stat().st_size > 0)
"""


def _probe(job, how, tmp_path):
    res = subprocess.run([sys.executable, "-c", PROBE, job, how, str(tmp_path)], capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    return res.stdout.split()


def test_the_child_draws_and_the_parent_never_imports_matplotlib(tmp_path):
    assert _probe("figure", "normal", tmp_path)[-4:] == ["RESULT", "True", "False", "True"]


@pytest.mark.parametrize("how", ["child exits", "child killed", "too large"])
def test_a_child_that_fails_leaves_the_output_to_the_parent(tmp_path, how):
    # the parent notices (no answer, a broken pipe) or keeps a long trace, draws the figure itself, so
    # imports matplotlib
    assert _probe("figure", how, tmp_path)[-4:] == ["RESULT", "False", "True", "True"]


def test_an_abandoned_child_is_ended_and_reaped(tmp_path):
    assert _probe("figure", "abandoned", tmp_path)[-2:] == ["REAPED", "False"]


@pytest.mark.parametrize("extra", [["--style", "no-such-style"], ["--no-figure", "--set", "simulation.dt_s=-1"],
                                   ["--no-such-option"]])
def test_bad_input_after_the_fork_is_one_line_and_leaves_nothing(tmp_path, extra):
    # the child was forked before the command line was parsed (a usage error) or checked
    res, out = _run(["free-motion", "--set", "simulation.duration_s=0.05", *extra], tmp_path, "bad")
    assert res.returncode == 2 and res.stderr.startswith("error: "), res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and not out.exists() and not list(tmp_path.iterdir())


def test_the_program_ends_at_once_after_run_with_every_output_and_line(tmp_path):
    # the console script ends the process without the interpreter's teardown once `run` is done
    # (cli/main.program, _quick_exit): stdout (the JSON, through a pipe) and every file are complete
    script = Path(sys.executable).parent / "passivelink"
    if not script.exists():
        pytest.skip("the passivelink console script is not installed next to this Python")
    out = tmp_path / "q"
    res = subprocess.run([str(script), "run", "free-motion", "--set", "simulation.duration_s=0.05", "--json",
                          "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout) == json.loads((out / "metrics.json").read_text())
    assert res.stderr.rstrip().splitlines()[-1].startswith("wrote ")
    assert {"trace.parquet", "metrics.json", "figure.png"} <= {p.name for p in out.iterdir()}
