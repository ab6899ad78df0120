"""The operator's hand on the master device.

A hand tracking a reference is a spring-damper (stiffness K_h, damping B_h) pulling the master
towards (x_ref, v_ref), plus any scripted force. The hand is physical, so its gains act on the
device's end-of-period state like the other linear terms (blocks/device.py).
"""

import math

import numpy as np

from ..core.jit import jitable
from .device import actuated_step


@jitable
def hand_offset(k_h, b_h, f_script, x_ref, v_ref):
    """The hand's force f_h = f_script + K_h (x_ref - x') + B_h (v_ref - v') as a passive external
    term of the implicit device step: its offset f_script + K_h x_ref + B_h v_ref [N] (the step
    adds -B_h v' - K_h x')."""
    return f_script + k_h * x_ref + b_h * v_ref


@jitable
def hand_force(k_h, b_h, f_script, x_ref, v_ref, x1, v1):
    """The hand's force [N] on the master at the end-of-step state (x', v'):
    f_h = f_script + K_h (x_ref - x') + B_h (v_ref - v')."""
    return f_script + k_h * (x_ref - x1) + b_h * (v_ref - v1)


@jitable
def hand_step(x, v, mass, viscosity, k_h, b_h, f_script, x_ref, v_ref, f0, c, k, f_max, dt):
    """Master device over one period held by the hand, with the actuator command (f0, c, k).

    f_h = f_script + K_h (x_ref - x') + B_h (v_ref - v') [N]. Returns (x', v', F_act, f_h).
    """
    f_ext = hand_offset(k_h, b_h, f_script, x_ref, v_ref)
    x1, v1, fa = actuated_step(x, v, mass, viscosity, k_h, b_h, f_ext, f0, c, k, f_max, dt)
    return x1, v1, fa, hand_force(k_h, b_h, f_script, x_ref, v_ref, x1, v1)


def multisine_tones(f_min_hz, f_max_hz, period_s):
    """Harmonic numbers k of a periodic multisine: tones at k / period_s in [f_min_hz, f_max_hz]."""
    first = max(1, math.ceil(f_min_hz * period_s - 1e-9))
    last = math.floor(f_max_hz * period_s + 1e-9)
    return list(range(first, last + 1))


def multisine_force(t, rms_N, f_min_hz, f_max_hz, period_s, start_s):
    """A known force [N] at times t [s]: a periodic multisine of period period_s from start_s on.

    f(t) = sum_k a cos(2 pi k (t - start)/P + phi_k) over the harmonics k of multisine_tones,
    with Schroeder's phases phi_i = -pi i (i - 1)/N (i = 1..N, a low crest factor) and equal
    amplitudes a = rms sqrt(2/N), so the RMS is rms_N. Zero before start_s. Used as the
    operator's excitation for identifying a displayed impedance (maps/transparency.py): every
    tone falls on a bin of a Welch segment one period long.
    """
    t = np.asarray(t, dtype=np.float64)
    ks = multisine_tones(f_min_hz, f_max_hz, period_s)
    n = len(ks)
    out = np.zeros_like(t)
    if n == 0:
        return out
    a = rms_N * np.sqrt(2.0 / n)
    tau = t - start_s
    for i, k in enumerate(ks, start=1):
        out += a * np.cos(2.0 * np.pi * k * tau / period_s - np.pi * i * (i - 1) / n)
    out[tau < 0.0] = 0.0
    return out
