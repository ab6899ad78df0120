"""The Device interface a live node drives, and the simulated devices shipped with passivelink.

A node calls, once per control period k (times t_k = t0 + k dt):
    x, v = dev.read(k)            measured position [m] and velocity [m/s] at t_k
    e0, ec, ek = dev.contact(k)   slave only: the environment's reaction over the period as an
                                  impedance, f_e = e0 + ec v' + ek x' (the force the slave applies
                                  to it); a real slave returns its force-sensor reading, 0, 0
    F    = dev.command(k, f0, c, k_)
                                  render the impedance command F = f0 - c v - k_ x over [t_k, t_k+1);
                                  returns the force actually applied [N] (after saturation)
and, for a period whose deadline the node missed during a stall (see node.py):
    dev.coast(k)                  the period passes with the last command still rendered
`dev.log_values()` returns the row the node logs for the last commanded or coasted period (same
order as `dev.log_columns`; the first two are always "x", "v"), and `dev.state()` the (x, v) that
the node checks against the divergence bounds.

The impedance form (f0, c, k) comes straight from the controller halves (arch/halves.py): the
gains c, k act on the device's own state. A simulated device renders them implicitly (exactly as
the simulator does); a real device either has a servo that renders an impedance natively, or is
driven by force through `ForceDevice`, which evaluates F at the sample instant (explicitly: with a
light device and a large c this is the explicit scheme DESIGN.md warns about -- keep c dt / m small).

Writing a driver: subclass `Device` (or `ForceDevice`), and pass `--device package.module:factory`
to `passivelink node`; the factory is called as factory(side=..., scenario=..., params=...,
force_limit_N=..., **device_args) and returns the device. See docs/live.md.
"""

from __future__ import annotations

import importlib
import math
from abc import ABC, abstractmethod

import numpy as np

from ..arch import layout as L
from ..blocks.operator import hand_step
from ..blocks.environment import environment_force, wall_terms
from ..blocks.sensors import sense


class Device(ABC):
    """One axis of a haptic device, as a node sees it."""

    log_columns: tuple[str, ...] = ("x", "v")

    @abstractmethod
    def read(self, k: int) -> tuple[float, float]:
        """Measured (position [m], velocity [m/s]) at the start of period k."""

    def force_sensor(self, k: int) -> float:
        """Force [N] the device applies to its environment (slave force sensor); 0 if none."""
        return 0.0

    def contact(self, k: int) -> tuple[float, float, float]:
        """(e0, ec, ek): the environment's reaction over period k, f_e = e0 + ec v' + ek x'.

        The slave half uses it to predict the force its command renders (arch/halves.slave_step_env).
        A device that only measures its contact force holds that reading: (force_sensor(k), 0, 0).
        """
        return (self.force_sensor(k), 0.0, 0.0)

    @abstractmethod
    def command(self, k: int, f0: float, c: float, k_: float) -> float:
        """Render F = f0 - c v - k_ x over period k. Returns the force applied [N]."""

    def coast(self, k: int) -> float:
        """Period k passes without a controller step (stall). Returns the force applied [N].

        A real device needs to do nothing: its amplifier keeps the last command.
        """
        return self._last_force

    def log_values(self) -> tuple[float, ...]:
        """Values for `log_columns` of the last period commanded or coasted."""
        return self._last_read + (math.nan,) * (len(self.log_columns) - 2)

    def state(self) -> tuple[float, float] | None:
        """(x, v) checked against the divergence bounds: the truth if known, else the last reading
        (None before the first reading)."""
        return None if self._last_read[0] != self._last_read[0] else self._last_read

    def close(self) -> None:
        """Leave the device safe (zero force)."""

    _last_read: tuple[float, float] = (math.nan, math.nan)
    _last_force: float = math.nan


class ForceDevice(Device):
    """Base for drivers that take a force only: implement `read_raw()` and `write_force(F)`.

    The impedance command is evaluated at the sample instant from the last reading and clamped to
    `force_limit_N`; the force stays applied over the period (zero-order hold by the amplifier).
    """

    def __init__(self, force_limit_N: float = math.inf):
        self.force_limit_N = force_limit_N

    @abstractmethod
    def read_raw(self) -> tuple[float, float]:
        """Measured (position [m], velocity [m/s]) now."""

    @abstractmethod
    def write_force(self, force_N: float) -> None:
        """Apply force_N [N] (along +x) until the next call."""

    def read(self, k):
        self._last_read = tuple(map(float, self.read_raw()))
        return self._last_read

    def command(self, k, f0, c, k_):
        x, v = self._last_read
        f = f0 - c * v - k_ * x
        f = max(-self.force_limit_N, min(self.force_limit_N, f)) if math.isfinite(f) else 0.0
        self.write_force(f)
        self._last_force = f
        return f

    def close(self):
        self.write_force(0.0)


