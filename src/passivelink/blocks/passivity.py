"""Passivity controllers: the paper's (eq 30-32) and the classical TDPA ones."""

import math

from ..core.jit import jitable
from .observers import power_observer_slave


@jitable
def adaptive_damping(p_m, zeta, b_const, b_max):
    """Eq 30 with the sign corrected so that it dissipates.

    As printed, B_act = P_m/zeta for P_m < 0 is a negative damping. We use B_act = -P_m/zeta when
    P_m < 0 (the observed deficit turned into damping), the constant branch otherwise, both bounded
    to [0, b_max], the largest damping the master actuator can render. Units: P_m [W], zeta [m^2/s^2],
    B_act [N s/m].
    """
    if p_m < 0.0:
        b_act = -p_m * (1.0 / zeta)  # the reciprocal: off the period's chain (blocks/observers.py)
    else:
        b_act = b_const
    if b_act > b_max:
        b_act = b_max
    if b_act < 0.0:
        b_act = 0.0
    return b_act


@jitable
def master_pc_bound(alpha_max, damping_cap, local_damping):
    """Largest gain [N s/m] a master impedance PC may add: alpha_max, and no more than keeps the
    total damping B + alpha at damping_cap (the sampled actuator's ZOH limit times a margin)."""
    room = damping_cap - local_damping
    return min(alpha_max, room if room > 0.0 else 0.0)


@jitable
def master_impedance_pc(p_obs, rr, r_eps, alpha_max):
    """Impedance-type PC at the master port (power-based benchmark, Fig. 5).

    rr = |r_m|^2 [m^2/s^2] of the port variable r_m (1-DOF: r_m^2; a vector port: the sum over
    its axes). The felt force becomes f_m + alpha r_m; alpha = -P/|r_m|^2 absorbs the deficit
    exactly when the observer power P < 0. Bounded by alpha_max (and off when |r_m| < r_eps).
    Returns alpha >= 0.
    """
    if p_obs >= 0.0 or math.sqrt(rr) < r_eps:
        return 0.0
    alpha = -p_obs / rr
    return alpha if alpha < alpha_max else alpha_max


@jitable
def slave_admittance_pc(f0, r_sd, gain, tdot1, b, f_eps):
    """Eq 31-32: slave PC modifying r, r_sm = r_sd + beta f_s, beta = P_s^o/f_s^2 when P_s^o < 0.

    The coupling force depends on the modified signal, f_s = f0 + gain * beta * f_s with
    f0 = K_pr (r_sd - r_s) (eq 25), so beta and f_s are solved together: the PC dissipates exactly
    the observed deficit at the force it actually produces. With P(f) the eq 28 power, the
    consistent force solves (1 + K/2b) f^2 + (K r_sd - f0) f - K c = 0, c = (b/2)(1 - Tdot1) r_sd^2;
    the root between 0 and f0 exists whenever P(f0) < 0 (the quadratic is <= 0 at 0 and > 0 at f0),
    so |f_s| < |f0| and beta < 0. Returns (f_s, beta, P_s^o before the PC at f_s).
    """
    p0 = power_observer_slave(f0, r_sd, tdot1, b)
    if p0 >= 0.0 or abs(f0) < f_eps:
        return f0, 0.0, p0
    a = 1.0 + gain / (2.0 * b)
    bq = gain * r_sd - f0
    c = 0.5 * b * (1.0 - tdot1) * r_sd * r_sd
    disc = math.sqrt(bq * bq + 4.0 * a * gain * c)
    inv_2a = 0.5 / a  # a depends on the gains only: off the period's chain (blocks/observers.py)
    if f0 > 0.0:
        f = (-bq + disc) * inv_2a
    else:
        f = (-bq - disc) * inv_2a
    if abs(f) < f_eps:
        # The port is opened: zero force is passive whatever r_sd is (P(0) = c >= 0).
        return 0.0, 0.0, power_observer_slave(0.0, r_sd, tdot1, b)
    beta = (f - f0) / (gain * f)
    return f, beta, power_observer_slave(f, r_sd, tdot1, b)


