"""`sim-force`: a driver whose device is an in-process simulated stage (devices/stage.py).

No wire protocol: the reference a real driver's conformance results can be compared with, and a way
to try the suite and a node's device path without hardware.
"""

from __future__ import annotations

import math
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from .base import Driver
from .stage import Stage


class SimForceOptions(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    mass_kg: Annotated[float, Field(gt=0)] = 0.05
    viscosity_Ns_per_m: Annotated[float, Field(ge=0)] = 2.0
    watchdog_s: Annotated[float, Field(gt=0)] = 0.1


class SimForceDriver(Driver):
    Options = SimForceOptions

    def __init__(self, options, calibration, force_limit_N=math.inf):
        super().__init__(options, calibration, force_limit_N)
        self.watchdog_s = options.watchdog_s
        self.stage = Stage(options.mass_kg, options.viscosity_Ns_per_m, watchdog_s=options.watchdog_s)

    def read_device(self):
        return self.stage.state()

    def write_device(self, force):
        self.stage.command(force)

    def applied_device_force(self):
        return self.stage.applied()

    def close(self):
        super().close()
        self.stage.arm(False)
