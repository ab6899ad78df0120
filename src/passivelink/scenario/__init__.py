"""Scenarios: the pydantic models (config.py), TOML files and `--set` overrides (loader.py,
overrides.py), the built-in scenarios (builtin/).

The package is also callable, `passivelink.scenario("wall-contact")`, the notebook API's way to
load one (loader.scenario): `pl.scenario` names this package once any of it is imported, so the
call is the package's. Its module class is a documented Python feature (a ModuleType subclass).
"""

from __future__ import annotations

import sys
import types
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the return type only; config (pydantic) loads when a scenario is made
    from .config import Scenario


class _CallablePackage(types.ModuleType):
    def __call__(self, name_or_path: str | Path, /, *overrides: str, **fields: Any) -> Scenario:
        """A validated scenario: a built-in name or a TOML path, `--set` strings, then keyword
        overrides with "__" for "." (loader.scenario)."""
        from .loader import scenario  # lazy: pydantic, when a scenario is made

        return scenario(name_or_path, *overrides, **fields)


sys.modules[__name__].__class__ = _CallablePackage
