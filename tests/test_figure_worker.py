"""`run`'s figure drawn by a forked child (cli/figure_worker.py): the same file as drawn in-process,
and every way the child can fail ends with the parent drawing it. Fresh interpreters (subprocesses):
the worker forks only a single-threaded process."""

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the worker forks on Linux only")

RUN = [sys.executable, "-m", "passivelink", "run"]


def _run(args, tmp_path, name, **env):
    out = tmp_path / name
    res = subprocess.run(RUN + args + ["--out", str(out)], capture_output=True, text=True, timeout=600,
                         env=dict(os.environ, **env))
    return res, out


@pytest.mark.parametrize("scenario,seconds", [("free-motion", 0.2), ("free-motion-3d", 0.05)])
def test_the_child_draws_the_same_file_as_the_parent(tmp_path, scenario, seconds):
    args = [scenario, "--set", f"simulation.duration_s={seconds}"]
    a, out_a = _run(args, tmp_path, "child", PASSIVELINK_FIGURE_PROCESS="1")
    b, out_b = _run(args, tmp_path, "parent", PASSIVELINK_FIGURE_PROCESS="0")
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    assert (out_a / "figure.png").read_bytes() == (out_b / "figure.png").read_bytes()
    assert (out_a / "trace.parquet").read_bytes() == (out_b / "trace.parquet").read_bytes()
    assert sorted(p.name for p in out_a.iterdir()) == sorted(p.name for p in out_b.iterdir())
    assert not [p for p in tmp_path.iterdir() if "partial" in p.name]  # nothing staged is left


PROBE = r"""
import os, signal, sys
from pathlib import Path
import passivelink.cli.figure_worker as fw
from passivelink.scenario.loader import load_scenario
from passivelink.engine.simulate import simulate

how, out = sys.argv[1], Path(sys.argv[2])
tr = simulate(load_scenario("free-motion", ["simulation.duration_s=0.05"]), engine="reference")
if how == "child exits":
    fw._child = lambda *a: 3  # the child answers nothing and ends
w = fw.FigureWorker.start()
assert w is not None
pid = w.pid
if how == "child killed":
    os.kill(pid, signal.SIGKILL)
    os.waitpid(pid, 0)
    w.pid = 0  # reaped here, as if it had died on its own
if how == "abandoned":  # the command failed before its figure: close() ends and reaps the child
    w.close()
    try:
        os.waitpid(pid, os.WNOHANG)
        raise SystemExit("child not reaped")
    except ChildProcessError:
        pass
    print("REAPED", "matplotlib" in sys.modules)
    raise SystemExit(0)
w.draw(tr, out / "figure.png", None)
w.finish()
w.close()
print("RESULT", w.child_error is None, "matplotlib" in sys.modules, (out / "figure.png").stat().st_size > 0)
"""


def _probe(how, tmp_path):
    res = subprocess.run([sys.executable, "-c", PROBE, how, str(tmp_path)], capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    return res.stdout.split()


def test_the_child_draws_and_the_parent_never_imports_matplotlib(tmp_path):
    assert _probe("normal", tmp_path)[-4:] == ["RESULT", "True", "False", "True"]


@pytest.mark.parametrize("how", ["child exits", "child killed"])
def test_a_child_that_fails_leaves_the_figure_to_the_parent(tmp_path, how):
    # the parent notices (no answer, or a broken pipe), draws the figure itself, so imports matplotlib
    assert _probe(how, tmp_path)[-4:] == ["RESULT", "False", "True", "True"]


def test_an_abandoned_child_is_ended_and_reaped(tmp_path):
    assert _probe("abandoned", tmp_path)[-2:] == ["REAPED", "False"]


def test_bad_input_after_the_fork_is_one_line_and_leaves_nothing(tmp_path):
    res, out = _run(["free-motion", "--set", "simulation.duration_s=0.05", "--style", "no-such-style"],
                    tmp_path, "bad")
    assert res.returncode == 2 and res.stderr.startswith("error: --style"), res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and not out.exists() and not list(tmp_path.iterdir())
