"""Changing a scenario's data: `--set dotted.key=value` overrides and one-line validation errors.

Pure functions of the TOML dict and of the pydantic error; nothing here imports the scenario models,
so `config.Scenario.with_` (Python) and the loader (`--set`, files) share them.
"""

from __future__ import annotations

import tomllib
import typing
from typing import Any

from pydantic import BaseModel, ValidationError


class ScenarioError(ValueError):
    """Bad scenario input; the message is one line naming the field and what is allowed."""


def _one_line(text: str, limit: int = 200) -> str:
    """`text` on one line (line breaks as spaces), cut to `limit` characters."""
    text = " ".join(text.split())
    return text if len(text) <= limit else text[:limit - 1] + "…"


def parse_value(text: str) -> Any:
    """A --set value: TOML syntax (numbers, booleans, strings, arrays, inline tables), else a string."""
    if any(c in text for c in "\r\n\x00"):
        # TOML would read "1\nx = 2" as a document and silently drop the second line
        raise ScenarioError(f"value {_one_line(repr(text), 80)}: a line break or NUL byte is not allowed in a value")
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
    except RecursionError:
        raise ScenarioError(f"value {_one_line(repr(text), 80)}: nested too deeply") from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise ScenarioError(f"value {_one_line(repr(text), 80)}: {_one_line(str(exc), 100)}") from None


def apply_override(data: dict, dotted: str, value: Any) -> None:
    """Set data[a][b][c] = value for dotted 'a.b.c' (integers index lists)."""
    keys = dotted.split(".")
    if any(not k for k in keys):
        raise ScenarioError(f"--set {dotted}: empty part in the key (expected dotted.key=value)")
    node: Any = data
    for i, key in enumerate(keys[:-1]):
        nxt = keys[i + 1]
        if isinstance(node, list):
            node = _list_item(node, key, dotted)
        elif isinstance(node, dict):
            if key not in node:
                node[key] = [] if nxt.isdigit() else {}
            node = node[key]
        else:
            raise ScenarioError(f"--set {dotted}: {'.'.join(keys[:i])!r} is a value ({_one_line(repr(node), 40)}), "
                                f"not a table")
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
        raise ScenarioError(f"--set {dotted}: {'.'.join(keys[:-1])!r} is a value ({_one_line(repr(node), 40)}), "
                            f"not a table")


def _index(key, dotted):
    if not (key.isascii() and key.isdigit()) or len(key) > 9:
        raise ScenarioError(f"--set {dotted}: {key!r} must be a list index (0, 1, ...)")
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
        raise ScenarioError(f"--set {_one_line(repr(item), 80)}: expected dotted.key=value")
    key, _, val = item.partition("=")
    key = key.strip()
    if not key:
        raise ScenarioError(f"--set {_one_line(repr(item), 80)}: empty key")
    if any(ord(c) < 32 or ord(c) == 127 for c in key):
        raise ScenarioError(f"--set {_one_line(repr(key), 80)}: a key is dotted names, without control characters")
    try:
        return key, parse_value(val.strip())
    except ScenarioError as exc:
        raise ScenarioError(f"--set {key}: {exc}") from None


def _model_at(loc, root):
    """The pydantic model class that owns the last key of an error location (None if unknown)."""
    model = root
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


def _allowed_keys(loc, root) -> str:
    model = _model_at(loc, root)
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


def _range_at(loc, root):
    """The config.Range of the field at an error location (None if it has none)."""
    if not loc or not isinstance(loc[-1], str):
        return None
    try:
        field = getattr(_model_at(loc, root), "model_fields", {}).get(loc[-1])
    except Exception:  # an odd location (a union member's name, a list index): no range to state
        return None
    # the field's config.Range sits in its metadata (config.bounded); found by its text(), not its
    # class, so this module need not import config (which imports it)
    return next((m for m in getattr(field, "metadata", ()) if callable(getattr(m, "text", None))), None)


def format_error(exc: ValidationError, root: type[BaseModel]) -> str:
    """One line for a validation error of the model `root`: the field, what is wrong (with the
    field's allowed range), what was given."""
    err = exc.errors()[0]
    loc = ".".join(str(x) for x in err["loc"] if not (isinstance(x, str) and x in _UNION_TAGS))
    msg = err["msg"].removeprefix("Value error, ")
    if err["type"] == "extra_forbidden":
        msg = "unknown key" + _allowed_keys(err["loc"], root)
    else:
        rng = _range_at(err["loc"], root)
        if rng is not None and err["type"] != "value_error":
            msg += f"; allowed: {rng.text()}"
    inp = err.get("input")
    got = "" if isinstance(inp, (dict, list)) or err["type"] == "extra_forbidden" else f" (got {_one_line(repr(inp), 80)})"
    more = f" [+{len(exc.errors()) - 1} more]" if len(exc.errors()) > 1 else ""
    if not loc:  # a check of the whole scenario (sizes derived from several fields): the message names them
        return f"scenario: {msg}{more}"
    return f"scenario field {loc!r}: {msg}{got}{more}"


_UNION_TAGS = {"constant", "sinusoidal", "uniform", "normal", "exponential", "trace", "none", "bernoulli",
               "gilbert-elliott", "sinusoid", "moves", "csv", "sinusoids", "waypoints", "csv-path"}
