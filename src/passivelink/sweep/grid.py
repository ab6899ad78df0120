"""Grid specs of `passivelink sweep --grid` and the scenarios of every grid point.

A spec is `KEY=start:stop:step` (a numeric range, stop included when it falls on the grid) or
`KEY=v1,v2,...` (values in --set syntax: TOML numbers, booleans, strings, arrays such as an n-DOF
wall normal `[0.866,0.5,0]`: commas inside brackets do not separate values). KEY is a dotted scenario
key exactly as for `--set`; `KEY1+KEY2=...` sets several keys to the same value at once (e.g. the
forward and backward delay of a symmetric channel). Every grid point's scenario is validated before
anything runs, and a bad spec is a one-line GridError naming the spec and what is allowed.
"""

from __future__ import annotations

import copy
import itertools
import math
from dataclasses import dataclass
from typing import Any

from ..scenario.config import Scenario
from ..scenario.loader import ScenarioError, apply_override, parse_value, validate

MAX_POINTS = 1_000_000  # a guard against a typo such as 0:1:1e-9
SPEC_HELP = "expected KEY=start:stop:step or KEY=v1,v2,... (KEY a dotted scenario key; KEY1+KEY2 sets both)"


class GridError(ScenarioError):
    """Bad --grid input (a ScenarioError, so the CLI prints it as one line and exits with 2)."""


@dataclass(frozen=True)
class GridAxis:
    spec: str  # as given
    keys: tuple[str, ...]  # dotted scenario keys set together
    values: tuple[Any, ...]

    @property
    def name(self) -> str:
        """Column name of the axis in the results table: the key(s) as given."""
        return "+".join(self.keys)


def _number(text: str, spec: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise GridError(f"--grid {spec!r}: {what} {text.strip()!r} is not a number ({SPEC_HELP})") from None
    if not math.isfinite(v):
        raise GridError(f"--grid {spec!r}: {what} must be finite")
    return v


def _range(text: str, spec: str) -> tuple[float, ...]:
    parts = text.split(":")
    if len(parts) != 3:
        raise GridError(f"--grid {spec!r}: a range is start:stop:step (three numbers)")
    start, stop, step = (_number(p, spec, w) for p, w in zip(parts, ("start", "stop", "step")))
    if step == 0.0:
        raise GridError(f"--grid {spec!r}: step must be non-zero")
    span = (stop - start) / step
    if not math.isfinite(span) or span > MAX_POINTS:  # (1e308 - -1e308) / 1e-300 overflows to inf
        raise GridError(f"--grid {spec!r}: more than {MAX_POINTS} values; at most {MAX_POINTS} allowed")
    if span < -1e-9:
        raise GridError(f"--grid {spec!r}: step {step:g} does not lead from start {start:g} to stop {stop:g}")
    count = int(math.floor(span + 1e-9)) + 1
    if count > MAX_POINTS:
        raise GridError(f"--grid {spec!r}: {count} values; at most {MAX_POINTS} allowed")
    # start + i*step, rounded to 12 significant digits so 0.1*3 is written 0.3, as the user meant
    return tuple(float(f"{start + i * step:.12g}") for i in range(count))


def _split_values(text: str) -> list[str]:
    """The items of a value list: split at the commas outside brackets, braces and quotes, so a
    vector value (an n-DOF wall normal, `[0.866,0.5,0]`) or an inline table is one item."""
    items, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            items.append(text[start:i])
            start = i + 1
    items.append(text[start:])
    return items


def parse_grid(spec: str) -> GridAxis:
    """Parse one --grid spec. Raises GridError."""
    if "=" not in spec:
        raise GridError(f"--grid {spec!r}: no '='; {SPEC_HELP}")
    key_text, _, val_text = spec.partition("=")
    keys = tuple(k.strip() for k in key_text.split("+"))
    if not all(keys):
        raise GridError(f"--grid {spec!r}: empty key; {SPEC_HELP}")
    for k in keys:
        if any(not part for part in k.split(".")):
            raise GridError(f"--grid {spec!r}: key {k!r} has an empty part; {SPEC_HELP}")
    if len(set(keys)) != len(keys):
        raise GridError(f"--grid {spec!r}: a key is repeated")
    val_text = val_text.strip()
    if not val_text:
        raise GridError(f"--grid {spec!r}: no values; {SPEC_HELP}")
    if ":" in val_text and "," not in val_text and not val_text.startswith(("'", '"', "[", "{")):
        values: tuple[Any, ...] = _range(val_text, spec)
    else:
        items = [v.strip() for v in _split_values(val_text)]
        if any(not v for v in items):
            raise GridError(f"--grid {spec!r}: empty value in the list; {SPEC_HELP}")
        values = tuple(parse_value(v) for v in items)
    if len(set(map(repr, values))) != len(values):
        raise GridError(f"--grid {spec!r}: a value is repeated")
    return GridAxis(spec=spec, keys=keys, values=values)


def parse_grids(specs: list[str] | None) -> list[GridAxis]:
    axes = [parse_grid(s) for s in specs or []]
    seen: dict[str, str] = {}
    for ax in axes:
        for k in ax.keys:
            if k in seen:
                raise GridError(f"--grid {ax.spec!r}: key {k!r} is already swept by --grid {seen[k]!r}")
            seen[k] = ax.spec
    return axes


def grid_points(axes: list[GridAxis]) -> list[tuple[Any, ...]]:
    """All combinations of axis values (the last axis varies fastest)."""
    count = math.prod(len(a.values) for a in axes)
    if count > MAX_POINTS:
        raise GridError(f"--grid: {count} grid points; at most {MAX_POINTS} allowed")
    return list(itertools.product(*(a.values for a in axes)))


def point_scenario(raw: dict, axes: list[GridAxis], values: tuple[Any, ...]) -> Scenario:
    """Validated scenario of one grid point. Errors name the --grid spec and the value."""
    data = copy.deepcopy(raw)
    for ax, v in zip(axes, values):
        for k in ax.keys:
            try:
                apply_override(data, k, v)
            except ScenarioError as exc:
                raise GridError(f"--grid {ax.spec!r}: {str(exc).removeprefix(f'--set {k}: ')}") from None
    try:
        return validate(data)
    except ScenarioError as exc:
        where = ", ".join(f"{ax.name}={v!r}" for ax, v in zip(axes, values))
        raise GridError(f"--grid at {where}: {exc}") from None


def expand(raw: dict, axes: list[GridAxis]) -> list[tuple[tuple[Any, ...], Scenario]]:
    """(values, scenario) of every grid point, all validated before any run."""
    return [(vals, point_scenario(raw, axes, vals)) for vals in grid_points(axes)]
