"""Atomic file writing: every output file appears whole or not at all."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path


def atomic_write(path: str | Path, write) -> Path:
    """Call write(tmp_path) on a temporary file in the same folder, then rename it to `path`.

    Nothing half-written is left behind: on any error (or an interrupt) the temporary file is
    removed and `path` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_json(path: str | Path, data, default=None) -> Path:
    """`data` as indented JSON (NaN/inf refused), written atomically."""
    text = json.dumps(data, indent=2, allow_nan=False, default=default)
    return atomic_write(path, lambda p: Path(p).write_text(text + "\n"))


def write_text(path: str | Path, text: str) -> Path:
    """A text file, written atomically."""
    return atomic_write(path, lambda p: Path(p).write_text(text))
