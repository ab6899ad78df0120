"""Energy-based two-port TDPA (Ryu, Hannaford, Artigas; the paper's section II-A, [11]-[14]).

Passivity observers at both ports keep running energies E_in/E_out and exchange E_in; the master
has an impedance PC (extra damping alpha on v_m), the slave an admittance PC (it limits the
velocity the channel delivers). The channel sends velocity, so positions drift
(docs/tdpa-drift.md). `passivity = energy`: the observed energies E_m, E_s stay >= 0.
"""

from ..blocks.device import port_response, saturate
from ..blocks.observers import split_energy
from ..blocks.passivity import master_pc_bound, tdpa_master_pc, tdpa_slave_pc
from ..core.jit import jitable
from ..core.layout import D_FMAX, D_LOC_B, D_LOC_K
from ..core.schema import Block, Field
from .base import Controller, master_damping_cap

PARAMS = Block(
    "tdpa",
    Field("k_couple", "N/m", "slave PD stiffness", source="gains.coupling_stiffness_N_per_m"),
    Field("b_couple", "N s/m", "slave PD damping", source="gains.coupling_damping_Ns_per_m"),
    Field("lam", "1/s", "lambda of the logged r_m = v_m + lambda x_m", source="gains.lambda_per_s"),
    Field("e0", "J", "initial energy credited to each port's observer, E_i of eq 1",
          source="gains.tdpa_initial_energy_J"),
    Field("alpha_max", "N s/m", "bound on the master PC gain", source="gains.alpha_max_Ns_per_m"),
    Field("v_eps", "m/s", "|v| below which the master PC does not divide by it",
          source="gains.velocity_eps_m_per_s"),
    Field("f_eps", "N", "|f| below which the slave PC does not divide by it", source="gains.force_eps_N"),
    Field("alpha_cap", "N s/m", "largest total master damping B + alpha the actuator may render "
          "(controllers/base.master_damping_cap)", source="derived"),
)
K_COUPLE, B_COUPLE, LAM, E0, ALPHA_MAX, V_EPS, F_EPS, ALPHA_CAP = PARAMS.offsets(*PARAMS.names)

MASTER_STATE = Block(
    "tdpa-master",
    Field("r", "m/s", "r_m = v_m + lambda x_m from the measured state"),
    Field("e_in", "J", "energy that entered the channel at the master port"),
    Field("e_out", "J", "energy that left the channel at the master port"),
    Field("e", "J", "energy the master port may still release, E_0 + E_in,slave - E_out,master"),
    Field("alpha", "N s/m", "impedance-PC gain"),
    Field("p_obs", "W", "port power before the PC, f_m v_m"),
    Field("p", "W", "port power after the PC, (f_m + alpha v_m) v_m"),
)
M_R, M_E_IN, M_E_OUT, M_E, M_ALPHA, M_P_OBS, M_P = MASTER_STATE.offsets(*MASTER_STATE.names)

SLAVE_STATE = Block(
    "tdpa-slave",
    Field("v_sd", "m/s", "master velocity received"),
    Field("v_cmd", "m/s", "velocity after the admittance PC"),
    Field("x_sd", "m", "desired position, the integrated v_cmd"),
    Field("e_in", "J", "energy that entered the channel at the slave port"),
    Field("e_out", "J", "energy that left the channel at the slave port"),
    Field("e", "J", "energy the slave port may still take, E_0 + E_in,master - E_out,slave"),
    Field("beta", "m/(N s)", "admittance-PC gain, (v_cmd - v_sd)/f"),
    Field("p_obs", "W", "port power before the PC, f v_sd"),
    Field("p", "W", "port power after the PC, f v_cmd"),
    Field("f", "N", "force rendered on the slave this period"),
)
(S_V_SD, S_V_CMD, S_X_SD, S_E_IN, S_E_OUT, S_E, S_BETA, S_P_OBS, S_P,
 S_F) = SLAVE_STATE.offsets(*SLAVE_STATE.names)

FORWARD = Block("tdpa-forward", Field("v", "m/s", "master velocity"),
                Field("e_in", "J", "running energy E_in at the master port"))
FW_V, FW_E_IN = FORWARD.offsets("v", "e_in")
BACKWARD = Block("tdpa-backward", Field("f", "N", "slave coupling force"),
                 Field("e_in", "J", "running energy E_in at the slave port"))
