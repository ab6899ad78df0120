"""Atomic file writing: every output file appears whole or not at all."""

from __future__ import annotations

import errno
import json
import math
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

# The process's umask, read once (os.umask can only be read by setting it): files are created with
# the mode an ordinary open() would give them, not mkstemp's private 0600.
_UMASK = os.umask(0o022)
os.umask(_UMASK)
FILE_MODE = 0o666 & ~_UMASK
DIR_MODE = 0o777 & ~_UMASK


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


class OutputPathError(ValueError):
    """An output folder cannot be used (the CLI prints it as one line and exits with 2)."""


NAME_MAX_BYTES = 255  # longest file name of the usual file systems (ext4, xfs, btrfs, tmpfs, APFS)
PATH_MAX_BYTES = 4096


def _os_reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def check_output_dir(out: str | Path, what: str = "--out") -> Path:
    """Refuse an output folder that cannot be created: a NUL byte, a name or path too long, an
    existing file in the way, an ancestor that is not a folder, no permission, a read-only file
    system (probed with a temporary folder, removed at once). Returns the nearest existing ancestor
    (where stage_outputs puts its temporary folder)."""
    text = os.fspath(out)
    if not text:
        raise OutputPathError(f"{what} '': empty path")
    out = Path(out)
    shown = repr(text if len(text) <= 120 else text[:117] + "...")
    if "\x00" in text:
        raise OutputPathError(f"{what} {shown}: a path cannot contain a NUL byte")
    try:
        encoded = os.fsencode(text)
    except UnicodeError:
        raise OutputPathError(f"{what} {shown}: not a valid file name on this system") from None
    if len(encoded) > PATH_MAX_BYTES - 300 or any(len(os.fsencode(p)) > NAME_MAX_BYTES - 40 for p in out.parts):
        raise OutputPathError(f"{what} {shown}: path too long (a folder name is at most {NAME_MAX_BYTES - 40} "
                              f"bytes here, the path at most {PATH_MAX_BYTES - 300})")
    anc = out
    try:
        while not anc.exists():
            if anc.is_symlink():
                raise OutputPathError(f"{what} {shown}: {str(anc)!r} is a broken symbolic link")
            anc = anc.parent
        if not anc.is_dir():
            where = "" if anc == out else f" ({str(anc)!r} is a file)"
            raise OutputPathError(f"{what} {shown}: exists and is not a folder{where}")
    except OSError as exc:
        raise OutputPathError(f"{what} {shown}: cannot use ({_os_reason(exc)})") from None
    try:  # a real probe: os.access says yes to root on /proc, and cannot see every read-only mount
        os.rmdir(tempfile.mkdtemp(dir=anc, prefix=".passivelink-probe-"))
    except OSError as exc:
        raise OutputPathError(f"{what} {shown}: cannot create a folder in {str(anc)!r} ({_os_reason(exc)})") from None
    return anc


COMPLETE_MARKER = ".passivelink-complete.json"  # see stage_outputs


@contextmanager
def stage_outputs(out: str | Path, what: str = "--out"):
    """Yield a temporary folder in which a command writes all its outputs; when the block ends
    without an error they are moved into `out`; on any error or interrupt the temporary folder is
    removed and `out` is untouched.

    The guarantee (docs/live.md, Outputs):
    - `out` did not exist: the whole folder is moved into place with one rename, so `out` appears
      with every output or does not appear at all (an interrupt can leave the missing parent
      folders of `out`, empty).
    - `out` exists (a second run into it, or `live`, whose nodes/ folder is written during the
      run): no one rename can replace several files, so each file is renamed into place
      (atomically each), framed by a marker: COMPLETE_MARKER is removed from `out` before the
      first rename and written (atomically) after the last, listing the files and their sizes.
      Interrupted in between, `out` holds a mix of new and old files and no marker: such a folder
      is complete exactly when outputs_complete(out) says so.

    The temporary folder is made next to `out` (in its nearest existing ancestor), so the renames
    stay on one file system. Errors of the folder itself are one-line OutputPathErrors.
    """
    out = Path(out)
    anc = check_output_dir(out, what)
    shown = repr(str(out) if len(str(out)) <= 120 else str(out)[:117] + "...")
    try:
        tmp = Path(tempfile.mkdtemp(dir=anc, prefix=f".{out.name[:40] or 'out'}.partial-"))
    except OSError as exc:
        raise OutputPathError(f"{what} {shown}: cannot create a folder in {str(anc)!r} ({_os_reason(exc)})") from None
    try:
        try:
            yield tmp
        except OSError as exc:  # writing the outputs failed (no space left, quota): one line, nothing kept
            raise OutputPathError(f"{what} {shown}: cannot write ({_os_reason(exc)})") from None
        if not _rename_whole(tmp, out, what, shown):
            _move_into(tmp, out, what, shown)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _rename_whole(tmp: Path, out: Path, what: str, shown: str) -> bool:
    """Move the staged folder to `out` with one rename if `out` does not exist; False if it does."""
    if out.exists() or out.is_symlink():
        return False
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        os.chmod(tmp, DIR_MODE)  # mkdtemp's folder is private (0700); an output folder gets the usual mode
        os.rename(tmp, out)
    except FileExistsError:
        return False  # `out` appeared meanwhile: the per-file path below
    except OSError as exc:
        if exc.errno in (errno.EEXIST, errno.ENOTEMPTY):
            return False
        raise OutputPathError(f"{what} {shown}: cannot write ({_os_reason(exc)})") from None
    return True


