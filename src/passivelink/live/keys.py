"""Shared HMAC keys: 32 random bytes stored as one line of hex in a file readable only by its owner.

Both nodes need the same key file (`--key-file`); the proxy needs none (it relays bytes). Copy the
file to the second machine over a channel you trust (scp, a config-management secret).
"""

from __future__ import annotations

import os
import secrets
import stat
from pathlib import Path

KEY_BYTES = 32
MIN_KEY_BYTES = 16


class KeyFileError(ValueError):
    """A key file cannot be used; the message names it and says why."""


def generate_key() -> bytes:
    return secrets.token_bytes(KEY_BYTES)


def write_key_file(path: str | Path, key: bytes | None = None, overwrite: bool = False) -> Path:
    """Write `key` (default: a new one) as hex to `path` with mode 0600. Refuses to overwrite."""
    path = Path(path)
    key = key if key is not None else generate_key()
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if overwrite else os.O_EXCL)
    try:
        fd = os.open(path, flags, 0o600)
    except FileExistsError:
        raise KeyFileError(f"key file {str(path)!r} exists; pass --force to replace it") from None
    except OSError as exc:
        raise KeyFileError(f"key file {str(path)!r}: cannot write ({exc.strerror})") from None
    with os.fdopen(fd, "w") as fh:
        fh.write(key.hex() + "\n")
    os.chmod(path, 0o600)
    return path


def read_key_file(path: str | Path) -> bytes:
    """Key bytes from a hex key file. Raises KeyFileError with a one-line reason."""
    path = Path(path)
    try:
        text = path.read_text().strip()
    except OSError as exc:
        raise KeyFileError(f"key file {str(path)!r}: cannot read ({exc.strerror})") from None
    try:
        key = bytes.fromhex(text)
    except ValueError:
        raise KeyFileError(f"key file {str(path)!r}: expected one line of hex digits (make one with 'passivelink keygen')") from None
    if len(key) < MIN_KEY_BYTES:
        raise KeyFileError(f"key file {str(path)!r}: key has {len(key)} bytes, need at least {MIN_KEY_BYTES}")
    return key


def key_file_is_private(path: str | Path) -> bool:
    """True if neither group nor others can read the file (a warning, not an error, otherwise)."""
    mode = Path(path).stat().st_mode
    return not (mode & (stat.S_IRWXG | stat.S_IRWXO))
