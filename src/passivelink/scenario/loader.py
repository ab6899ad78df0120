"""Scenario discovery, loading, overrides and clean one-line errors."""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import tomli_w
from pydantic import ValidationError

from .config import Scenario
# the override machinery lives in overrides.py (shared with Scenario.with_); re-exported here
from .overrides import ScenarioError, _one_line, apply_override, format_error, parse_set, parse_value  # noqa: F401


def builtin_names() -> list[str]:
    files = resources.files(__package__) / "builtin"
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))


def _builtin_text(name: str) -> str:
    return (resources.files(__package__) / "builtin" / f"{name}.toml").read_text()


def load_raw(name_or_path: str | None, overrides: list[str] | None = None) -> dict:
    """TOML dict of a built-in scenario name or a path to a TOML file (None: no file, every field
    at its default), with `--set dotted.key=value` overrides applied in order; not validated yet.

    The one place a scenario is read and overridden: load_scenario validates the result, the
    sweep and live commands keep the dict (grid points, --duration) and validate it themselves.
    """
    data = _read_raw(name_or_path) if name_or_path is not None else {}
    for item in overrides or []:
        key, val = parse_set(item)
        apply_override(data, key, val)
    return data


def _read_raw(name_or_path: str) -> dict:
    path = Path(name_or_path)
    if name_or_path in builtin_names():
        text, where = _builtin_text(name_or_path), f"built-in scenario {name_or_path!r}"
    elif path.suffix == ".toml" or path.exists():
        text = _read_text(path, name_or_path)
        where = f"scenario file {name_or_path!r}"
    else:
        allowed = ", ".join(builtin_names())
        raise ScenarioError(f"scenario {name_or_path!r} is neither a built-in ({allowed}) nor a TOML file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{where}: invalid TOML ({_one_line(str(exc))})") from None
    except RecursionError:  # e.g. thousands of nested arrays
        raise ScenarioError(f"{where}: invalid TOML (nested too deeply)") from None
    if path.exists() and name_or_path not in builtin_names():
        _resolve_paths(data, path.parent)
    return data


MAX_SCENARIO_BYTES = 16 * 2**20  # a scenario file is a few kB; a bigger one is not a scenario


def _read_text(path: Path, shown: str) -> str:
    """A scenario file's text: UTF-8 (a BOM is allowed), at most MAX_SCENARIO_BYTES; every way of
    failing is a one-line ScenarioError (unreadable, a folder, binary, UTF-16, another encoding)."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_SCENARIO_BYTES + 1)
    except (OSError, ValueError) as exc:  # ValueError: a NUL byte in the path
        raise ScenarioError(f"scenario file {shown!r}: cannot read ({_reason(exc)})") from None
    if len(raw) > MAX_SCENARIO_BYTES:
        raise ScenarioError(f"scenario file {shown!r}: larger than {MAX_SCENARIO_BYTES // 2**20} MiB; not a scenario")
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")) or b"\x00" in raw:
        raise ScenarioError(f"scenario file {shown!r}: binary or UTF-16 data; a scenario is UTF-8 TOML text")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"scenario file {shown!r}: not UTF-8 text (byte {exc.start}); a scenario is UTF-8 TOML") from None


def _reason(exc: BaseException) -> str:
    return getattr(exc, "strerror", None) or _one_line(str(exc)) or type(exc).__name__


def _resolve_paths(data: Any, base: Path) -> None:
    """Relative `path` fields (and MJCF files, environment.mujoco.model = "*.xml") in a scenario
    file are relative to that file."""
    if isinstance(data, dict):
        for k, v in data.items():
            is_file = k == "path" or (k == "model" and isinstance(v, str) and v.endswith(".xml"))
            if is_file and isinstance(v, str) and v.strip() and not Path(v).is_absolute():
                data[k] = str(base / v)
            else:
                _resolve_paths(v, base)
    elif isinstance(data, list):
        for v in data:
            _resolve_paths(v, base)


def validate(data: dict) -> Scenario:
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(format_error(exc, Scenario)) from None


def load_scenario(name_or_path: str, overrides: list[str] | None = None) -> Scenario:
    """Load and validate a scenario, applying `--set dotted.key=value` overrides in order."""
    return validate(load_raw(name_or_path, overrides))


def scenario(name_or_path: str | Path, /, *overrides: str, **fields: Any) -> Scenario:
    """A validated scenario: a built-in name (`builtin_names()`) or a path to a TOML file.

    `overrides` are `--set` strings ("channel.forward.delay.value_s=0.2", TOML values); keyword
    arguments are Python values with "__" for "." (`channel__forward__delay__value_s=0.2`), applied
    after them by `Scenario.with_`. Bad input raises ScenarioError (a ValueError) naming the field.
    """
    return load_scenario(str(name_or_path), list(overrides)).with_(**fields)


def to_toml(sc: Scenario) -> str:
    """The fully resolved scenario as TOML (None dropped; inf kept as TOML inf)."""
    return tomli_w.dumps(_drop_none(sc.model_dump(mode="python")))


def _drop_none(x):
    if isinstance(x, dict):
        return {k: _drop_none(v) for k, v in x.items() if v is not None}
    if isinstance(x, list):
        return [_drop_none(v) for v in x]
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, float) and math.isnan(x):
        return "nan"
    return x


def from_toml(text: str) -> Scenario:
    return validate(tomllib.loads(text))
