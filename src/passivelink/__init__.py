"""passivelink: delayed bilateral teleoperation with passivity-based control.

Implements Li, Wang, Li, Kawashima, Magid, "Achieving Position Synchronization in Passive Bilateral
Teleoperation" (r-passivity, power observers eq 26-28, slave PC eq 31-32, adaptive master damping
eq 29-30) next to the classical methods (wave variables, TDPA).

The Python API (passivelink/api): `import passivelink as pl`, then `pl.scenario`, `pl.simulate`,
`pl.compare`, `pl.read_trace`, ... (see `__all__`). They are loaded on first use, so
`import passivelink` itself imports nothing (it stays as fast as `passivelink --version`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.2.0"

__all__ = ["Run", "Scenario", "ScenarioError", "Trace", "TraceError", "__version__", "compare", "controllers",
           "plot_trace", "read_trace", "scenario", "scenarios", "simulate"]

if TYPE_CHECKING:  # what the lazy attributes are, for type checkers and IDEs; not imported at run time
    from .api import (Run, Scenario, ScenarioError, Trace, TraceError, compare, controllers, plot_trace,
                      read_trace, scenario, scenarios, simulate)

_LAZY = frozenset(__all__) - {"__version__"}


def __getattr__(name: str) -> Any:
    """The API's names, imported from passivelink.api on first use (pydantic, Numba: ~1 s)."""
    if name in _LAZY:
        from . import api  # lazy: the whole library

        if name == "scenario":
            # `pl.scenario` is the scenario package (importing api imported it, and the import
            # system set it here), which is callable as api.scenario (scenario/__init__.py)
            return globals()["scenario"]
        value = getattr(api, name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'passivelink' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | _LAZY)
