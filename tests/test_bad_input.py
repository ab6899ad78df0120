"""Generated bad input (tests/badinput.py): every case exits 2 with one line, no traceback, nothing written.

The cases come from the scenario models and from hostile files and paths (see tests/badinput.py).
Most run in-process through `main(argv)` (milliseconds each: validation refuses them before any
simulation); a sample runs the real CLI in a subprocess to check the process's exit status and
stderr end to end. The slow tier runs every case (over 2,000), the fast tier a stratified sample.
"""

from __future__ import annotations

import collections
import os
import random
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
import typer.main

import badinput
from passivelink.cli.main import main

FAST_SAMPLE = 200
SUBPROCESS_FAST = 4
SUBPROCESS_SLOW = 6
EDGE_SLOW = 10  # of 202 (one field at one end of its range each); every run draws its figure


# Folders of generated inputs (hundreds of files): their names are tracked, not each file's stat,
# which would cost more than the cases themselves. Everything else is tracked by size and mtime.
_NAMES_ONLY = ("inputs/fields", "inputs/toml", "inputs/csv", "inputs/parquet")


def _tree(root: Path) -> dict[str, tuple]:
    """Every entry under root (hidden ones included) with its type, and a file's size and mtime."""
    out = {}
    stack = [(str(root), "")]
    while stack:
        path, rel = stack.pop()
        with os.scandir(path) as it:
            for e in it:
                r = f"{rel}{e.name}"
                if e.is_dir(follow_symlinks=False):
                    # a folder's mtime is left out: the writable-folder probe of --out (a temporary
                    # folder, removed at once) touches it without leaving anything
                    out[r] = ("dir",)
                    stack.append((e.path, r + "/"))
                elif r.startswith(_NAMES_ONLY):
                    out[r] = ("file",)
                else:
                    st = e.stat(follow_symlinks=False)
                    out[r] = (stat.S_IFMT(st.st_mode), st.st_size, st.st_mtime_ns)
    return out


def _outside_targets(case) -> list[Path]:
    """Absolute --out targets outside the test's folder (e.g. /proc/...), which must not appear."""
    argv = list(case.argv)
    return [Path(argv[i + 1]) for i, a in enumerate(argv[:-1]) if a == "--out" and argv[i + 1].startswith(("/proc", "/sys"))]


def problems_of(code, out: str, err: str, before: dict, after: dict, case) -> list[str]:
    bad = []
    if code != 2:
        bad.append(f"exit {code}")
    lines = err.splitlines()
    if len(lines) != 1:
        bad.append(f"{len(lines)} lines on stderr")
    elif not lines[0].startswith("error: "):
        bad.append("stderr does not start with 'error: '")
    if "Traceback" in err or "Traceback" in out:
        bad.append("traceback")
    changed = sorted(set(after) ^ set(before) | {k for k in after if k in before and after[k] != before[k]})
    if changed:
        bad.append(f"wrote {changed[:3]}")
    for t in _outside_targets(case):
        if os.path.lexists(t):
            bad.append(f"created {t}")
    return bad


def run_in_process(case, capsys, root: Path) -> list[str]:
    before = _tree(root)
    try:
        main(list(case.argv))
        code = 0
    except SystemExit as exc:
        code = exc.code
    except BaseException as exc:  # anything that escapes run_cli is a leak
        capsys.readouterr()
        return [f"raised {type(exc).__name__}: {str(exc)[:100]}"]
    out, err = capsys.readouterr()
    return problems_of(code, out, err, before, _tree(root), case)


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad-input")
    inputs = root / "inputs"
    inputs.mkdir()
    return root, badinput.cases(inputs)


def _build_cli_once(monkeypatch) -> None:
    """Typer rebuilds the whole click command tree on every call (~80 % of an in-process case);
    a process does that once. Build it once here too: the same command objects, so the cases still
    run the real CLI (run_cli -> Typer -> click -> the command)."""
    build = typer.main.get_command
    cache = {}

    def get_command(app):
        if id(app) not in cache:
            cache[id(app)] = build(app)
        return cache[id(app)]

    monkeypatch.setattr(typer.main, "get_command", get_command)


