"""The master half and the slave half of every architecture.

Each half sees only its own device's sensor readings and the payload of the newest packet its
receiver accepted, and produces (1) the payload of the packet it sends and (2) an actuator command
in impedance form (f0, c, k): the device renders F = f0 - c v' - k x' over the period, i.e. the
controller's gains on the device's own state are applied by the actuator's servo (implicitly in
simulation, see blocks/device.py). Observers and PCs work on the sampled values at the command
instant -- what a real controller can know. The same two functions run in the reference loop, the
compiled batch engine and the live nodes.

Force conventions: f_fb (felt by the operator) = -(force applied to the master device);
f_s = force applied to the slave by its coupling controller.
"""

import math

from .._jit import jitable
from ..blocks.device import impedance_response
from ..blocks.observers import power_observer_master, split_energy
from ..blocks.passivity import (
    adaptive_damping,
    master_impedance_pc,
    slave_admittance_pc,
    tdpa_master_pc,
    tdpa_slave_pc,
)
from ..blocks.wave import wave_master, wave_slave, wave_slave_at_force
from .layout import (
    ARCH_DIRECT, ARCH_POWERPC, ARCH_PROPOSED, ARCH_RPASS, ARCH_TDPA, ARCH_WAVE,
    BW_ENERGY, BW_F, BW_V, BW_WAVE, BW_X, FW_ENERGY, FW_R, FW_V, FW_WAVE, FW_X,
    MS_ALPHA, MS_BACT, MS_E, MS_E_BACT, MS_E_IN, MS_E_OBS, MS_E_OUT, MS_F_RX, MS_P, MS_P_OBS,
    MS_R, MS_WAVE,
    P_ALPHA_MAX, P_B_COUPLE, P_E0, P_BACT_CONST, P_BACT_MAX, P_DT, P_F_EPS, P_K_COUPLE, P_K_PR,
    P_LAMBDA, P_M_LOC_B, P_OBS_B, P_M_LOC_K, P_R_EPS, P_S_FMAX, P_S_LOC_B, P_S_LOC_K, P_S_MASS, P_S_VISC, P_WAVE_B, P_ZETA,
    SS_BETA, SS_E, SS_E_IN, SS_E_OBS, SS_E_OUT, SS_F, SS_P, SS_P_OBS, SS_R_SD, SS_R_SM, SS_WAVE,
    SS_X_SD,
)
from ..blocks.observers import power_observer_slave

NAN = math.nan


@jitable
def saturate(f, f_max):
    """The force an actuator limited to +-f_max applies when asked for f."""
    if f > f_max:
        return f_max
    if f < -f_max:
        return -f_max
    return f


@jitable
def master_step(arch, p, ms, rx, tdot2, x_m, v_m, tx):
    """One period of the master half. Returns the master actuator command (f0, c, k).

    p: parameters, ms: master state (in/out), rx: payload of the newest accepted backward packet,
    tdot2: estimated backward delay rate, x_m/v_m: measured master position/velocity,
    tx: forward payload to send (out).
    """
    dt = p[P_DT]
    lam = p[P_LAMBDA]
    b = p[P_WAVE_B] if arch == ARCH_WAVE else p[P_OBS_B]
    f_m = rx[BW_F]
    r_m = v_m + lam * x_m
    tx[FW_X] = x_m
    tx[FW_V] = v_m
    tx[FW_R] = r_m
    tx[FW_WAVE] = 0.0
    tx[FW_ENERGY] = 0.0
    ms[MS_F_RX] = f_m
    ms[MS_R] = r_m
    ms[MS_ALPHA] = NAN
    ms[MS_BACT] = NAN
    ms[MS_WAVE] = NAN
    f0 = -f_m
    c = p[P_M_LOC_B]
    k = p[P_M_LOC_K]

    if arch == ARCH_DIRECT:
        ms[MS_P_OBS] = f_m * v_m
        ms[MS_P] = f_m * v_m
        ms[MS_E] = NAN
        ms[MS_E_OBS] = NAN
    elif arch == ARCH_WAVE:
        # The wave damping b v_m is applied from the sampled velocity, as a digital master does:
        # dt b / m_m bounds the b a master can render (about 20 N s/m for 10 g at 1 kHz).
        f_wave, u_m = wave_master(v_m, rx[BW_WAVE], b)
        tx[FW_WAVE] = u_m
        ms[MS_WAVE] = u_m
        ms[MS_F_RX] = f_wave
        ms[MS_P_OBS] = f_wave * v_m
        ms[MS_P] = f_wave * v_m
        ms[MS_E] += f_wave * v_m * dt  # energy put into the channel
        ms[MS_E_OBS] = ms[MS_E]
        f0 = -f_wave
    elif arch == ARCH_TDPA:
        e_avail = p[P_E0] + rx[BW_ENERGY] - ms[MS_E_OUT]
        alpha = tdpa_master_pc(f_m, v_m, e_avail, dt, p[P_R_EPS], p[P_ALPHA_MAX])
        p_raw = f_m * v_m
        p_post = (f_m + alpha * v_m) * v_m
        ms[MS_E_IN], ms[MS_E_OUT] = split_energy(ms[MS_E_IN], ms[MS_E_OUT], p_post, dt)
        tx[FW_ENERGY] = ms[MS_E_IN]
        ms[MS_ALPHA] = alpha
        ms[MS_P_OBS] = p_raw
        ms[MS_P] = p_post
        ms[MS_E] = p[P_E0] + rx[BW_ENERGY] - ms[MS_E_OUT]
        ms[MS_E_OBS] = ms[MS_E]
        c += alpha
    else:
        # r-passivity family: the channel carries r (eq 21); observer eq 27 on (f_m, r_m).
        p_obs = power_observer_master(f_m, r_m, tdot2, b)
        ms[MS_P_OBS] = p_obs
        ms[MS_E_OBS] += p_obs * dt
        if arch == ARCH_POWERPC:
            alpha = master_impedance_pc(p_obs, r_m, p[P_R_EPS], p[P_ALPHA_MAX])
            ms[MS_ALPHA] = alpha
            p_post = p_obs + alpha * r_m * r_m
            c += alpha  # felt force f_m + alpha r_m = f_m + alpha (v + lambda x)
            k += alpha * lam
        elif arch == ARCH_PROPOSED:
            b_act = adaptive_damping(p_obs, p[P_ZETA], p[P_BACT_CONST], p[P_BACT_MAX])
            ms[MS_BACT] = b_act
            # The master energy balance counts what the damping dissipates, B_act v_m^2 (eq 29).
            ms[MS_E_BACT] += b_act * v_m * v_m * dt
            p_post = p_obs + b_act * v_m * v_m
            c += b_act
        else:
            p_post = p_obs
        ms[MS_P] = p_post
        ms[MS_E] += p_post * dt
    return f0, c, k


