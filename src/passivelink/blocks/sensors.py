"""Encoder quantization and velocity estimation by filtered differentiation.

The paper's rig: 32,000 counts per revolution on a pulley of radius 13 mm, i.e. a resolution of
2 pi R / CPR = 2.55 um. Velocity is estimated from the quantized position with a first-order
low-pass on the backward difference, as a real controller has to.
"""

import math

from ..core.jit import jitable
from ..core.layout import SE_INIT, SE_Q_PREV, SE_V_F


def encoder_resolution(counts_per_rev, pulley_radius_m):
    """Linear resolution [m] of an encoder of `counts_per_rev` on a pulley of radius [m]."""
    return 2.0 * math.pi * pulley_radius_m / counts_per_rev


def lowpass_alpha(cutoff_hz, dt):
    """Per-step coefficient of a first-order low-pass with the given cutoff (inf -> 1)."""
    if not math.isfinite(cutoff_hz):
        return 1.0
    wc = 2.0 * math.pi * cutoff_hz * dt
    return wc / (1.0 + wc)


@jitable
def quantize(x, resolution):
    """Encoder reading [m] of the true position x [m]; resolution 0 means ideal."""
    if resolution <= 0.0:
        return x
    return math.floor(x / resolution + 0.5) * resolution


@jitable
def sense(se, x, v, resolution, alpha, dt):
    """Measured (position, velocity) of a device; updates the sensor state `se` in place."""
    if resolution <= 0.0:
        return x, v
    q = quantize(x, resolution)
    if se[SE_INIT] == 0.0:
        se[SE_Q_PREV] = q
        se[SE_V_F] = 0.0
        se[SE_INIT] = 1.0
    raw = (q - se[SE_Q_PREV]) / dt
    se[SE_V_F] += alpha * (raw - se[SE_V_F])
    se[SE_Q_PREV] = q
    return q, se[SE_V_F]
