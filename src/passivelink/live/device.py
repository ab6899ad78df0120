"""Devices for a live node: the plant contract (plants/base.py) and how a node gets its device.

A device is a `Plant` (alias `Device` here, the name driver authors know): the same contract the
simulated plants fulfil, so a node drives the built-in simulated device, a physics engine or a
hardware driver through the same calls (plants/base.py lists them and their order).

Writing a driver: subclass `Device` (or `ForceDevice` for a force-only amplifier), and pass
`--device package.module:factory` to `passivelink node`; the factory is called as
factory(side=..., scenario=..., params=..., force_limit_N=..., **device_args) and returns the
device. `params` is the run's parameter vector; `plants.base` documents what a driver declares.
See docs/live.md.
"""

from __future__ import annotations

import importlib

from ..core import layout as L
from ..plants.base import ForceDevice, Plant
from ..plants.builtin import SimMasterPlant, SimSlavePlant

Device = Plant  # the driver authors' name for the plant contract
SimMasterDevice = SimMasterPlant
SimSlaveDevice = SimSlavePlant


class DeviceSpecError(ValueError):
    """A --device spec cannot be loaded; the message says why."""


def make_device(spec: str, side: str, scenario, inputs, force_limit_N: float, device_args: dict) -> Plant:
    """Device from a spec: "sim" (the simulated device of `side`) or "package.module:factory"."""
    if spec == "sim":
        if device_args:
            raise DeviceSpecError(f"--device-arg is for plug-in devices; the simulated device takes none (got {sorted(device_args)})")
        p = inputs.params.copy()  # the force limit is the actuator's (DEVICE force_limit), as in the loop
        fmax = (L.P_MASTER if side == "master" else L.P_SLAVE) + L.D_FMAX
        p[fmax] = min(p[fmax], force_limit_N)
        if side == "master":
            return SimMasterPlant(p, inputs.x_ref, inputs.v_ref, inputs.f_script)
        return SimSlavePlant(p)
    mod_name, _, attr = spec.partition(":")
    if not mod_name or not attr:
        raise DeviceSpecError(f"--device {spec!r}: expected 'sim' or 'package.module:factory'")
    try:
        factory = getattr(importlib.import_module(mod_name), attr)
    except (ImportError, AttributeError) as exc:
        raise DeviceSpecError(f"--device {spec!r}: cannot load ({exc})") from None
    dev = factory(side=side, scenario=scenario, params=inputs.params, force_limit_N=force_limit_N, **device_args)
    if not isinstance(dev, Plant):
        raise DeviceSpecError(f"--device {spec!r}: factory returned {type(dev).__name__}, not a passivelink Device")
    if tuple(dev.log_columns[:2]) != ("x", "v"):
        raise DeviceSpecError(f"--device {spec!r}: log_columns must start with 'x', 'v'")
    return dev


__all__ = ["Device", "DeviceSpecError", "ForceDevice", "Plant", "SimMasterDevice", "SimSlaveDevice", "make_device"]
