"""Hardware device drivers: the registry (Python entry points, group `passivelink.devices`).

A driver is found by name: the drivers shipped here (BUILTIN), then every entry point of the group
`passivelink.devices` of the installed distributions, so a lab ships its own driver in a package of
its own:

    [project.entry-points."passivelink.devices"]
    my-arm = "mylab.arm:ArmDriver"      # a devices.base.Driver subclass

docs/devices.md describes the contract, the conformance suite and the shipped adapters.
"""

from __future__ import annotations

import importlib
import math
from importlib.metadata import entry_points

from ..plants.base import PlantConfigError
from .base import Driver, validate_options

GROUP = "passivelink.devices"
BUILTIN = {
    "sim-force": "passivelink.devices.sim_force:SimForceDriver",
    "odrive-ascii": "passivelink.devices.odrive_ascii:OdriveAsciiDriver",
    "udp-force": "passivelink.devices.udp_force:UdpForceDriver",
    "ur-rtde": "passivelink.devices.ur_rtde:UrRtdeDriver",
}


def _entry_points() -> dict[str, object]:
    return {ep.name: ep for ep in entry_points(group=GROUP)}


def driver_names() -> list[str]:
    return sorted(set(BUILTIN) | set(_entry_points()))


def load_driver(name: str, where: str = "driver") -> type[Driver]:
    """The driver class registered under `name`; a one-line PlantConfigError if there is none."""
    eps = _entry_points()
    if name in BUILTIN:
        mod, _, attr = BUILTIN[name].partition(":")
        try:
            cls = getattr(importlib.import_module(mod), attr)
        except ImportError as exc:
            raise PlantConfigError(f"{where} {name!r}: needs a package that is not installed ({exc.name}); "
                                   f"see docs/devices.md") from None
    elif name in eps:
        try:
            cls = eps[name].load()
        except Exception as exc:  # a lab's package: whatever its import raises
            raise PlantConfigError(f"{where} {name!r}: its entry point {eps[name].value!r} cannot be loaded ({exc})") from None
    else:
        raise PlantConfigError(f"{where} {name!r}: no such driver (registered: {', '.join(driver_names())})")
    if not (isinstance(cls, type) and issubclass(cls, Driver)):
        raise PlantConfigError(f"{where} {name!r}: {cls!r} is not a passivelink.devices.base.Driver subclass")
    return cls


def check_period(cls: type[Driver], opts, period_s: float | None, where: str) -> None:
    """A one-line PlantConfigError if the control period is shorter than the device can serve."""
    least = cls.min_period_s(opts)
    if period_s is not None and period_s < least * (1 - 1e-9):
        raise PlantConfigError(f"simulation.dt_s {period_s:g}: {where}.driver needs a control period >= {least:g} s "
                               f"(the device's data rate, {1 / least:g} Hz)")


def make_driver(name: str, options: dict, calibration=None, force_limit_N: float = math.inf,
                where: str = "devices.slave", period_s: float | None = None) -> Driver:
    """A driver instance from its registered name, options (validated) and calibration; with
    `period_s` (the node's control period) also checked against the driver's min_period_s."""
    from ..scenario.config import Calibration  # the defaults: identity calibration

    cls = load_driver(name, f"{where}.driver")
    opts = validate_options(cls, dict(options), f"{where}.options")
    check_period(cls, opts, period_s, f"{where} {name!r}")
    try:
        dev = cls(opts, calibration or Calibration(), force_limit_N)
    except PlantConfigError as exc:  # a driver names its options "devices.options.<name>": say whose
        msg = str(exc)
        raise PlantConfigError(msg.replace("devices.options.", f"{where}.options.", 1)) from None
    if tuple(dev.log_columns[:2]) != ("x", "v"):
        raise PlantConfigError(f"{where}.driver {name!r}: log_columns must start with 'x', 'v'")
    return dev


__all__ = ["BUILTIN", "Driver", "GROUP", "check_period", "driver_names", "load_driver", "make_driver"]
