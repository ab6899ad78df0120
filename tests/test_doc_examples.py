"""Every example in README.md and docs/*.md runs: the fenced code blocks are extracted and executed.

- ```bash / ```sh / ```shell: run by bash (-e -o pipefail) in a fresh folder per document, where
  `passivelink` is this tree's CLI (`python -m passivelink`, PYTHONPATH = src); the blocks of one
  document run in order in that folder, so a later block reads what an earlier one wrote.
- ```python: executed statement by statement in the same folder; an expression statement whose
  trailing comment is a Python literal (`tr.array.shape   # (10000, 36)`) must evaluate to it.
- ```toml: a scenario file, validated as one.
- A block preceded by `<!-- not-run: reason -->` is not run (live, network, minutes-long or
  recursive commands; keep the list short), one preceded by `<!-- excerpt: path -->` must appear
  in that file line by line, in order (trailing comments aside).
- Output shown in the docs is checked where it is marked: an untagged block preceded by
  `<!-- output -->` holds lines of what the runnable block before it printed (stdout), in order
  (`...` lines stand for the rest); an untagged block starting with `$ ` is a terminal transcript:
  each `$ command` runs and prints exactly the lines under it (stdout and stderr).
  Other fences (json, text, diagrams, unmarked output) are not examples.
"""

from __future__ import annotations

import ast
import contextlib
import io
import os
import re
import subprocess
import sys
import tokenize
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHELL = {"bash", "sh", "shell"}
RUN = SHELL | {"python", "toml"}
_FENCE = re.compile(r"^```(\w*)\s*$")
_MARK = re.compile(r"^<!--\s*(not-run|excerpt|output)(?::\s*(.+?))?\s*-->$")
# Documents whose examples take more than a few seconds are marked slow (run by `make test`, not by
# test-fast): those that start the CLI (each command is a new process: ~1-3 s of start-up and its
# runs), and these, whose Python examples run a batch sweep.
SLOW_PYTHON_DOCS = {"sweeps.md"}


@dataclass
class Block:
    doc: Path
    line: int  # 1-based line of the opening fence
    lang: str
    text: str
    mark: str = ""  # "", "not-run", "excerpt" or "output"
    arg: str = ""

    @property
    def where(self) -> str:
        return f"{self.doc.relative_to(ROOT)}:{self.line}"


def blocks(doc: Path) -> list[Block]:
    """The fenced blocks of a Markdown file, with the marker comment on the line before (blank
    lines between allowed)."""
    lines = doc.read_text().split("\n")
    out, i = [], 0
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        j = i + 1
        while not lines[j].startswith("```"):
            j += 1
        k = i - 1
        while k >= 0 and not lines[k].strip():
            k -= 1
        mark = _MARK.match(lines[k].strip()) if k >= 0 else None
        kind, arg = mark.groups() if mark else ("", "")
        out.append(Block(doc, i + 1, m.group(1), "\n".join(lines[i + 1:j]) + "\n", kind, arg or ""))
        i = j + 1
    return out


ALL = [b for d in DOCS for b in blocks(d)]


def _cli_dir(tmp: Path) -> Path:
    """A bin folder whose `passivelink` is this tree's CLI under the test's interpreter."""
    bin_dir = tmp / ".bin"
    bin_dir.mkdir(exist_ok=True)
    exe = bin_dir / "passivelink"
    exe.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m passivelink "$@"\n')
    exe.chmod(0o755)
    return bin_dir


def _env(cwd: Path) -> dict:
    env = {**os.environ, "PATH": f"{_cli_dir(cwd)}{os.pathsep}{os.environ.get('PATH', '')}",
           "PYTHONPATH": str(ROOT / "src")}
    env.pop("MPLBACKEND", None)
    return env


