"""The controller registry: every module in this package that defines CONTROLLER is a controller.

Adding a controller is adding one module (see docs/writing-a-controller.md); the CLI's lists, the
claims, the tests and the docs take the controllers from here.
"""

from __future__ import annotations

import importlib
import pkgutil

import numpy as np

from .base import PASSIVITY_CHECKS, Controller


class UnknownController(ValueError):
    """A controller name that is not registered; the message lists the registered ones."""


def _discover() -> dict[str, Controller]:
    found = []
    for info in pkgutil.iter_modules(__path__):
        if info.name.startswith("_") or info.name == "base":
            continue
        mod = importlib.import_module(f"{__name__}.{info.name}")
        ctrl = getattr(mod, "CONTROLLER", None)
        if isinstance(ctrl, Controller):
            found.append(ctrl)
    found.sort(key=lambda c: (c.rank, c.name))
    names = [c.name for c in found]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise RuntimeError(f"controllers registered twice: {', '.join(sorted(dup))}")
    return {c.name: c for c in found}


CONTROLLERS: dict[str, Controller] = _discover()


def get_controller(name: str) -> Controller:
    """The registered controller called `name`; UnknownController (listing the allowed) otherwise."""
    try:
        return CONTROLLERS[name]
    except KeyError:
        allowed = ", ".join(CONTROLLERS)
        raise UnknownController(f"controller {name!r} is unknown; allowed: {allowed}") from None


def controller_names(teleoperation_only: bool = False) -> list[str]:
    """Registered controller names in rank order; teleoperation_only leaves out local configurations."""
    return [n for n, c in CONTROLLERS.items() if not (teleoperation_only and c.local)]


def pack_controller_params(ctrl: Controller, sc) -> np.ndarray:
    """The controller's parameter vector `pc` from scenario `sc` (each field's declared source)."""
    pc = np.zeros(ctrl.params.width)
    derived = ctrl.derive(sc) if ctrl.derive is not None else {}
    for f in ctrl.params.fields:
        if f.source == "derived":
            obj = derived[f.name]
        else:
            obj = sc
            for part in f.source.split("."):
                obj = getattr(obj, part)
        pc[ctrl.params.slice(f.name)] = obj
    return pc


__all__ = ["CONTROLLERS", "Controller", "PASSIVITY_CHECKS", "UnknownController", "controller_names",
           "get_controller", "pack_controller_params"]
