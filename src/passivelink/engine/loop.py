"""The simulation loop: one function, run interpreted (reference engine) or compiled (batch).

Order of operations inside step n (t_n = n dt); row n of the trace records it:
  1. channel delivery: each receiver is offered the newest packet that has arrived by t_n
     (precomputed schedule, see channel/schedule.py) and copies its payload if it is newer;
  2. sensing: encoder quantization + velocity filter on each device's true state;
  3. master half, then slave half (arch/halves.py): packet payloads out, actuator commands;
     the packet sent at step n gets sequence number n and send time t_n;
  4. operator hand force rendered over the step (the slave's force sensor reads the environment
     force at t_n before the halves run);
  5. both devices advance to t_{n+1} (blocks/device.py, implicit on the linear terms; walls in
     contact are integrated implicitly too, slave_contact_step);
  6. logging: states at t_n, forces applied over [t_n, t_{n+1}), channel quantities at t_n.
A run stops when a state is non-finite or leaves the bounds (P_X_BOUND, P_V_BOUND): the rows
written so far stay valid and the caller records `diverged` with its time.
"""

import math

import numpy as np

from .._jit import jitable, jitable_alloc
from ..arch.halves import master_step, slave_step_env
from ..arch.layout import (
    ARCH_PROPOSED,
    C_ALPHA, C_BACT, C_BETA, C_DELAY_BWD, C_DELAY_FWD, C_EBACT, C_EM, C_EM_OBS, C_ES, C_ES_OBS,
    C_FE, C_FFB, C_FH, C_FS, C_PM, C_PM_OBS, C_PS, C_PS_OBS, C_RM, C_RSD, C_RSM, C_T, C_T1, C_T2,
    C_TDOT1, C_TDOT2, C_VM, C_VS, C_WAVE_U, C_WAVE_V, C_XM, C_XREF, C_XS, C_XSD,
    MS_ALPHA, MS_BACT, MS_E, MS_E_BACT, MS_E_OBS, MS_P, MS_P_OBS, MS_R, MS_WAVE, MS_WIDTH,
    P_DT, P_M_ENC_RES, P_M_FMAX, P_M_MASS, P_M_VEL_ALPHA, P_M_VISC, P_OP_B, P_OP_HAND, P_OP_K,
    P_S_ENC_RES, P_S_FMAX, P_S_MASS, P_S_VEL_ALPHA, P_S_VISC, P_TDOT_MAX, P_TDOT_TAU, P_V_BOUND,
    P_X_BOUND, PAYLOAD_WIDTH, RX_N_ACCEPTED, RX_SEND_T, RX_SEQ, RX_TDOT, RX_WIDTH, SE_WIDTH,
    SS_BETA, SS_E, SS_E_OBS, SS_P, SS_P_OBS, SS_R_SD, SS_R_SM, SS_WAVE, SS_WIDTH, SS_X_SD,
)
from ..blocks.device import actuated_step
from ..blocks.environment import wall_terms
from ..blocks.operator import hand_step
from ..blocks.sensors import sense
from ..channel.receiver import accept


@jitable_alloc
def new_receiver():
    """Receiver state with nothing accepted yet."""
    rx = np.zeros(RX_WIDTH)
    rx[RX_SEQ] = -1.0
    return rx


@jitable
def slave_contact_step(p, x, v, f0, c, k, dt):
    """Advance the slave one period against the walls, the contact integrated implicitly.

    Returns (x', v', actuator force, f_e applied over the period). If the linear wall model would
    pull the slave (it leaves the wall during the period), the period is redone without the wall,
    as actuated_step does for saturation: a wall only pushes.
    """
    m = p[P_S_MASS]
    visc = p[P_S_VISC]
    fmax = p[P_S_FMAX]
    e0, ec, ek, side = wall_terms(p, x, v)
    if side == 0.0:
        x1, v1, fa = actuated_step(x, v, m, visc, 0.0, 0.0, 0.0, f0, c, k, fmax, dt)
        return x1, v1, fa, 0.0
    x1, v1, fa = actuated_step(x, v, m, visc, ek, ec, -e0, f0, c, k, fmax, dt)
    f_e = e0 + ec * v1 + ek * x1
    if side * f_e < 0.0:
        x1, v1, fa = actuated_step(x, v, m, visc, 0.0, 0.0, 0.0, f0, c, k, fmax, dt)
        f_e = 0.0
    return x1, v1, fa, f_e