BW_F, BW_E_IN = BACKWARD.offsets("f", "e_in")


@jitable
def master_step(dt, pc, dev, st, rx, tdot, x, v, tx):
    """Master half: observer on f_m v_m, impedance PC alpha so the outflow never exceeds E_avail."""
    f_m = rx[BW_F]
    st[M_R] = v + pc[LAM] * x
    tx[FW_V] = v
    e_avail = pc[E0] + rx[BW_E_IN] - st[M_E_OUT]
    alpha = tdpa_master_pc(f_m, v, e_avail, dt, pc[V_EPS], master_pc_bound(pc[ALPHA_MAX], pc[ALPHA_CAP], dev[D_LOC_B]))
    p_post = (f_m + alpha * v) * v
    st[M_E_IN], st[M_E_OUT] = split_energy(st[M_E_IN], st[M_E_OUT], p_post, dt)
    tx[FW_E_IN] = st[M_E_IN]
    st[M_ALPHA] = alpha
    st[M_P_OBS] = f_m * v
    st[M_P] = p_post
    st[M_E] = pc[E0] + rx[BW_E_IN] - st[M_E_OUT]
    return -f_m, dev[D_LOC_B] + alpha, dev[D_LOC_K]


@jitable
def slave_step(dt, pc, dev, st, rx, tdot, x, v, env_f0, env_c, env_k, tx):
    """Slave half: PD on the desired state reached so far (x_sd, last v_cmd), rendered over the
    period; its force f is this period's port force, and the PC then limits the velocity the
    channel delivers, which is integrated into x_sd for the next period."""
    kc = pc[K_COUPLE]
    bc = pc[B_COUPLE]
    c = dev[D_LOC_B]
    k = dev[D_LOC_K]
    v_prev = st[S_V_CMD]
    rho, f_free = port_response(dev, x, v, c + bc, k + kc, env_f0, env_c, env_k, dt)
    f = saturate(rho * (kc * st[S_X_SD] + bc * v_prev) + f_free, dev[D_FMAX])
    v_sd = rx[FW_V]
    e_avail = pc[E0] + rx[FW_E_IN] - st[S_E_OUT]
    v_cmd = tdpa_slave_pc(f, v_sd, e_avail, dt, pc[F_EPS])
    st[S_V_SD] = v_sd
    st[S_BETA] = (v_cmd - v_sd) / f if abs(f) > pc[F_EPS] else 0.0
    st[S_P_OBS] = f * v_sd
    st[S_P] = f * v_cmd
    # Energy flowing out of the channel here is positive f v; into it, negative.
    st[S_E_IN], st[S_E_OUT] = split_energy(st[S_E_IN], st[S_E_OUT], -f * v_cmd, dt)
    tx[BW_E_IN] = st[S_E_IN]
    tx[BW_F] = f
    st[S_E] = pc[E0] + rx[FW_E_IN] - st[S_E_OUT]
    f0 = kc * st[S_X_SD] + bc * v_prev
    st[S_X_SD] += dt * v_cmd
    st[S_V_CMD] = v_cmd
    st[S_F] = f
    return f0, c + bc, k + kc


def derive(sc) -> dict:
    """The derived parameter: the master PC's damping cap under sampled rendering."""
    return {"alpha_cap": master_damping_cap(sc)}


CONTROLLER = Controller(
    name="tdpa",
    summary="Energy-based two-port TDPA: POs at both ports, impedance PC at the master, admittance PC "
            "at the slave; velocity sent, so position drifts.",
    paper="sec. II-A, [11]-[14]",
    transmits="v_m, E_in / f_s, E_in",
    rank=2,
    params=PARAMS,
    master_state=MASTER_STATE,
    slave_state=SLAVE_STATE,
    forward=FORWARD,
    backward=BACKWARD,
    master_signals={"P_m": "p", "E_m": "e", "alpha": "alpha", "r_m": "r", "P_m_obs": "p_obs",
                    "E_m_obs": "e", "P_ch_m": "p_obs"},
    slave_signals={"P_s": "p", "E_s": "e", "beta": "beta", "r_sd": "v_sd", "r_sm": "v_cmd",
                   "x_sd": "x_sd", "P_s_obs": "p_obs", "E_s_obs": "e", "P_ch_s": "p_obs"},
    passivity="energy",
    master_step=master_step,
    slave_step=slave_step,
    derive=derive,
)