def run_shell(block: Block, cwd: Path) -> str:
    """Run the block; returns its stdout."""
    r = subprocess.run(["bash", "-e", "-o", "pipefail", "-c", block.text], cwd=cwd, env=_env(cwd),
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, f"{block.where} failed (exit {r.returncode}):\n{block.text}\n{r.stderr[-3000:]}"
    return r.stdout


def is_transcript(block: Block) -> bool:
    return block.lang == "" and block.text.startswith("$ ")


def run_transcript(block: Block, cwd: Path) -> None:
    """Each `$ command` of the block prints exactly the lines below it (stdout + stderr)."""
    steps: list[tuple[str, list[str]]] = []
    for line in block.text.rstrip("\n").split("\n"):
        if line.startswith("$ "):
            steps.append((line[2:], []))
        else:
            steps[-1][1].append(line)
    for cmd, expected in steps:
        r = subprocess.run(["bash", "-c", cmd], cwd=cwd, env=_env(cwd), stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True, timeout=600)
        got = r.stdout.rstrip("\n").split("\n")
        assert got == expected, f"{block.where}: `{cmd}` printed\n" + "\n".join(got)


def check_output(block: Block, printed: str, source: Block) -> None:
    """The lines of an `output` block appear, in order, in what `source` printed."""
    lines = printed.split("\n")
    pos = 0
    for want in (x for x in block.text.split("\n") if x.strip() and x.strip() != "..."):
        while pos < len(lines) and lines[pos].rstrip() != want.rstrip():
            pos += 1
        assert pos < len(lines), (f"{block.where}: {want!r} is not (in order) in what {source.where} printed:\n"
                                  + printed[-4000:])
        pos += 1


def _literal_comment(source_line: str):
    """(True, value) if the line ends in a comment that is a Python literal, else (False, None)."""
    try:
        toks = list(tokenize.generate_tokens(io.StringIO(source_line).readline))
    except (tokenize.TokenError, SyntaxError):
        return False, None
    for tok in toks:
        if tok.type == tokenize.COMMENT:
            try:
                return True, ast.literal_eval(tok.string[1:].strip())
            except (ValueError, SyntaxError):
                return False, None
    return False, None


def run_python(block: Block, cwd: Path, monkeypatch) -> tuple[int, str]:
    """Execute the block; returns how many literal comments it checked, and what it printed."""
    with contextlib.redirect_stdout(io.StringIO()) as out:
        checked = _exec_python(block, cwd, monkeypatch)
    return checked, out.getvalue()


def _exec_python(block: Block, cwd: Path, monkeypatch) -> int:
    monkeypatch.chdir(cwd)
    tree = ast.parse(block.text)
    lines = block.text.split("\n")
    ns: dict = {"__name__": "__doc_example__"}
    checked = 0
    for node in tree.body:
        where = f"{block.where} (line {block.line + node.lineno})"
        if isinstance(node, ast.Expr) and node.lineno == node.end_lineno:
            value = eval(compile(ast.Expression(node.value), where, "eval"), ns)
            has, expected = _literal_comment(lines[node.lineno - 1])
            if has:
                assert value == expected, f"{where}: the comment says {expected!r}, the code gives {value!r}"
                checked += 1
        else:
            exec(compile(ast.Module([node], type_ignores=[]), where, "exec"), ns)
    return checked


_TRAILING_COMMENT = re.compile(r"\s+#[^'\"]*$")


def _code(line: str) -> str:
    """A line without its trailing comment (an excerpt may annotate the code it quotes)."""
    return _TRAILING_COMMENT.sub("", line.rstrip())


def check_excerpt(block: Block) -> None:
    source = [_code(x) for x in (ROOT / block.arg).read_text().split("\n")]
    pos = 0
    for line in (_code(x) for x in block.text.split("\n") if x.strip()):
        while pos < len(source) and source[pos] != line:
            pos += 1
        assert pos < len(source), f"{block.where}: {line!r} is not (in order) in {block.arg}"
        pos += 1


def _doc_param(doc: Path):
    starts_cli = any((b.lang in SHELL or is_transcript(b)) and b.mark != "not-run" for b in blocks(doc))
    marks = [pytest.mark.slow] if starts_cli or doc.name in SLOW_PYTHON_DOCS else []
    return pytest.param(doc, id=doc.name, marks=marks)


@pytest.mark.parametrize("doc", [_doc_param(d) for d in DOCS
                                 if any(b.lang in RUN or is_transcript(b) for b in blocks(d))])
def test_the_examples_of_a_document_run(doc, tmp_path, monkeypatch):
    from passivelink.scenario.loader import from_toml

    ran = 0
    last: tuple[Block, str] | None = None  # the last block run and what it printed
    for block in blocks(doc):
        if block.mark == "output":
            assert last is not None, f"{block.where}: an output block with no example run before it"
            check_output(block, last[1], last[0])
            continue
        if is_transcript(block) and block.mark != "not-run":
            run_transcript(block, tmp_path)
            ran += 1
            continue
        if block.lang not in RUN or block.mark == "not-run":
            continue
        printed = ""
        if block.mark == "excerpt":
            check_excerpt(block)
        elif block.lang in SHELL:
            printed = run_shell(block, tmp_path)
        elif block.lang == "python":
            printed = run_python(block, tmp_path, monkeypatch)[1]
        else:
            from_toml(block.text)
        last = (block, printed)
        ran += 1
    assert ran, f"{doc.name}: every example is marked not-run"


def test_blocks_not_run_are_few_marked_and_give_a_reason():
    skipped = [b for b in ALL if b.mark == "not-run"]
    assert all(b.arg for b in skipped)
    assert all(b.lang in RUN or is_transcript(b) for b in ALL if b.mark in ("not-run", "excerpt")), \
        "a marker before a block that would not run anyway"
    assert all(b.lang == "" for b in ALL if b.mark == "output"), "an output block is an untagged fence"
    for b in ALL:
        if b.mark == "excerpt":
            assert (ROOT / b.arg).is_file(), f"{b.where}: excerpt of a missing file {b.arg}"
    runnable = [b for b in ALL if b.lang in RUN]
    assert len(skipped) <= 10 and len(skipped) < len(runnable) / 3, [b.where for b in skipped]


def test_the_runner_catches_a_wrong_comment_a_failing_command_and_a_changed_excerpt(tmp_path, monkeypatch):
    doc = tmp_path / "x.md"
    doc.write_text("```python\n(1 + 1, 'a')   # (2, 'b')\n```\n\n```bash\nfalse | true\n```\n\n"
                   "<!-- excerpt: tests/test_doc_examples.py -->\n```python\nSHELL = {'fish'}\n```\n")
    doc_blocks = [Block(**{**vars(b), "doc": ROOT / "x.md"}) for b in blocks(doc)]
    py, sh, ex = doc_blocks
    with pytest.raises(AssertionError, match="the comment says"):
        run_python(py, tmp_path, monkeypatch)
    with pytest.raises(AssertionError, match="failed"):
        run_shell(Block(sh.doc, sh.line, "bash", "passivelink run no-such-scenario\n"), tmp_path)
    with pytest.raises(AssertionError, match="failed"):  # pipefail: a failing command inside a pipe counts
        run_shell(sh, tmp_path)
    with pytest.raises(AssertionError, match="not \\(in order\\)"):
        check_excerpt(ex)
    assert run_python(Block(py.doc, 1, "python", "x = 3\nx * 2   # 6\nx   # a number\nprint(x)\n"), tmp_path,
                      monkeypatch) == (1, "3\n")
    out = Block(py.doc, 9, "", "a\n...\nc\n", "output")
    check_output(out, "a\nb\nc\n", py)
    with pytest.raises(AssertionError, match="not \\(in order\\)"):
        check_output(out, "c\na\n", py)
    run_transcript(Block(py.doc, 1, "", "$ echo hi; echo err >&2\nhi\nerr\n"), tmp_path)
    with pytest.raises(AssertionError, match="printed"):
        run_transcript(Block(py.doc, 1, "", "$ echo hi\nho\n"), tmp_path)
