"""Wave variables (Niemeyer-Slotine; the paper's eq 5 and 9).

Standard convention (the paper's eq 9 swaps the names at the slave side; the maths is the same):
u = (b v + F)/sqrt(2b) travels master -> slave, w = (b v - F)/sqrt(2b) travels back, so the power
into the channel is F v = (u^2 - w^2)/2 at each port. With a constant delay the energy in transit is
the integral of (u^2 + w^2)/2 over the last T seconds (eq 15 in wave form).
"""

import math

from ..core.jit import jitable


@jitable
def wave_master(v_m, w_rx, b):
    """Master port, impedance causality: velocity in, force out.

    Returns (F_m, u_m): the force the master applies to the channel (the operator feels it,
    the device receives -F_m) and the forward wave.
    """
    s = math.sqrt(2.0 * b)
    return b * v_m - s * w_rx, s * v_m - w_rx


@jitable
def wave_slave(u_rx, gain, offset, b):
    """Slave port, admittance causality: wave in, desired velocity out.

    The slave controller's force at the sample instant is affine in the desired velocity,
    F = gain v_sd + offset (a PD on the integrated desired position). Solving u = (b v + F)/sqrt(2b)
    gives v_sd. Returns (v_sd, F_s, w_s) with the backward wave w_s = sqrt(2b) v_sd - u.
    """
    s = math.sqrt(2.0 * b)
    v_sd = (s * u_rx - offset) / (b + gain)
    return v_sd, s * u_rx - b * v_sd, s * v_sd - u_rx


@jitable
def wave_slave_at_force(u_rx, f_s, b):
    """Slave port when the force is fixed (a saturated actuator): v_sd from u = (b v + F)/sqrt(2b).

    Returns (v_sd, w_s).
    """
    s = math.sqrt(2.0 * b)
    v_sd = (s * u_rx - f_s) / b
    return v_sd, s * v_sd - u_rx