@jitable
def slave_step(arch, p, ss, rx, tdot1, x_s, v_s, f_env, tx):
    """slave_step_env for a slave that only measures its contact force f_env [N] (a real driver)."""
    return slave_step_env(arch, p, ss, rx, tdot1, x_s, v_s, f_env, 0.0, 0.0, tx)


@jitable
def slave_step_env(arch, p, ss, rx, tdot1, x_s, v_s, env_f0, env_c, env_k, tx):
    """One period of the slave half. Returns the slave actuator command (f0, c, k).

    ss: slave state (in/out), rx: payload of the newest accepted forward packet, tdot1: estimated
    forward delay rate, x_s/v_s: measured slave position/velocity, tx: backward payload (out).
    The environment's reaction over the period is f_e = env_f0 + env_c v' + env_k x' (the slave
    applies f_e, is pushed by -f_e): a simulated slave knows its contact impedance
    (blocks/environment.wall_terms); a real one passes its force-sensor reading as env_f0 and 0, 0.

    The coupling gains act on the slave's own state and are rendered over the period
    (blocks/device.py); with the device model (blocks/device.impedance_response) the half knows the
    force it will actually apply, f = rho f0 + f_free, so what it observes, what its PC limits and
    what it sends back is the port force, not a sampled estimate that the servo never applies.
    """
    dt = p[P_DT]
    lam = p[P_LAMBDA]
    b = p[P_WAVE_B] if arch == ARCH_WAVE else p[P_OBS_B]
    kc = p[P_K_COUPLE]
    bc = p[P_B_COUPLE]
    c = p[P_S_LOC_B]
    k = p[P_S_LOC_K]
    ss[SS_BETA] = NAN
    ss[SS_WAVE] = NAN
    tx[BW_X] = x_s
    tx[BW_V] = v_s
    tx[BW_WAVE] = 0.0
    tx[BW_ENERGY] = 0.0

    m_s = p[P_S_MASS]
    visc = p[P_S_VISC]
    f_max = p[P_S_FMAX]
    if arch == ARCH_DIRECT:
        x_d = rx[FW_X]
        v_d = rx[FW_V]
        rho, f_free = impedance_response(x_s, v_s, m_s, visc, c + bc, k + kc, -env_f0, dt, env_c, env_k)
        f = saturate(rho * (kc * x_d + bc * v_d) + f_free, f_max)
        ss[SS_X_SD] = x_d
        ss[SS_R_SD] = v_d
        ss[SS_R_SM] = v_d
        ss[SS_P_OBS] = f * v_d
        ss[SS_P] = f * v_d
        ss[SS_E] = NAN
        ss[SS_E_OBS] = NAN
        f0 = kc * x_d + bc * v_d
        c += bc
        k += kc
    elif arch == ARCH_WAVE:
        # PD on the integrated desired position x_sd + dt v_cmd, rendered over the period:
        # f0 = (kc dt + bc) v_cmd + kc x_sd, so the port force is f = gain v_cmd + offset,
        # solved together with the wave equation (admittance causality).
        rho, f_free = impedance_response(x_s, v_s, m_s, visc, c + bc, k + kc, -env_f0, dt, env_c, env_k)
        gain = rho * (kc * dt + bc)
        offset = rho * kc * ss[SS_X_SD] + f_free
        v_cmd, f, w_s = wave_slave(rx[FW_WAVE], gain, offset, b)
        if f != saturate(f, f_max):
            # A saturated slave: the force is fixed, the wave equation then gives the velocity.
            f = saturate(f, f_max)
            v_cmd, w_s = wave_slave_at_force(rx[FW_WAVE], f, b)
        tx[BW_WAVE] = w_s
        ss[SS_WAVE] = w_s
        ss[SS_R_SD] = v_cmd
        ss[SS_P_OBS] = f * v_cmd
        ss[SS_P] = f * v_cmd
        ss[SS_E] += f * v_cmd * dt  # energy taken out of the channel
        ss[SS_E_OBS] = ss[SS_E]
        ss[SS_X_SD] += dt * v_cmd
        ss[SS_R_SM] = v_cmd
        f0 = kc * ss[SS_X_SD] + bc * v_cmd
        c += bc
        k += kc
    elif arch == ARCH_TDPA:
        # PD on the desired state reached so far (x_sd, last commanded velocity), rendered over the
        # period; its force f is this period's port force, and the PC then limits the velocity
        # that the channel delivers, which is integrated into x_sd for the next period.
        v_prev = ss[SS_R_SM]
        rho, f_free = impedance_response(x_s, v_s, m_s, visc, c + bc, k + kc, -env_f0, dt, env_c, env_k)
        f = saturate(rho * (kc * ss[SS_X_SD] + bc * v_prev) + f_free, f_max)
        v_sd = rx[FW_V]
        e_avail = p[P_E0] + rx[FW_ENERGY] - ss[SS_E_OUT]
        v_cmd = tdpa_slave_pc(f, v_sd, e_avail, dt, p[P_F_EPS])
        ss[SS_R_SD] = v_sd
        ss[SS_BETA] = (v_cmd - v_sd) / f if abs(f) > p[P_F_EPS] else 0.0
        ss[SS_P_OBS] = f * v_sd
        ss[SS_P] = f * v_cmd
        # Energy flowing out of the channel here is positive f v; into it, negative.
        ss[SS_E_IN], ss[SS_E_OUT] = split_energy(ss[SS_E_IN], ss[SS_E_OUT], -f * v_cmd, dt)
        tx[BW_ENERGY] = ss[SS_E_IN]
        ss[SS_E] = p[P_E0] + rx[FW_ENERGY] - ss[SS_E_OUT]
        ss[SS_E_OBS] = ss[SS_E]
        f0 = kc * ss[SS_X_SD] + bc * v_prev
        ss[SS_X_SD] += dt * v_cmd
        ss[SS_R_SM] = v_cmd
        c += bc
        k += kc
    else:
        # Eq 25: f_s = K_pr (r_sm - r_s), r_s = v_s + lambda x_s, rendered over the period:
        # f0 = K_pr r_sm, c = K_pr, k = K_pr lambda, so f_s = kappa r_sm + f_free.
        kpr = p[P_K_PR]
        r_sd = rx[FW_R]
        rho, f_free = impedance_response(x_s, v_s, m_s, visc, c + kpr, k + kpr * lam, -env_f0, dt, env_c, env_k)
        kappa = rho * kpr
        f_nom = kappa * r_sd + f_free
        if arch == ARCH_RPASS:
            f = saturate(f_nom, f_max)
            beta = 0.0
            p_obs = power_observer_slave(f, r_sd, tdot1, b)
            ss[SS_P] = p_obs
        else:
            f, beta, p_obs = slave_admittance_pc(f_nom, r_sd, kappa, tdot1, b, p[P_F_EPS])
            if f != saturate(f, f_max):
                # Saturated: the force no longer depends on r_sm; eq 32 books the deficit at it.
                f = saturate(f, f_max)
                p_obs = power_observer_slave(f, r_sd, tdot1, b)
                beta = p_obs / (f * f) if p_obs < 0.0 else 0.0
            ss[SS_BETA] = beta
            # After the PC: the observer plus what the PC dissipated, -beta f^2 (= 0 when acting).
            ss[SS_P] = p_obs - beta * f * f
        r_sm = r_sd + beta * f  # eq 31
        if f == 0.0 and f_nom != 0.0:
            r_sm = -f_free / kappa  # port opened by the PC: the command that renders zero force
        ss[SS_P_OBS] = p_obs
        ss[SS_E_OBS] += p_obs * dt
        ss[SS_E] += ss[SS_P] * dt
        ss[SS_R_SD] = r_sd
        ss[SS_R_SM] = r_sm
        ss[SS_X_SD] = NAN
        f0 = kpr * r_sm
        c += kpr
        k += kpr * lam
    ss[SS_F] = f
    tx[BW_F] = f
    return f0, c, k
