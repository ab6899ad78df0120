"""Direct coupling: slave PD on the delayed master position/velocity, force reflected.

No passivity measure; the baseline every passivity method is compared with. The slave PD gains act
on the slave's own state and are rendered over the period; with the plant's port model the half
knows the force it renders (blocks/device.port_response), and sends that force back.
"""

from ..blocks.device import port_response, saturate
from ..core.jit import jitable
from ..core.layout import D_FMAX, D_LOC_B, D_LOC_K
from ..core.schema import Block, Field
from .base import Controller

PARAMS = Block(
    "direct",
    Field("k_couple", "N/m", "slave PD stiffness", source="gains.coupling_stiffness_N_per_m"),
    Field("b_couple", "N s/m", "slave PD damping", source="gains.coupling_damping_Ns_per_m"),
    Field("lam", "1/s", "lambda of the logged r_m = v_m + lambda x_m", source="gains.lambda_per_s"),
)
K_COUPLE, B_COUPLE, LAM = PARAMS.offsets(*PARAMS.names)

MASTER_STATE = Block(
    "direct-master",
    Field("r", "m/s", "r_m = v_m + lambda x_m from the measured state"),
    Field("p_obs", "W", "port power f_m v_m"),
    Field("p", "W", "port power f_m v_m (no PC)"),
)
M_R, M_P_OBS, M_P = MASTER_STATE.offsets(*MASTER_STATE.names)

SLAVE_STATE = Block(
    "direct-slave",
    Field("x_d", "m", "master position received"),
    Field("v_d", "m/s", "master velocity received"),
    Field("p_obs", "W", "slave port power f v_d"),
    Field("f", "N", "force rendered on the slave this period"),
)
S_X_D, S_V_D, S_P_OBS, S_F = SLAVE_STATE.offsets(*SLAVE_STATE.names)

FORWARD = Block("direct-forward", Field("x", "m", "master position"), Field("v", "m/s", "master velocity"))
FW_X, FW_V = FORWARD.offsets("x", "v")
BACKWARD = Block("direct-backward", Field("f", "N", "slave coupling force"))
BW_F = BACKWARD.offset("f")


@jitable
def master_step(dt, pc, dev, st, rx, tdot, x, v, tx):
    """Master half: render the received slave force, send (x_m, v_m)."""
    f_m = rx[BW_F]
    st[M_R] = v + pc[LAM] * x
    tx[FW_X] = x
    tx[FW_V] = v
    st[M_P_OBS] = f_m * v
    st[M_P] = f_m * v
    return -f_m, dev[D_LOC_B], dev[D_LOC_K]


@jitable
def slave_step(dt, pc, dev, st, rx, tdot, x, v, env_f0, env_c, env_k, tx):
    """Slave half: PD towards the received (x_m, v_m), f0 = kc x_d + bc v_d, gains on the slave."""
    kc = pc[K_COUPLE]
    bc = pc[B_COUPLE]
    c = dev[D_LOC_B]
    k = dev[D_LOC_K]
    x_d = rx[FW_X]
    v_d = rx[FW_V]
    rho, f_free = port_response(dev, x, v, c + bc, k + kc, env_f0, env_c, env_k, dt)
    f = saturate(rho * (kc * x_d + bc * v_d) + f_free, dev[D_FMAX])
    st[S_X_D] = x_d
    st[S_V_D] = v_d
    st[S_P_OBS] = f * v_d
    st[S_F] = f
    tx[BW_F] = f
    return kc * x_d + bc * v_d, c + bc, k + kc


CONTROLLER = Controller(
    name="direct",
    summary="Slave PD on the delayed master position/velocity, force reflected; no passivity measure.",
    paper="baseline",
    transmits="x_m, v_m / f_s",
    rank=0,
    params=PARAMS,
    master_state=MASTER_STATE,
    slave_state=SLAVE_STATE,
    forward=FORWARD,
    backward=BACKWARD,
    master_signals={"P_m": "p", "r_m": "r", "P_m_obs": "p_obs", "P_ch_m": "p_obs"},
    slave_signals={"P_s": "p_obs", "r_sd": "v_d", "r_sm": "v_d", "x_sd": "x_d", "P_s_obs": "p_obs", "P_ch_s": "p_obs"},
    passivity="none",
    master_step=master_step,
    slave_step=slave_step,
)
