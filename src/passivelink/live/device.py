"""Devices for a live node: the plant contract (plants/base.py) and how a node gets its device.

A device is a `Plant` (alias `Device` here, the name driver authors know): the same contract the
simulated plants fulfil, so a node drives the built-in simulated device, a physics engine or a
hardware driver through the same calls (plants/base.py lists them and their order).

Which device a node drives: `--device` if given other than "sim", else the scenario's
`devices.<side>` section (scenario/config.DeviceDriver: a registered driver's name, its options
and the axis calibration). A registered driver (devices/, `passivelink device list`, entry points
`passivelink.devices`) is the way to ship one; `--device package.module:factory` still loads a
factory called as factory(side=..., scenario=..., params=..., force_limit_N=..., **device_args).
"sim" is the simulated device of the side: on the slave, the scenario's environment (the analytic
walls, or the MuJoCo model of environment.kind = "mujoco"). See docs/live.md and docs/devices.md.
"""

from __future__ import annotations

import importlib

import numpy as np

from ..core import layout as L
from ..devices import driver_names, load_driver, make_driver
from ..plants.base import ForceDevice, Plant, PlantConfigError
from ..plants.builtin import SimMasterPlant, SimSlavePlant
from ..plants.scenario_plants import slave_plant
from .operator_feed import FeedMasterPlant, OperatorFeed

Device = Plant  # the driver authors' name for the plant contract
SimMasterDevice = SimMasterPlant
SimSlaveDevice = SimSlavePlant


class DeviceSpecError(ValueError):
    """A --device spec cannot be loaded; the message says why."""


def make_device(spec: str, side: str, scenario, inputs, force_limit_N, device_args: dict) -> Plant:
    """Device from a spec: "sim" (the scenario's devices.<side> section, by default the simulated
    device of `side`), a registered driver's name, or "package.module:factory". force_limit_N: one
    number, or one per axis of an n-DOF scenario (a driver or factory gets it as given)."""
    section = scenario.devices.master if side == "master" else scenario.devices.slave
    if spec == "sim" and section.driver != "sim":
        if device_args:
            raise DeviceSpecError(f"--device-arg: devices.{side} names driver {section.driver!r}; its options "
                                  f"are devices.{side}.options (--set devices.{side}.options.NAME=VALUE)")
        spec, device_args = section.driver, dict(section.options)
    if spec == "sim":
        if device_args:
            raise DeviceSpecError(f"--device-arg is for plug-in devices; the simulated device takes none (got {sorted(device_args)})")
        p = inputs.params.copy()  # the force limit is the actuator's (DEVICE force_limit), as in the loop
        nd = int(p[L.P_NDOF])
        limits = tuple(force_limit_N) if isinstance(force_limit_N, (tuple, list, np.ndarray)) else (force_limit_N,) * nd
        for i, f in zip(range(nd), limits):  # one per axis (plants/base.py, "Axes")
            fmax = (L.P_MASTER if side == "master" else L.P_SLAVE) + i * L.DEVICE_STRIDE + L.D_FMAX
            p[fmax] = min(p[fmax], f)
        if side == "master":  # the operator's inputs a block at a time: memory independent of the duration
            return FeedMasterPlant(p, OperatorFeed(scenario))
        try:
            return slave_plant(scenario, p)
        except PlantConfigError as exc:
            raise DeviceSpecError(str(exc)) from None
    if ":" not in spec:
        if spec not in driver_names():
            raise DeviceSpecError(f"--device {spec!r}: no such driver (registered: {', '.join(driver_names())}; "
                                  f"or 'sim', or package.module:factory)")
        nd = scenario.simulation.dof
        try:
            axes = getattr(load_driver(spec, f"devices.{side}.driver"), "ndof", 1)
            if axes != nd:  # refused before the device is opened
                raise DeviceSpecError(f"devices.{side} driver {spec!r} drives {axes} axis(es); the scenario has "
                                      f"simulation.dof = {nd}")
            return make_driver(spec, device_args, section.calibration, force_limit_N, where=f"devices.{side}",
                               period_s=scenario.simulation.dt_s)
        except PlantConfigError as exc:
            raise DeviceSpecError(str(exc)) from None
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
