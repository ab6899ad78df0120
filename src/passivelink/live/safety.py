"""Safety layer around a controller half: watchdog with hold / force ramp, and command limits.

The controller half always runs (its state stays what the simulator would have); this layer only
blends its actuator command with a safe one. Impedance commands (f0, c, k) are linear in their
three numbers, so the blend g * controller + (1 - g) * safe is again an impedance command that
the device renders as usual (implicitly in simulation).

Watchdog. When no valid packet has been accepted for `timeout_s` (or the node's own loop did not
run for that long), the watchdog trips and the gain
g falls linearly from 1 to 0 over `ramp_s` (real time, so a stall counts); when packets return it
rises back to 1 over `ramp_s`, so neither the hold nor the resumption is a force step.
  master: safe command = the device's local loop only (eq 24 B_m, K_m): the felt force goes to 0;
  slave:  safe command = local loop + a PD holding the position measured when the watchdog
          tripped (hold stiffness / damping), i.e. hold position with damping.
While tripped, a slave scales the force it reports by g and sets the HOLD flag on its packets, so a
master whose forward link died (but whose backward link works) also feels the force fade.
The channel's energy bookkeeping is meaningless while the link is cut; safety then comes from the
hold (a passive spring-damper on a fixed point) and the ramp, not from the observers.

Limits. A velocity limit replaces the command by brake damping (local loop + the larger of the hold
damping and the scenario's coupling damping, no feed-forward) while |v| exceeds it; the force limit is the actuator's saturation (the simulated device
clamps the rendered force exactly as blocks/device.actuated_step does; `ForceDevice` clamps F).
Both are counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class Watchdog:
    timeout_s: float
    ramp_s: float
    last_valid: float  # local time of the newest accepted packet (the start time before the first)
    gain: float = 1.0
    tripped: bool = False
    trips: int = 0
    tripped_time_s: float = 0.0
    _prev: float = math.nan

    def update(self, now: float, got_packet: bool) -> bool:
        """Advance to local time `now`; returns True the moment the watchdog trips.

        Tripped: no packet accepted for more than timeout_s, or this node's own loop did not run
        for more than timeout_s (a stall: SIGSTOP, a blocked process). After such a stall the
        packets queued meanwhile would look fresh, yet the command was not updated for that long:
        the node resumes through the same ramp as after a cut link, not with a force step."""
        if got_packet:
            self.last_valid = now
        elapsed = 0.0 if self._prev != self._prev else max(0.0, now - self._prev)
        self._prev = now
        was = self.tripped
        self.tripped = now - self.last_valid > self.timeout_s or elapsed > self.timeout_s
        if self.tripped:
            self.tripped_time_s += elapsed
        step = elapsed / self.ramp_s if self.ramp_s > 0.0 else math.inf
        self.gain = max(0.0, self.gain - step) if self.tripped else min(1.0, self.gain + step)
        if self.tripped and not was:
            self.trips += 1
            return True
        return False


def blend(g: float, cmd: tuple, safe: tuple) -> tuple:
    """g * cmd + (1 - g) * safe for impedance commands (f0, c, k)."""
    if g >= 1.0:
        return cmd
    if g <= 0.0:
        return safe
    h = 1.0 - g
    return (g * cmd[0] + h * safe[0], g * cmd[1] + h * safe[1], g * cmd[2] + h * safe[2])


def hold_command(x_hold: float, stiffness: float, damping: float, local_b: float, local_k: float) -> tuple:
    """PD to x_hold on top of the local loop: F = K (x_hold - x) - B v - B_loc v - K_loc x."""
    return (stiffness * x_hold, local_b + damping, local_k + stiffness)


def brake_command(damping: float, local_b: float, local_k: float) -> tuple:
    """Damping only (no feed-forward): the velocity-limit response."""
    return (0.0, local_b + damping, local_k)


@dataclass(frozen=True)
class Limits:
    force_N: float = 50.0  # actuator force limit applied on top of the scenario's [N]
    velocity_m_per_s: float = 2.0  # brake above this measured speed [m/s]