class _SimDevice(Device):
    """Shared part of the simulated devices: true state, encoder model, saturating actuator."""

    def __init__(self, p: np.ndarray, side: str, force_limit_N: float):
        o = L.P_M_MASS if side == "master" else L.P_S_MASS
        self.p = p
        self.dt = p[L.P_DT]
        self.mass = p[o + 0]
        self.visc = p[o + 1]
        self.f_max = min(p[o + 4], force_limit_N)  # the node has already put its limit into p
        self.enc_res = p[o + 5]
        self.vel_alpha = p[o + 6]
        self.se = np.zeros(L.SE_WIDTH)
        self.x = 0.0
        self.v = 0.0
        self._periods_since_read = 1
        self._cmd = (0.0, 0.0, 0.0)
        self._row = ()

    def read(self, k):
        # After a stall the encoder difference spans several periods: divide by the real interval.
        span = self.dt * self._periods_since_read
        self._periods_since_read = 0
        self._last_read = sense(self.se, self.x, self.v, self.enc_res, self.vel_alpha, span)
        return self._last_read

    def coast(self, k):
        self.contact(k)
        return self.command(k, *self._cmd)

    def log_values(self):
        return self._row

    def state(self):
        return self.x, self.v


class SimMasterDevice(_SimDevice):
    """The simulated master device held by the operator model, stepped as engine/loop.py does.

    Operator hand: f_ext = f_script + K_h x_ref + B_h v_ref, with K_h, B_h acting implicitly on
    the device state (step 4 of the loop); the hand force logged is the one over the period.
    """

    log_columns = ("x", "v", "f_h", "x_ref")

    def __init__(self, p, x_ref, v_ref, f_script, force_limit_N=math.inf):
        super().__init__(p, "master", force_limit_N)
        hand = p[L.P_OP_HAND]
        self.k_h = p[L.P_OP_K] * hand
        self.b_h = p[L.P_OP_B] * hand
        self.hand = hand > 0.0
        self.x_ref = np.asarray(x_ref, dtype=float)
        self.v_ref = np.asarray(v_ref, dtype=float)
        self.f_script = np.asarray(f_script, dtype=float)

    def _inputs(self, k):
        j = min(k, self.x_ref.shape[0] - 1)  # past the script's end the operator holds still
        return self.f_script[j], self.x_ref[j], self.v_ref[j]

    def command(self, k, f0, c, k_):
        self._cmd = (f0, c, k_)
        self._periods_since_read += 1
        fs, xr, vr = self._inputs(k)
        x1, v1, fa, f_h = hand_step(self.x, self.v, self.mass, self.visc, self.k_h, self.b_h, fs, xr, vr,
                                    f0, c, k_, self.f_max, self.dt)
        self._row = (self.x, self.v, f_h, xr if self.hand else math.nan)
        self.x, self.v = x1, v1
        return fa


class SimSlaveDevice(_SimDevice):
    """The simulated slave device in contact with the scenario's environment (walls).

    As in the loop: the contact model of the period comes from the true state before the
    controller runs (blocks/environment.wall_terms), and the period is integrated with the walls
    implicit (engine/loop.slave_contact_step); the logged f_e is the force over the period.
    """

    log_columns = ("x", "v", "f_e")

    def __init__(self, p, force_limit_N=math.inf):
        super().__init__(p, "slave", force_limit_N)
        self.f_e = 0.0

    def contact(self, k):
        e0, ec, ek, _ = wall_terms(self.p, self.x, self.v)
        return e0, ec, ek

    def force_sensor(self, k):
        return environment_force(self.p, self.x, self.v)  # what a force sensor would read now

    def command(self, k, f0, c, k_):
        from ..engine.loop import slave_contact_step

        self._cmd = (f0, c, k_)
        self._periods_since_read += 1
        # slave_contact_step saturates at p[P_S_FMAX], where the node has put its force limit.
        x1, v1, fa, f_e = slave_contact_step(self.p, self.x, self.v, f0, c, k_, self.dt)
        self.f_e = f_e
        self._row = (self.x, self.v, f_e)
        self.x, self.v = x1, v1
        return fa


class DeviceSpecError(ValueError):
    """A --device spec cannot be loaded; the message says why."""


def make_device(spec: str, side: str, scenario, inputs, force_limit_N: float, device_args: dict) -> Device:
    """Device from a spec: "sim" (the simulated device of `side`) or "package.module:factory"."""
    if spec == "sim":
        if device_args:
            raise DeviceSpecError(f"--device-arg is for plug-in devices; the simulated device takes none (got {sorted(device_args)})")
        p = inputs.params.copy()  # the force limit is the actuator's (P_*_FMAX), as in the loop
        fmax = L.P_M_FMAX if side == "master" else L.P_S_FMAX
        p[fmax] = min(p[fmax], force_limit_N)
        if side == "master":
            return SimMasterDevice(p, inputs.x_ref, inputs.v_ref, inputs.f_script, force_limit_N)
        return SimSlaveDevice(p, force_limit_N)
    mod_name, _, attr = spec.partition(":")
    if not mod_name or not attr:
        raise DeviceSpecError(f"--device {spec!r}: expected 'sim' or 'package.module:factory'")
    try:
        factory = getattr(importlib.import_module(mod_name), attr)
    except (ImportError, AttributeError) as exc:
        raise DeviceSpecError(f"--device {spec!r}: cannot load ({exc})") from None
    dev = factory(side=side, scenario=scenario, params=inputs.params, force_limit_N=force_limit_N, **device_args)
    if not isinstance(dev, Device):
        raise DeviceSpecError(f"--device {spec!r}: factory returned {type(dev).__name__}, not a passivelink Device")
    if tuple(dev.log_columns[:2]) != ("x", "v"):
        raise DeviceSpecError(f"--device {spec!r}: log_columns must start with 'x', 'v'")
    return dev
