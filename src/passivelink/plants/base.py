"""The plant contract: what a controller half drives, simulated or real.

A runner (the live node; a physics-engine or hardware plant's runner) calls, once per control
period k (times t_k = t0 + k dt), in this order -- engine/period.py documents why. (The simulated
engines inline the built-in plants' jitable functions instead, plants/builtin.py.)

    x, v = plant.read(k)            measured position [m] and velocity [m/s] at t_k
    e0, ec, ek = plant.contact(k)   slave only: what the plant can tell the controller about its
                                    environment over the period, f_e = e0 + ec v' + ek x' (the
                                    force the slave applies to it): its force-sensor reading at
                                    the sample instant, 0, 0 (the default; the built-in slave does
                                    the same -- no plant hands its controller the wall's impedance).
    ... the controller half runs (engine/period.py) ...
    F = plant.command(k, f0, c, k_) render the impedance command F = f0 - c v - k_ x over
                                    [t_k, t_k+1), advancing its physics by its own sub-steps;
                                    returns the force actually applied [N] (after saturation)

and, for a period whose deadline the node missed during a stall:

    plant.coast(k)                  the period passes with the last command still rendered

`plant.log_values()` returns the row logged for the last commanded or coasted period (same order
as `log_columns`; the first two are always "x", "v"), and `plant.state()` the (x, v) checked
against the divergence bounds (the truth if known, else the last reading).

Axes: a plant of `ndof` = 1 (the default, every hardware driver so far) takes and returns floats
as above. A plant of `ndof` = n > 1 axes (the built-in plants of an n-DOF scenario, a 3-DOF
physics-engine slave) takes and returns NumPy arrays of n values wherever a quantity is per axis:
x, v, e0, ec, ek, f0, c, k_ and the force F (the command is per axis: F_i = f0_i - c_i v_i - k_i x_i,
engine/period.py), and `log_values()` holds an array of n for each per-axis column. The runner
refuses a plant whose `ndof` is not the scenario's. The runners: engine/objects.run_with_plants and
the live node (live/node.py), which drives any such plant object the same way (columns of its own
beyond the trace's, on n axes, are logged per axis as name.0 ... name.{n-1}).

What a plant declares:
- `port_model`: True if the scenario's device parameters (mass, viscosity) are a nominal model of
  how it renders an impedance command over a period, so the half may predict the force it applies
  (blocks/device.port_response); False if it evaluates the command at the sample instant
  (ForceDevice) -- then the half's prediction F = f0 - c v - k x is exact for it.
- `substeps`: physics integration steps per control period, for plants that integrate;
  `substeps_for` turns a physics time step into that integer, refusing a non-integer ratio.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod


class PlantConfigError(ValueError):
    """A plant or driver cannot be built from its configuration; the message names the field."""


class SubstepError(ValueError):
    """The control period is not an integer multiple of the physics time step."""


def substeps_for(control_dt_s: float, physics_dt_s: float, what: str = "physics time step") -> int:
    """Integer number of physics steps per control period; a clear error if the ratio is not one."""
    if not (physics_dt_s > 0 and math.isfinite(physics_dt_s)):
        raise SubstepError(f"{what} must be a positive number of seconds (got {physics_dt_s!r})")
    ratio = control_dt_s / physics_dt_s
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
        raise SubstepError(f"control period {control_dt_s:g} s is not an integer multiple of the {what} "
                           f"{physics_dt_s:g} s (ratio {ratio:.6g})")
    return n


class Plant(ABC):
    """A device as a controller half's runner sees it (also the hardware-driver API): one axis
    unless it declares `ndof` > 1 (then per-axis values are arrays; see "Axes" above)."""

    ndof: int = 1
    log_columns: tuple[str, ...] = ("x", "v")
    port_model: bool = True
    substeps: int = 1

    @abstractmethod
    def read(self, k: int) -> tuple[float, float]:
        """Measured (position [m], velocity [m/s]) at the start of period k."""

    def force_sensor(self, k: int) -> float:
        """Force [N] the device applies to its environment (slave force sensor); 0 if none."""
        return 0.0

    def contact(self, k: int) -> tuple[float, float, float]:
        """(e0, ec, ek): the environment's reaction over period k, f_e = e0 + ec v' + ek x'.

        A plant that only measures its contact force holds that reading: (force_sensor(k), 0, 0).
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


class ForceDevice(Plant):
    """Base for drivers that take a force only: implement `read_raw()` and `write_force(F)`.

    The impedance command is evaluated at the sample instant from the last reading and clamped to
    `force_limit_N`; the force stays applied over the period (zero-order hold by the amplifier).
    """

    port_model = False  # F = f0 - c v - k x at the sample instant: the half's prediction is exact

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
