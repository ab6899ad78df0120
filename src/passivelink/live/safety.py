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

n axes (docs/ndof.md, "Safety limits of the live nodes"). Commands and states are then arrays of
n: the blend, the hold PD (one stiffness and damping, the same g, on every axis) and the brake act
per axis. There are two kinds of limit:
  per axis  force_N[i] is axis i's actuator saturation (the half and the simulated device clamp
            F_i; a clamp of one axis turns the force vector), velocity_m_per_s[i] brakes when
            |v_i| exceeds it;
  norm      force_norm_N scales the whole command by s = F_max / |F| when the force it renders
            at the sample instant, F = f0 - c v - k x, exceeds F_max in norm (eq: |s F| = F_max,
            s F parallel to F: the direction is kept); velocity_norm_m_per_s brakes when
            |v| exceeds it, whatever the axes do one by one.
On one axis both kinds bound the same |F| and |v| (the norm limit at the sample instant, by scaling
the command; the per-axis one as the actuator's saturation over the period).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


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
    return (local_k * 0.0, local_b + damping, local_k)  # f0 = 0 on every axis


def impedance_force(cmd: tuple, x, v):
    """The force F = f0 - c v - k x an impedance command renders at the sample instant (measured x, v)."""
    f0, c, k = cmd
    return f0 - c * v - k * x


def norm_limit(cmd: tuple, x, v, force_norm_N: float) -> tuple[tuple, float]:
    """(command, scale s): the command scaled by s = F_max / |F| if its sample-instant force F
    (impedance_force) exceeds F_max in norm, else unchanged with s = 1. Scaling all three of
    (f0, c, k) scales F by s exactly, so the force keeps its direction and gets norm F_max; the
    damping and stiffness shrink by s too (a passive impedance stays passive)."""
    if not math.isfinite(force_norm_N):
        return cmd, 1.0
    f = np.atleast_1d(np.asarray(impedance_force(cmd, x, v), dtype=float))
    norm = math.sqrt(float(np.dot(f, f)))
    if not norm > force_norm_N:  # NaN: the device's own guard (ForceDevice) handles it
        return cmd, 1.0
    s = force_norm_N / norm
    return (cmd[0] * s, cmd[1] * s, cmd[2] * s), s


def velocity_exceeded(v, per_axis, norm: float) -> tuple[bool, bool]:
    """(some axis above its limit, the speed |v| above the norm limit) for velocity v (n axes).
    Plain floats: a node calls it every period, and NumPy's reductions cost ~10 us each on 3 values."""
    vs = [float(a) for a in v]
    lims = [float(a) for a in per_axis]
    axis = any(abs(a) > b for a, b in zip(vs, lims))
    speed = norm < math.inf and math.sqrt(math.fsum(a * a for a in vs)) > norm
    return axis, speed


class LimitsError(ValueError):
    """A limit is not a positive number (or list of one per axis); the message names it."""


def _per_axis(value, nd: int, what: str, unit: str) -> tuple[float, ...]:
    vals = list(value) if isinstance(value, (list, tuple)) else [value]
    if len(vals) not in (1, nd):
        raise LimitsError(f"{what}: {len(vals)} values for {nd} axes (give one for every axis, or {nd})")
    out = []
    for x in vals:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not x > 0:
            raise LimitsError(f"{what} {x!r}: must be a number > 0{unit} (inf for none)")
        out.append(float(x))
    return tuple(out * nd if len(out) == 1 else out)


@dataclass(frozen=True)
class Limits:
    """The node's safety limits: per axis (one value for every axis, or a list of one per axis)
    and as a norm over the axes (module docstring)."""

    force_N: float | tuple = 50.0  # actuator force limit per axis, applied on top of the scenario's [N]
    velocity_m_per_s: float | tuple = 2.0  # brake above this measured speed of an axis [m/s]
    force_norm_N: float = math.inf  # |F| <= this: the command scaled, its direction kept [N]
    velocity_norm_m_per_s: float = math.inf  # brake when |v| exceeds this [m/s]

    def axes(self, nd: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(force limit of each axis, velocity limit of each axis); LimitsError on bad values."""
        for what, v in (("force_norm_limit_N", self.force_norm_N), ("velocity_norm_limit_m_per_s", self.velocity_norm_m_per_s)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                raise LimitsError(f"{what} {v!r}: must be a number > 0 (inf for none)")
        return (_per_axis(self.force_N, nd, "force_limit_N", " [N]"),
                _per_axis(self.velocity_m_per_s, nd, "velocity_limit_m_per_s", " [m/s]"))

    @classmethod
    def from_scenario(cls, sc, force_N=None, velocity_m_per_s=None, force_norm_N=None,
                      velocity_norm_m_per_s=None) -> "Limits":
        """The scenario's live.safety section, each value replaced by the one given (a CLI option)."""
        s = sc.live.safety
        pick = lambda given, own: own if given is None else given  # noqa: E731
        return cls(_tuple(pick(force_N, s.force_limit_N)), _tuple(pick(velocity_m_per_s, s.velocity_limit_m_per_s)),
                   float(pick(force_norm_N, s.force_norm_limit_N)),
                   float(pick(velocity_norm_m_per_s, s.velocity_norm_limit_m_per_s)))


def _tuple(v):
    return tuple(v) if isinstance(v, (list, tuple)) else v
