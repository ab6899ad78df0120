"""core/io.stage_outputs: an interrupt between the renames never leaves a folder that looks complete.

A new --out appears by one rename (whole or not at all); into an existing --out, each file is
renamed and the completion marker is removed first and written last. The renames are interrupted
(monkeypatched os.replace / os.rename raising KeyboardInterrupt) after every possible count.
"""

import json
import os

import pytest

from passivelink.core import io as cio
from passivelink.core.io import COMPLETE_MARKER, outputs_complete, stage_outputs

FILES = {"trace.parquet": b"new trace", "metrics.json": b"{}", "sub/figure.png": b"png!"}


def _write(tmp):
    for name, data in FILES.items():
        (tmp / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp / name).write_bytes(data)


def _interrupt_after(monkeypatch, name, calls):
    real = getattr(os, name)
    done = [0]

    def fake(src, dst, *a, **k):
        if done[0] >= calls:
            raise KeyboardInterrupt
        done[0] += 1
        return real(src, dst, *a, **k)

    monkeypatch.setattr(cio.os, name, fake)


def test_a_new_out_appears_by_one_rename_whole(tmp_path, monkeypatch):
    out = tmp_path / "a" / "b" / "out"
    renames = []
    real = os.rename
    monkeypatch.setattr(cio.os, "rename", lambda s, d: (renames.append((s, d)), real(s, d)))
    monkeypatch.setattr(cio.os, "replace", lambda *a: pytest.fail("no per-file rename for a new folder"))
    with stage_outputs(out) as tmp:
        _write(tmp)
    assert len(renames) == 1
    assert {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()} == set(FILES)
    assert not (out / COMPLETE_MARKER).exists()  # one rename: nothing to mark
    assert oct(out.stat().st_mode & 0o777) == oct(cio.DIR_MODE)  # not mkdtemp's private 0700
    assert [p.name for p in tmp_path.iterdir()] == ["a"]  # the staging folder is gone


def test_an_interrupted_rename_of_a_new_out_leaves_no_out(tmp_path, monkeypatch):
    out = tmp_path / "out"
    _interrupt_after(monkeypatch, "rename", 0)
    with pytest.raises(KeyboardInterrupt):
        with stage_outputs(out) as tmp:
            _write(tmp)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("calls", range(len(FILES) + 1))
def test_an_interrupt_between_renames_into_an_existing_out_never_looks_complete(tmp_path, monkeypatch, calls):
    out = tmp_path / "out"
    with stage_outputs(out) as tmp:  # a first, complete run into a new folder...
        (tmp / "trace.parquet").write_bytes(b"old trace")
        (tmp / "keep.txt").write_bytes(b"not ours")
    with stage_outputs(out) as tmp:  # ... and a second one into it: marked complete
        (tmp / "trace.parquet").write_bytes(b"old trace 2")
    assert outputs_complete(out)
    _interrupt_after(monkeypatch, "replace", calls)
    with pytest.raises(KeyboardInterrupt):
        with stage_outputs(out) as tmp:
            _write(tmp)
    assert not (out / COMPLETE_MARKER).exists() and not outputs_complete(out)
    new = sum((out / n).exists() and (out / n).read_bytes() == d for n, d in FILES.items())
    assert new == calls  # exactly the files renamed before the interrupt are new; no marker says otherwise
    assert (out / "keep.txt").read_bytes() == b"not ours"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no staging folder left


def test_a_finished_move_into_an_existing_out_is_marked_with_its_files(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "nodes").mkdir()  # as `live` leaves it before its outputs are moved in
    with stage_outputs(out) as tmp:
        _write(tmp)
    listing = json.loads((out / COMPLETE_MARKER).read_text())["files"]
    assert sorted(f["file"] for f in listing) == sorted(FILES)
    assert outputs_complete(out)
    (out / "metrics.json").write_bytes(b"{changed}")  # a listed file not as written
    assert not outputs_complete(out)


def test_an_error_while_writing_leaves_an_existing_out_and_its_marker_untouched(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    with stage_outputs(out) as tmp:
        _write(tmp)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with pytest.raises(ValueError):
        with stage_outputs(out) as tmp:
            (tmp / "trace.parquet").write_bytes(b"half")
            raise ValueError("figure failed")
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before and outputs_complete(out)
