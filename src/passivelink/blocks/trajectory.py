"""The operator's n-DOF references in closed form: per-axis sinusoids and minimum-jerk waypoints.

Each returns the reference position x_ref [m] and its exact time derivative v_ref [m/s] at the
control instants t [s], as arrays of shape (len(t), n): the hand (blocks/operator.hand_step) pulls
each axis of the master towards (x_ref, v_ref). The 1-D references moved along
operator.direction are engine/prepare.reference_trajectory.
"""

from __future__ import annotations

import numpy as np


def sinusoids(t, amplitude_m, frequency_hz, phase_rad, offset_m):
    """x_i = offset_i + a_i sin(2 pi f_i t + phi_i), v_i = 2 pi f_i a_i cos(2 pi f_i t + phi_i)."""
    t = np.asarray(t, dtype=np.float64)[:, None]
    a = np.asarray(amplitude_m, dtype=np.float64)
    w = 2.0 * np.pi * np.asarray(frequency_hz, dtype=np.float64)
    arg = w * t + np.asarray(phase_rad, dtype=np.float64)
    return np.asarray(offset_m, dtype=np.float64) + a * np.sin(arg), a * w * np.cos(arg)


def min_jerk(s):
    """The minimum-jerk blend s^3 (10 - 15 s + 6 s^2) on s in [0, 1] and its derivative d/ds:
    0 -> 1 with zero velocity and acceleration at both ends (Flash & Hogan 1985)."""
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s), 30.0 * s * s * (1.0 - s) * (1.0 - s)


def waypoints(t, start_m, points_m, move_s, hold_s):
    """Reach-hold-return: from start_m, move to points_m[k] (one row per waypoint) along a straight
    line in move_s[k] by the minimum-jerk blend, hold it for hold_s[k], then the next; after the
    last waypoint the reference holds it. Returns (x, v), each (len(t), n)."""
    t = np.asarray(t, dtype=np.float64)
    start = np.asarray(start_m, dtype=np.float64)
    x = np.empty((t.size, start.size))
    v = np.zeros((t.size, start.size))
    x[:] = start
    t0 = 0.0
    a = start
    for b, dur, hold in zip(np.asarray(points_m, dtype=np.float64), move_s, hold_s):
        m = (t >= t0) & (t < t0 + dur)
        s, ds = min_jerk((t[m] - t0) / dur)
        x[m] = a + np.outer(s, b - a)
        v[m] = np.outer(ds / dur, b - a)
        x[t >= t0 + dur] = b  # holding it (until a later segment overwrites)
        t0 += dur + hold
        a = b
    return x, v
