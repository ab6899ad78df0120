"""Wave variables (Niemeyer-Slotine, the paper's eq 5 and 9) with impedance b.

The master renders the wave force from its sampled velocity (impedance causality); the slave
decodes a desired velocity from the forward wave together with its PD force (admittance
causality), integrates it into a desired position and renders a PD on it over the period.
The channel stores exactly the energy in transit (eq 15), which is what `passivity = channel-energy`
checks: E_m - E_s >= 0.
"""

from ..blocks.device import port_response, saturate
from ..blocks.wave import wave_master, wave_slave, wave_slave_at_force
from ..core.jit import jitable
from ..core.layout import D_FMAX, D_LOC_B, D_LOC_K
from ..core.schema import Block, Field
from .base import Controller

PARAMS = Block(
    "wave",
    Field("k_couple", "N/m", "slave PD stiffness", source="gains.coupling_stiffness_N_per_m"),
    Field("b_couple", "N s/m", "slave PD damping", source="gains.coupling_damping_Ns_per_m"),
    Field("lam", "1/s", "lambda of the logged r_m = v_m + lambda x_m", source="gains.lambda_per_s"),
    Field("b", "N s/m", "wave impedance b", source="gains.wave_impedance_Ns_per_m"),
)
K_COUPLE, B_COUPLE, LAM, B = PARAMS.offsets(*PARAMS.names)

MASTER_STATE = Block(
    "wave-master",
    Field("r", "m/s", "r_m = v_m + lambda x_m from the measured state"),
    Field("p", "W", "power into the channel F_m v_m"),
    Field("e", "J", "energy put into the channel, sum F_m v_m dt"),
    Field("u", "sqrt(W)", "forward wave sent"),
)
M_R, M_P, M_E, M_U = MASTER_STATE.offsets(*MASTER_STATE.names)

SLAVE_STATE = Block(
    "wave-slave",
    Field("v_cmd", "m/s", "desired velocity decoded from the wave"),
    Field("x_sd", "m", "desired position, the integrated v_cmd"),
    Field("p", "W", "power out of the channel F_s v_cmd"),
    Field("e", "J", "energy taken out of the channel, sum F_s v_cmd dt"),
    Field("w", "sqrt(W)", "backward wave sent"),
    Field("f", "N", "force rendered on the slave this period"),
)
S_V_CMD, S_X_SD, S_P, S_E, S_W, S_F = SLAVE_STATE.offsets(*SLAVE_STATE.names)

FORWARD = Block("wave-forward", Field("u", "sqrt(W)", "forward wave u = (b v_m + F_m)/sqrt(2b)"))
FW_U = FORWARD.offset("u")
BACKWARD = Block("wave-backward", Field("w", "sqrt(W)", "backward wave w = (b v_sd - F_s)/sqrt(2b)"),
                 Field("f", "N", "slave coupling force (the watchdog fades it; the master uses the wave)"))
BW_W, BW_F = BACKWARD.offsets("w", "f")


@jitable
def master_step(dt, pc, dev, st, rx, tdot, x, v, tx):
    """Master half: F_m = b v_m - sqrt(2b) w from the sampled velocity (a digital master: dt b / m
    bounds the b it can render, about 20 N s/m for 10 g at 1 kHz)."""
    st[M_R] = v + pc[LAM] * x
    f_wave, u_m = wave_master(v, rx[BW_W], pc[B])
    tx[FW_U] = u_m
    st[M_U] = u_m
    st[M_P] = f_wave * v
    st[M_E] += f_wave * v * dt
    return -f_wave, dev[D_LOC_B], dev[D_LOC_K]


@jitable
def slave_step(dt, pc, dev, st, rx, tdot, x, v, env_f0, env_c, env_k, tx):
    """Slave half: PD on x_sd + dt v_cmd rendered over the period, f0 = (kc dt + bc) v_cmd + kc x_sd,
    so the port force is f = gain v_cmd + offset, solved together with the wave equation."""
    kc = pc[K_COUPLE]
    bc = pc[B_COUPLE]
    b = pc[B]
    c = dev[D_LOC_B]
    k = dev[D_LOC_K]
    f_max = dev[D_FMAX]
    rho, f_free = port_response(dev, x, v, c + bc, k + kc, env_f0, env_c, env_k, dt)
    gain = rho * (kc * dt + bc)
    offset = rho * kc * st[S_X_SD] + f_free
    v_cmd, f, w_s = wave_slave(rx[FW_U], gain, offset, b)
    if f != saturate(f, f_max):
        # A saturated slave: the force is fixed, the wave equation then gives the velocity.
        f = saturate(f, f_max)
        v_cmd, w_s = wave_slave_at_force(rx[FW_U], f, b)
    tx[BW_W] = w_s
    tx[BW_F] = f
    st[S_W] = w_s
    st[S_V_CMD] = v_cmd
    st[S_P] = f * v_cmd
    st[S_E] += f * v_cmd * dt
    st[S_X_SD] += dt * v_cmd
    st[S_F] = f
    return kc * st[S_X_SD] + bc * v_cmd, c + bc, k + kc


CONTROLLER = Controller(
    name="wave",
    summary="Niemeyer-Slotine wave variables with impedance b; slave PD on the integrated wave velocity.",
    paper="eq 5, 9",
    transmits="wave variables u, w",
    rank=1,
    params=PARAMS,
    master_state=MASTER_STATE,
    slave_state=SLAVE_STATE,
    forward=FORWARD,
    backward=BACKWARD,
    master_signals={"P_m": "p", "E_m": "e", "r_m": "r", "P_m_obs": "p", "E_m_obs": "e", "wave_u": "u",
                    "P_ch_m": "p"},
    slave_signals={"P_s": "p", "E_s": "e", "r_sd": "v_cmd", "r_sm": "v_cmd", "x_sd": "x_sd",
                   "P_s_obs": "p", "E_s_obs": "e", "wave_v": "w", "P_ch_s": "p"},
    passivity="channel-energy",
    master_step=master_step,
    slave_step=slave_step,
)
