"""Scenario discovery, loading, overrides and clean one-line errors."""

from __future__ import annotations

import math
import tomllib
import typing
from importlib import resources
from pathlib import Path
from typing import Any

import tomli_w
from pydantic import BaseModel, ValidationError

from .config import Scenario


class ScenarioError(ValueError):
    """Bad scenario input; the message is one line naming the field and what is allowed."""


def builtin_names() -> list[str]:
    files = resources.files("passivelink.scenario") / "builtin"
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))


def _builtin_text(name: str) -> str:
    return (resources.files("passivelink.scenario") / "builtin" / f"{name}.toml").read_text()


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
        try:
            text = path.read_text()
        except OSError as exc:
            raise ScenarioError(f"scenario file {name_or_path!r}: cannot read ({exc.strerror})") from None
        where = f"scenario file {name_or_path!r}"
    else:
        allowed = ", ".join(builtin_names())
        raise ScenarioError(f"scenario {name_or_path!r} is neither a built-in ({allowed}) nor a TOML file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{where}: invalid TOML ({exc})") from None
    if path.exists() and name_or_path not in builtin_names():
        _resolve_paths(data, path.parent)
    return data


def _resolve_paths(data: Any, base: Path) -> None:
    """Relative `path` fields (and MJCF files, environment.mujoco.model = "*.xml") in a scenario
    file are relative to that file."""
    if isinstance(data, dict):
        for k, v in data.items():
            is_file = k == "path" or (k == "model" and isinstance(v, str) and v.endswith(".xml"))
            if is_file and isinstance(v, str) and not Path(v).is_absolute():
                data[k] = str(base / v)
            else:
                _resolve_paths(v, base)
    elif isinstance(data, list):
        for v in data:
            _resolve_paths(v, base)


def parse_value(text: str) -> Any:
    """A --set value: TOML syntax (numbers, booleans, strings, arrays, inline tables), else a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_override(data: dict, dotted: str, value: Any) -> None:
    """Set data[a][b][c] = value for dotted 'a.b.c' (integers index lists)."""
    keys = dotted.split(".")
    node: Any = data
    for i, key in enumerate(keys[:-1]):
        nxt = keys[i + 1]
        if isinstance(node, list):
            node = _list_item(node, key, dotted)
            continue
        if key not in node:
            node[key] = [] if nxt.isdigit() else {}
        node = node[key]
    last = keys[-1]
    if isinstance(node, list):
        idx = _index(last, dotted)
        if idx == len(node):
            node.append(value)
        elif idx < len(node):
            node[idx] = value
        else:
            raise ScenarioError(f"--set {dotted}: list index {idx} out of range (have {len(node)})")
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise ScenarioError(f"--set {dotted}: {'.'.join(keys[:-1])!r} is not a table")


def _index(key, dotted):
    if not key.isdigit():
        raise ScenarioError(f"--set {dotted}: {key!r} must be a list index")
    return int(key)


def _list_item(node, key, dotted):
    """The list item at `key`; one past the end appends a new (default) item, further is an error."""
    idx = _index(key, dotted)
    if idx == len(node):
        node.append({})
    elif idx > len(node):
        raise ScenarioError(f"--set {dotted}: list index {idx} out of range (have {len(node)}; "
                            f"{len(node)} appends a new item)")
    return node[idx]


def parse_set(item: str) -> tuple[str, Any]:
    if "=" not in item:
        raise ScenarioError(f"--set {item!r}: expected dotted.key=value")
    key, _, val = item.partition("=")
    key = key.strip()
    if not key:
        raise ScenarioError(f"--set {item!r}: empty key")
    return key, parse_value(val.strip())


def _model_at(loc):
    """The pydantic model class that owns the last key of an error location (None if unknown)."""
    model = Scenario
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        if isinstance(part, str) and part in _UNION_TAGS:
            continue
        field = model.model_fields.get(part) if isinstance(model, type) else None
        if field is None:
            return None
        tp = field.annotation
        nxt = _unwrap(tp)
        if nxt is None:
            return None
        model = nxt
    return model


def _unwrap(tp):
    """A field's model type through list[...], Optional, Annotated; a union returns None here."""
    for _ in range(5):
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            return tp
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if not args:
            return None
        if typing.get_origin(tp) is typing.Annotated:
            tp = args[0]
        elif len(args) == 1:
            tp = args[0]
        else:
            return _UnionModels(args)
    return None


class _UnionModels:
    """A discriminated union at some location: the tag in the error location picks the member."""

    def __init__(self, members):
        self.members = members

    @property
    def model_fields(self):
        fields = {}
        for m in self.members:
            fields.update(getattr(m, "model_fields", {}))
        return fields


def _allowed_keys(loc) -> str:
    model = _model_at(loc)
    if isinstance(model, _UnionModels):
        tag = next((x for x in reversed(loc) if isinstance(x, str) and x in _UNION_TAGS), None)
        for m in model.members:
            kind = m.model_fields.get("kind")
            if kind is not None and kind.default == tag:
                model = m
                break
    if model is None or isinstance(model, _UnionModels):
        return ""
    return "; allowed: " + ", ".join(model.model_fields)


def _format_error(exc: ValidationError) -> str:
    err = exc.errors()[0]
    loc = ".".join(str(x) for x in err["loc"] if not (isinstance(x, str) and x in _UNION_TAGS))
    msg = err["msg"]
    if err["type"] == "extra_forbidden":
        msg = "unknown key" + _allowed_keys(err["loc"])
    inp = err.get("input")
    got = "" if isinstance(inp, (dict, list)) or err["type"] == "extra_forbidden" else f" (got {inp!r})"
    more = f" [+{len(exc.errors()) - 1} more]" if len(exc.errors()) > 1 else ""
    return f"scenario field {loc!r}: {msg}{got}{more}"


_UNION_TAGS = {"constant", "sinusoidal", "uniform", "normal", "exponential", "trace", "none", "bernoulli",
               "gilbert-elliott", "sinusoid", "moves", "csv"}


def validate(data: dict) -> Scenario:
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(_format_error(exc)) from None


def load_scenario(name_or_path: str, overrides: list[str] | None = None) -> Scenario:
    """Load and validate a scenario, applying `--set dotted.key=value` overrides in order."""
    return validate(load_raw(name_or_path, overrides))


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
