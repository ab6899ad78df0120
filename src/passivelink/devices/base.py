"""What a hardware driver is: a force-commanded plant with validated options and a calibration.

A driver is a `Driver` subclass (a plants/base.ForceDevice: the impedance command is evaluated at
the sample instant from the last reading, clamped to the force limit and held by the amplifier).
It declares

- `Options`: a pydantic model of its options (unknown keys and bad values are errors naming the
  option, `devices.<side>.options.<name>` in a scenario, `--option name=value` on the command line);
- `watchdog_s`: the device's own watchdog (no command for this long -> the device stops applying
  force by itself), or None if it has none (the conformance suite then fails its watchdog check);
- optionally `min_period_s(options)`: the shortest control period it can serve (a robot's data
  rate), checked against the scenario's simulation.dt_s before a node starts;

and implements, in the device's own units (the calibration, scenario.config.Calibration, maps them
to SI here, once for every driver):

- `read_device()` -> (position, velocity) in device units;
- `write_device(force)` -> apply `force` device units until the next call;
- optionally `applied_device_force()` -> what the device reports it applies now (None: it cannot
  tell), which the conformance suite uses to check clamping, close and the watchdog;
- `close()` -> leave the device at zero force (call super().close() or write 0 yourself).
"""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, ValidationError

from ..plants.base import ForceDevice, PlantConfigError


class NoOptions(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Driver(ForceDevice):
    """Base class of a hardware driver (see the module docstring)."""

    Options: type[BaseModel] = NoOptions
    watchdog_s: float | None = None
    log_columns = ("x", "v", "f_cmd")

    def __init__(self, options: BaseModel, calibration, force_limit_N: float = math.inf):
        super().__init__(force_limit_N)
        self.options = options
        self.cal = calibration

    @classmethod
    def min_period_s(cls, options: BaseModel) -> float:
        """The shortest control period [s] the device can serve with these options (0: any); a node
        with a shorter one is refused before it starts (live/device.make_device)."""
        return 0.0

    # --- device units <-> SI (the calibration, one axis) --------------------------------------------
    def read_raw(self):
        p, dp = self.read_device()
        c = self.cal
        return c.sign * c.position_scale_m * p + c.position_offset_m, c.sign * c.position_scale_m * dp

    def write_force(self, force_N):
        self._written = float(force_N)
        self.write_device(self.cal.sign * force_N / self.cal.force_scale_N)

    def applied_force(self) -> float | None:
        """The force [N] the device reports it applies now (None: it cannot tell)."""
        f = self.applied_device_force()
        return None if f is None else self.cal.sign * f * self.cal.force_scale_N

    def log_values(self):
        return self._last_read + (getattr(self, "_written", math.nan),)

    # --- to implement ------------------------------------------------------------------------------
    def read_device(self) -> tuple[float, float]:
        raise NotImplementedError

    def write_device(self, force: float) -> None:
        raise NotImplementedError

    def applied_device_force(self) -> float | None:
        return None


def validate_options(cls: type[Driver], options: dict, where: str) -> BaseModel:
    """The driver's Options from a dict; a one-line PlantConfigError naming the option otherwise."""
    try:
        return cls.Options(**options)
    except ValidationError as exc:
        # an unknown option first: a misspelt name also makes the real one "missing"
        err = sorted(exc.errors(), key=lambda e: e["type"] != "extra_forbidden")[0]
        name = ".".join(str(p) for p in err["loc"]) or "?"
        allowed = ", ".join(cls.Options.model_fields) or "none"
        raise PlantConfigError(f"{where}.{name}: {err['msg']} (options of this driver: {allowed})") from None
