"""Atomic file writing: every output file appears whole or not at all."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

# The process's umask, read once (os.umask can only be read by setting it): files are created with
# the mode an ordinary open() would give them, not mkstemp's private 0600.
_UMASK = os.umask(0o022)
os.umask(_UMASK)
FILE_MODE = 0o666 & ~_UMASK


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
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_json(path: str | Path, data, default=None, *, indent: int = 2, allow_nan: bool = False,
               end: str = "\n") -> Path:
    """`data` as indented JSON followed by `end`, written atomically; every JSON file goes through here.

    NaN/inf are refused unless allow_nan (then they appear as NaN/Infinity, which strict JSON
    readers reject). `default` converts what json cannot (as json.dumps's).
    """
    text = json.dumps(data, indent=indent, allow_nan=allow_nan, default=default)
    return atomic_write(path, lambda p: Path(p).write_text(text + end))


def write_text(path: str | Path, text: str) -> Path:
    """A text file, written atomically."""
    return atomic_write(path, lambda p: Path(p).write_text(text))
