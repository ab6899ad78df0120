"""The physics behind the simulated devices and the protocol fakes: a 1-DOF linear stage.

m v' = F - b v with F held between commands, advanced exactly (the exponential solution) over the
real time that passed, so a fake behaves as hardware does: it moves whether or not it is asked.
Its own watchdog stops the force when no command has arrived for `watchdog_s`.
"""

from __future__ import annotations

import math
import threading
import time


class Stage:
    """A mass m [kg] with viscosity b [N s/m] under a held force, in real time (SI units)."""

    def __init__(self, mass_kg: float = 0.05, viscosity_Ns_per_m: float = 2.0, force_limit_N: float = math.inf,
                 watchdog_s: float | None = None, clock=time.monotonic):
        self.m = mass_kg
        self.b = viscosity_Ns_per_m
        self.f_limit = force_limit_N
        self.watchdog_s = watchdog_s
        self.clock = clock
        self.x = 0.0
        self.v = 0.0
        self.force = 0.0
        self.enabled = True  # False: disarmed (watchdog expired or stopped): no force
        self.watchdog_tripped = False
        self.lock = threading.Lock()
        self.t = clock()
        self.last_feed = self.t

    def _advance_to(self, t: float) -> None:
        h = t - self.t
        self.t = t
        if self.watchdog_s is not None and self.enabled and t - self.last_feed > self.watchdog_s:
            # the force stopped at the watchdog's deadline: advance to it with the force, then without
            t_trip = self.last_feed + self.watchdog_s
            self._exact(self.force, h - (t - t_trip))
            self.enabled, self.force, self.watchdog_tripped = False, 0.0, True
            h = t - t_trip
        self._exact(self.force if self.enabled else 0.0, h)

    def _exact(self, f: float, h: float) -> None:
        if h <= 0.0:
            return
        if self.b > 0.0:
            v_inf = f / self.b
            decay = math.exp(-self.b * h / self.m)
            self.x += v_inf * h + (self.v - v_inf) * self.m / self.b * (1.0 - decay)
            self.v = v_inf + (self.v - v_inf) * decay
        else:
            self.x += self.v * h + 0.5 * f / self.m * h * h
            self.v += f / self.m * h

    def state(self) -> tuple[float, float]:
        with self.lock:
            self._advance_to(self.clock())
            return self.x, self.v

    def command(self, force_N: float) -> None:
        """Apply force_N (clamped at the stage's own limit) from now on; feeds the watchdog."""
        with self.lock:
            now = self.clock()
            self._advance_to(now)
            self.last_feed = now
            if self.enabled:
                self.force = max(-self.f_limit, min(self.f_limit, force_N)) if math.isfinite(force_N) else 0.0

    def feed(self) -> None:
        with self.lock:
            now = self.clock()
            self._advance_to(now)
            self.last_feed = now

    def arm(self, on: bool) -> None:
        with self.lock:
            now = self.clock()
            self._advance_to(now)
            self.enabled = on
            self.last_feed = now
            if not on:
                self.force = 0.0
            else:
                self.watchdog_tripped = False

    def applied(self) -> float:
        with self.lock:
            self._advance_to(self.clock())
            return self.force if self.enabled else 0.0