def _check(cases, root: Path, capsys, monkeypatch) -> None:
    work = root / "work"
    work.mkdir(exist_ok=True)
    monkeypatch.chdir(work)  # default output folders (out/...) would appear here
    _build_cli_once(monkeypatch)
    tried, clean = collections.Counter(), collections.Counter()
    failures = []
    slowest = []
    for case in cases:
        t0 = time.perf_counter()
        bad = run_in_process(case, capsys, root)
        slowest.append((time.perf_counter() - t0, str(case)[:150]))
        tried[case.group] += 1
        if bad:
            failures.append(f"{case}: {'; '.join(bad)}")
        else:
            clean[case.group] += 1
    summary = ", ".join(f"{g} {clean[g]}/{tried[g]}" for g in tried)
    print(f"\nbad input, clean/tried by group: {summary}; total {sum(clean.values())}/{sum(tried.values())}")
    slowest.sort(reverse=True)
    print("slowest cases [s]: " + "; ".join(f"{t:.2f} {c}" for t, c in slowest[:8]))  # for whoever trims the suite
    assert not failures, f"{len(failures)} of {len(cases)} not clean:\n" + "\n".join(failures[:25])


def _check_subprocesses(cases, root: Path) -> None:
    """The real process: exit status 2, one stderr line, no traceback, nothing written."""
    work = root / "work-sub"
    work.mkdir(exist_ok=True)
    env = {**os.environ, "COLUMNS": "60"}
    failures = []
    for i in range(0, len(cases), 4):  # four at a time: start-up (imports) dominates
        batch = cases[i:i + 4]
        before = _tree(root)
        procs = [subprocess.Popen([sys.executable, "-m", "passivelink", *c.argv], cwd=work, env=env,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, errors="replace")
                 for c in batch]
        results = [(c, *p.communicate(timeout=300), p.returncode) for c, p in zip(batch, procs)]
        after = _tree(root)
        for c, out, err, code in results:
            bad = problems_of(code, out, err, before, after, c)
            if bad:
                failures.append(f"{c}: {'; '.join(bad)} (stderr: {err[-300:]!r})")
    assert not failures, "\n".join(failures)


def test_a_sample_of_generated_bad_input_is_refused_cleanly(generated, capsys, monkeypatch):
    root, cases = generated
    chosen = badinput.sample(cases, FAST_SAMPLE)
    assert len(chosen) >= 150
    _check(chosen, root, capsys, monkeypatch)


def test_generated_bad_input_in_real_processes(generated):
    root, cases = generated
    _check_subprocesses(badinput.sample(cases, SUBPROCESS_FAST, seed=1)[:SUBPROCESS_FAST], root)


@pytest.mark.slow
def test_all_generated_bad_input_is_refused_cleanly(generated, capsys, monkeypatch):
    root, cases = generated
    assert len(cases) >= 2000
    _check(cases, root, capsys, monkeypatch)


@pytest.mark.slow
def test_more_generated_bad_input_in_real_processes(generated):
    root, cases = generated
    by_group = badinput.sample(cases, len({c.group for c in cases}) * 2, seed=2)
    chosen = [c for i, c in enumerate(by_group) if i % 2 == 0][:SUBPROCESS_SLOW]
    _check_subprocesses(chosen, root)


def _edge(cases, root: Path, capsys, monkeypatch) -> None:
    """Each case either runs (exit 0, its three files whole in --out) or is refused cleanly (exit 2,
    one line, nothing written); never a traceback, never a half-written folder."""
    work = root / "work-edge"
    work.mkdir(exist_ok=True)
    monkeypatch.chdir(work)
    _build_cli_once(monkeypatch)
    failures, counts = [], collections.Counter()
    for i, case in enumerate(cases):
        out_dir = work / f"o{i}"
        argv = [*case.argv, "--out", str(out_dir)]
        before = _tree(root)
        try:
            main(argv)
            code = 0
        except SystemExit as exc:
            code = exc.code
        except BaseException as exc:
            capsys.readouterr()
            failures.append(f"{case}: raised {type(exc).__name__}: {str(exc)[:100]}")
            continue
        out, err = capsys.readouterr()
        counts[code] += 1
        if code == 2:
            bad = problems_of(code, out, err, before, _tree(root), case)
        elif code == 0:
            bad = [] if sorted(p.name for p in out_dir.iterdir()) == ["figure.png", "metrics.json", "trace.parquet"] \
                else [f"wrote {sorted(p.name for p in out_dir.iterdir())}"]
            bad += ["traceback"] if "Traceback" in err + out else []
        else:
            bad = [f"exit {code}"]
        if bad:
            failures.append(f"{case}: {'; '.join(bad)} ({err.strip()[-200:]!r})")
    print(f"\nvalues at the bounds: {len(cases)} runs, exit codes {dict(counts)}")
    assert not failures, "\n".join(failures[:20])


@pytest.mark.slow
def test_values_at_the_bounds_run_or_are_refused_cleanly(generated, capsys, monkeypatch):
    root, _ = generated
    cases = badinput.edge_cases()
    _edge(random.Random(3).sample(cases, min(EDGE_SLOW, len(cases))), root, capsys, monkeypatch)