@jitable_alloc
def run_loop(arch, p, x_ref, v_ref, f_script, held_fwd, held_bwd, delay_fwd, delay_bwd, ring_n, out):
    """Simulate len(out) steps; fill `out` (n_steps x N_COLUMNS). Returns (rows_valid, diverged)."""
    n_steps = out.shape[0]
    dt = p[P_DT]
    tau = p[P_TDOT_TAU]
    tbound = p[P_TDOT_MAX]
    hand = p[P_OP_HAND]
    k_h = p[P_OP_K] * hand
    b_h = p[P_OP_B] * hand
    ms = np.zeros(MS_WIDTH)
    ss = np.zeros(SS_WIDTH)
    rx_m = new_receiver()
    rx_s = new_receiver()
    se_m = np.zeros(SE_WIDTH)
    se_s = np.zeros(SE_WIDTH)
    ring_f = np.zeros((ring_n, PAYLOAD_WIDTH))
    ring_b = np.zeros((ring_n, PAYLOAD_WIDTH))
    pay_m = np.zeros(PAYLOAD_WIDTH)
    pay_s = np.zeros(PAYLOAD_WIDTH)
    tx_f = np.zeros(PAYLOAD_WIDTH)
    tx_b = np.zeros(PAYLOAD_WIDTH)
    x_m = 0.0
    v_m = 0.0
    x_s = 0.0
    v_s = 0.0
    for n in range(n_steps):
        t = n * dt
        # 1. delivery
        k = held_bwd[n]
        if k >= 0 and accept(rx_m, k, k * dt, t, tau, tbound):
            for j in range(PAYLOAD_WIDTH):
                pay_m[j] = ring_b[k % ring_n, j]
        k = held_fwd[n]
        if k >= 0 and accept(rx_s, k, k * dt, t, tau, tbound):
            for j in range(PAYLOAD_WIDTH):
                pay_s[j] = ring_f[k % ring_n, j]
        # 2. sensing
        xm_meas, vm_meas = sense(se_m, x_m, v_m, p[P_M_ENC_RES], p[P_M_VEL_ALPHA], dt)
        xs_meas, vs_meas = sense(se_s, x_s, v_s, p[P_S_ENC_RES], p[P_S_VEL_ALPHA], dt)
        # 3. controller halves; packets go into the channel store
        # the slave's contact model for this period (f_e = e0 + ec v' + ek x'; zeros out of contact)
        e0, ec, ek, side = wall_terms(p, x_s, v_s)
        f0m, cm, km = master_step(arch, p, ms, pay_m, rx_m[RX_TDOT], xm_meas, vm_meas, tx_f)
        f0s, cs, ks = slave_step_env(arch, p, ss, pay_s, rx_s[RX_TDOT], xs_meas, vs_meas, e0, ec, ek, tx_b)
        slot = n % ring_n
        for j in range(PAYLOAD_WIDTH):
            ring_f[slot, j] = tx_f[j]
            ring_b[slot, j] = tx_b[j]
        # 4. operator
        # 5. integration
        xm1, vm1, fa_m, f_h = hand_step(x_m, v_m, p[P_M_MASS], p[P_M_VISC], k_h, b_h, f_script[n],
                                        x_ref[n], v_ref[n], f0m, cm, km, p[P_M_FMAX], dt)
        xs1, vs1, fa_s, f_e = slave_contact_step(p, x_s, v_s, f0s, cs, ks, dt)
        # 6. logging
        row = out[n]
        row[C_T] = t
        row[C_XM] = x_m
        row[C_VM] = v_m
        row[C_XS] = x_s
        row[C_VS] = v_s
        row[C_FH] = f_h
        row[C_FE] = f_e
        row[C_FFB] = -fa_m
        row[C_FS] = fa_s
        row[C_T1] = t - rx_s[RX_SEND_T] if rx_s[RX_N_ACCEPTED] > 0.0 else math.nan
        row[C_T2] = t - rx_m[RX_SEND_T] if rx_m[RX_N_ACCEPTED] > 0.0 else math.nan
        row[C_TDOT1] = rx_s[RX_TDOT]
        row[C_TDOT2] = rx_m[RX_TDOT]
        row[C_PM] = ms[MS_P]
        row[C_PS] = ss[SS_P]
        row[C_EM] = ms[MS_E]
        row[C_ES] = ss[SS_E]
        row[C_ALPHA] = ms[MS_ALPHA]
        row[C_BETA] = ss[SS_BETA]
        row[C_BACT] = ms[MS_BACT]
        row[C_RM] = ms[MS_R]
        row[C_RSD] = ss[SS_R_SD]
        row[C_RSM] = ss[SS_R_SM]
        row[C_XSD] = ss[SS_X_SD]
        row[C_XREF] = x_ref[n] if hand > 0.0 else math.nan
        row[C_PM_OBS] = ms[MS_P_OBS]
        row[C_PS_OBS] = ss[SS_P_OBS]
        row[C_EM_OBS] = ms[MS_E_OBS]
        row[C_ES_OBS] = ss[SS_E_OBS]
        row[C_EBACT] = ms[MS_E_BACT] if arch == ARCH_PROPOSED else math.nan
        row[C_WAVE_U] = ms[MS_WAVE]
        row[C_WAVE_V] = ss[SS_WAVE]
        row[C_DELAY_FWD] = delay_fwd[n]
        row[C_DELAY_BWD] = delay_bwd[n]
        x_m = xm1
        v_m = vm1
        x_s = xs1
        v_s = vs1
        bad = not (math.isfinite(x_m) and math.isfinite(v_m) and math.isfinite(x_s) and math.isfinite(v_s))
        if bad or abs(x_m) > p[P_X_BOUND] or abs(x_s) > p[P_X_BOUND] or abs(v_m) > p[P_V_BOUND] or abs(v_s) > p[P_V_BOUND]:
            return n + 1, True
    return n_steps, False
