"""Declared layouts: named, shaped, unit-carrying slots over flat float64 storage.

Storage stays flat (it is what makes the compiled engines fast, as MuJoCo's `qpos`/`qvel` are
flat), but no offset is written by hand: a `Block` is a list of `Field`s (name, unit, one-line doc,
shape), and its offsets, width and column names follow from that list. Compiled code reads the
offsets as module-level integer constants (Numba folds them to plain addresses); Python code can
use named views (`Block.view(array)["e_bact"]`). See docs/design.md, "Layouts".
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Field:
    """One named slot (or a shaped group of slots) of a block.

    name: identifier (also the trace column name where the block is logged);
    unit: SI unit ("-" for dimensionless, "" for flags and counters);
    doc: one line; shape: () for a scalar, (n,) for a vector (columns name.0 ... name.{n-1});
    owner: which side writes it, where that matters (trace columns: "master", "slave" or "");
    source: for parameters, the scenario field the value comes from ("gains.k_pr_Ns_per_m").
    """

    name: str
    unit: str
    doc: str
    shape: tuple[int, ...] = ()
    owner: str = ""
    source: str = ""

    @property
    def size(self) -> int:
        return math.prod(self.shape)

    def flat_names(self) -> tuple[str, ...]:
        if not self.shape:
            return (self.name,)
        return tuple(f"{self.name}.{i}" for i in range(self.size))


class Block:
    """An ordered set of fields laid out contiguously; offsets are relative to the block start."""

    def __init__(self, name: str, *fields: Field):
        self.name = name
        self.fields = tuple(fields)
        seen = set()
        self._offset: dict[str, int] = {}
        o = 0
        for f in self.fields:
            if f.name in seen:
                raise ValueError(f"block {name!r}: field {f.name!r} declared twice")
            seen.add(f.name)
            self._offset[f.name] = o
            o += f.size
        self.width = o

    def __repr__(self) -> str:
        return f"Block({self.name!r}, {', '.join(self.names)})"

    def __contains__(self, name: str) -> bool:
        return name in self._offset

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields)

    def field(self, name: str) -> Field:
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"block {self.name!r} has no field {name!r}; it has: {', '.join(self.names)}")

    def offset(self, name: str) -> int:
        try:
            return self._offset[name]
        except KeyError:
            raise KeyError(f"block {self.name!r} has no field {name!r}; it has: {', '.join(self.names)}") from None

    def offsets(self, *names: str) -> tuple[int, ...]:
        return tuple(self.offset(n) for n in names)

    def slice(self, name: str) -> slice:
        o = self.offset(name)
        return slice(o, o + self.field(name).size)

    def flat_names(self) -> tuple[str, ...]:
        """One name per slot, in storage order (vector fields expand to name.0, name.1, ...)."""
        return tuple(n for f in self.fields for n in f.flat_names())

    def view(self, array) -> "NamedView":
        return NamedView(self, array)


class NamedView:
    """Named access to a flat array laid out by a block: view["e_bact"], view["x"] (a vector)."""

    def __init__(self, block: Block, array):
        if array.shape[-1] != block.width:
            raise ValueError(f"block {block.name!r} is {block.width} wide, the array {array.shape[-1]}")
        self.block = block
        self.array = array

    def __getitem__(self, name: str):
        f = self.block.field(name)
        s = self.block.slice(name)
        v = self.array[..., s]
        return v[..., 0] if not f.shape else v

    def __setitem__(self, name: str, value) -> None:
        f = self.block.field(name)
        s = self.block.slice(name)
        if f.shape:
            self.array[..., s] = value
        else:
            self.array[..., s.start] = value

    def as_dict(self) -> dict:
        return {n: self[n] for n in self.block.names}


class Layout:
    """Blocks placed one after another in one flat vector: absolute offsets by (block, field)."""

    def __init__(self, *parts: tuple[str, Block]):
        self.parts = tuple(parts)
        self._start: dict[str, int] = {}
        o = 0
        for key, block in self.parts:
            if key in self._start:
                raise ValueError(f"layout: part {key!r} placed twice")
            self._start[key] = o
            o += block.width
        self.width = o

    def start(self, part: str) -> int:
        return self._start[part]

    def block(self, part: str) -> Block:
        return dict(self.parts)[part]

    def at(self, part: str, field: str) -> int:
        return self._start[part] + self.block(part).offset(field)