def _move_into(tmp: Path, out: Path, what: str, shown: str) -> None:
    files = sorted(p for p in tmp.rglob("*") if not p.is_dir())
    targets = [out / p.relative_to(tmp) for p in files]
    for t in targets:  # checked before anything moves: a folder in the way fails now, not half-way
        if t.is_dir() and not t.is_symlink():
            raise OutputPathError(f"{what} {shown}: {str(t)!r} is a folder in the way of an output file")
    listing = [{"file": str(p.relative_to(tmp)), "bytes": p.stat().st_size} for p in files]
    try:
        (out / COMPLETE_MARKER).unlink(missing_ok=True)  # from here until the last rename: not complete
        for src, dst in zip(files, targets):
            dst.parent.mkdir(parents=True, exist_ok=True)
            os.replace(src, dst)
        write_json(out / COMPLETE_MARKER, {"complete": True, "files": listing})
    except OSError as exc:
        raise OutputPathError(f"{what} {shown}: cannot write ({_os_reason(exc)})") from None


def outputs_complete(out: str | Path) -> bool:
    """Whether the per-file move into an existing `out` finished: its marker is there and every
    file it lists is there with its size. (A folder made by the one rename needs no marker.)"""
    out = Path(out)
    try:
        listing = json.loads((out / COMPLETE_MARKER).read_text())["files"]
        return all((out / f["file"]).stat().st_size == f["bytes"] for f in listing)
    except (OSError, ValueError, KeyError, TypeError):
        return False


def write_parquet(path: str | Path, table) -> Path:
    """A pyarrow Table as Parquet, atomically, with a CRC-32 checksum in every data page header so
    that a flipped bit is an error when read back (read_parquet), not silently different numbers.

    Dictionary encoding only for text columns (as sweep/results.py writes its table): on float
    columns, where nearly every value differs, pyarrow tries it page by page and falls back, which
    was most of the write time of a trace (5,000 x 36 float64: 9.2 ms with it, 3.6 ms without, and
    a 17 % smaller file; measured)."""
    import pyarrow as pa  # lazy: pyarrow (~0.1-0.3 s) only when a Parquet file is written
    import pyarrow.parquet as pq

    text = [f.name for f in table.schema if pa.types.is_string(f.type) or pa.types.is_large_string(f.type)]
    return atomic_write(Path(path), lambda p: pq.write_table(table, p, write_page_checksum=True,
                                                             use_dictionary=text or False))


def read_parquet(path: str | Path, columns: list[str] | None = None):
    """A Parquet file (or only its `columns`) as a pyarrow Table, verifying the page checksums
    written by write_parquet.

    Raises OSError / pyarrow's errors as pyarrow does (callers turn them into their one-line error);
    a folder is refused (pyarrow would read it as a dataset of every file inside). Read through
    pq.ParquetFile, not pq.read_table: read_table goes through pyarrow.dataset, which imports
    pandas (~60 MB resident, ~0.3 s) for one file.
    """
    import pyarrow.parquet as pq  # lazy: see write_parquet

    if not Path(path).is_file():
        raise FileNotFoundError(2, "not a file", str(path))
    with pq.ParquetFile(path, page_checksum_verification=True) as f:
        return f.read(columns=columns)


def footer_digest(meta: bytes, schema, num_rows: int) -> str:
    """sha256 of a Parquet file's embedded metadata, column names and types, and row count: what the
    page checksums do not cover (the footer). Traces, node traces and proxy logs store it beside
    their metadata, and their readers compare."""
    import hashlib

    h = hashlib.sha256(meta)
    for f in schema:
        h.update(f"\n{f.name}:{f.type}".encode())
    h.update(f"\nrows={num_rows}".encode())
    return h.hexdigest()


def json_safe(x):
    """`x` with every non-finite float replaced by None, through dicts, lists and tuples: strict JSON
    (null for "does not apply" / "not measured"), as the summaries and --json outputs write it."""
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