@jitable
def slave_admittance_scale(ff, fr, rr, gain, tdot1, b, f_eps, p0):
    """Eq 31-32 on a vector port: the PC r_sm = r_sd + beta f_s with one beta per port, beta =
    P_s^o / |f_s|^2, dissipating along the force. As in slave_admittance_pc, f_s = f0 + gain beta
    f_s, so f_s = s f0 is the nominal force f0 scaled by s in (0, 1], and s solves
    |f0|^2 (1 + K/2b) s^2 + (K f0 . r_sd - |f0|^2) s - K c = 0, c = (b/2)(1 - Tdot1) |r_sd|^2
    (the 1-DOF quadratic with f = s f0). ff = |f0|^2, fr = f0 . r_sd, rr = |r_sd|^2, p0 = P_s^o(f0)
    summed over the axes. Returns (s, beta): (1, 0) when the PC is off, (0, 0) when it opens the
    port (|s f0| < f_eps)."""
    if p0 >= 0.0 or math.sqrt(ff) < f_eps:
        return 1.0, 0.0
    a = ff * (1.0 + gain / (2.0 * b))
    bq = gain * fr - ff
    c = gain * 0.5 * b * (1.0 - tdot1) * rr
    s = (-bq + math.sqrt(bq * bq + 4.0 * a * c)) / (2.0 * a)
    if s * math.sqrt(ff) < f_eps:
        return 0.0, 0.0
    return s, (s - 1.0) / (gain * s)


@jitable
def tdpa_master_pc(fv, vv, e_available, dt, v_eps, alpha_max):
    """Energy-based impedance PC at the master (Ryu/Hannaford/Artigas), on the port's power.

    fv = f_m . v_m [W], vv = |v_m|^2 [m^2/s^2] (1-DOF: f_m v_m and v_m^2; a vector port: the
    dot products over its axes). When the energy leaving at this port in this period, -fv dt,
    exceeds what the other port has put in and not yet taken out (e_available), alpha makes the
    outflow equal to it exactly: the felt force f_m + alpha v_m dissipates along the velocity.
    Off when |v_m| < v_eps (a velocity floor). Returns alpha >= 0.
    """
    out = -fv * dt
    if out <= e_available or math.sqrt(vv) < v_eps:
        return 0.0
    alpha = (out - e_available) / (vv * dt)
    return alpha if alpha < alpha_max else alpha_max


@jitable
def tdpa_slave_pc(f_s, v_sd, e_available, dt, f_eps):
    """Energy-based admittance PC at the slave (Ryu/Hannaford/Artigas): limit the desired velocity.

    f_s is the slave port force of this period (the PD acts on the desired state of the previous
    period, so f_s does not depend on the velocity chosen now). If the energy leaving the channel,
    f_s v_sd dt, exceeds what the master has put in and not yet been taken out (e_available), the
    velocity becomes v_sd + beta f_s with beta = -(f_s v_sd dt - e_available)/(dt f_s^2): the
    outflow then equals e_available exactly. Returns the modified velocity.
    """
    active, u = tdpa_slave_pc_along(f_s * v_sd, f_s * f_s, e_available, dt, f_eps)
    if not active:
        return v_sd
    return u if f_s > 0.0 else -u


@jitable
def tdpa_slave_pc_along(fv, ff, e_available, dt, f_eps):
    """tdpa_slave_pc on the port's power: fv = f_s . v_sd [W], ff = |f_s|^2 [N^2]. Returns (active,
    u): active when the outflow fv dt exceeds max(e_available, 0) and |f_s| >= f_eps; u [m/s] is
    then the velocity along f_s / |f_s| at which the outflow equals what is available (a vector
    port keeps the velocity's part across the force and replaces the part along it by u)."""
    out = fv * dt
    avail = e_available if e_available > 0.0 else 0.0
    f_norm = math.sqrt(ff)
    if out <= avail or f_norm < f_eps:
        return False, 0.0
    return True, avail / (f_norm * dt)
