"""Energy-based two-port TDPA (Ryu, Hannaford, Artigas; the paper's section II-A, [11]-[14]).

Passivity observers at both ports keep running energies E_in/E_out and exchange E_in; the master
has an impedance PC (extra damping alpha on v_m), the slave an admittance PC (it limits the
velocity the channel delivers). The channel sends velocity, so positions drift
(docs/tdpa-drift.md). `passivity = energy`: the observed energies E_m, E_s stay >= 0.
"""

from ..blocks.device import largest_local_damping, port_response, saturate
from ..blocks.observers import split_energy
import math

from ..blocks.passivity import master_pc_bound, tdpa_master_pc, tdpa_slave_pc, tdpa_slave_pc_along
from ..core.jit import jitable
from ..core.layout import D_FMAX, D_LOC_B, D_LOC_K, DEVICE_STRIDE, MAX_DOF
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
    alpha = tdpa_master_pc(f_m * v, v * v, e_avail, dt, pc[V_EPS], master_pc_bound(pc[ALPHA_MAX], pc[ALPHA_CAP], dev[D_LOC_B]))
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


# --- vector mode (passivity.mode = "vector"; docs/ndof.md) ---------------------------------------
# One observer per port on the dot products over the axes: E_in/E_out of f . v, one master PC gain
# alpha (damping along the velocity, isotropic: alpha on every axis, off below the velocity floor
# |v| < v_eps) and one slave PC acting along the force direction (the desired velocity's part along
# f / |f| is replaced by what the available energy allows, its part across the force is kept).
AXES = (MAX_DOF,)
V_MASTER_STATE = Block(
    "tdpa-vector-master",
    Field("r", "m/s", "r_m = v_m + lambda x_m from the measured state", shape=AXES),
    *(f for f in MASTER_STATE.fields if f.name != "r"),
)
VM_R, VM_E_IN, VM_E_OUT, VM_E, VM_ALPHA, VM_P_OBS, VM_P = V_MASTER_STATE.offsets(*V_MASTER_STATE.names)
V_SLAVE_STATE = Block(
    "tdpa-vector-slave",
    Field("v_sd", "m/s", "master velocity received", shape=AXES),
    Field("v_cmd", "m/s", "velocity after the admittance PC", shape=AXES),
    Field("x_sd", "m", "desired position, the integrated v_cmd", shape=AXES),
    Field("f", "N", "force rendered on the slave this period", shape=AXES),
    Field("e_in", "J", "energy that entered the channel at the slave port"),
    Field("e_out", "J", "energy that left the channel at the slave port"),
    Field("e", "J", "energy the slave port may still take, E_0 + E_in,master - E_out,slave"),
    Field("beta", "m/(N s)", "admittance-PC gain: v_cmd = v_sd + beta f"),
    Field("p_obs", "W", "port power before the PC, f . v_sd"),
    Field("p", "W", "port power after the PC, f . v_cmd"),
)
(VS_V_SD, VS_V_CMD, VS_X_SD, VS_F, VS_E_IN, VS_E_OUT, VS_E, VS_BETA, VS_P_OBS,
 VS_P) = V_SLAVE_STATE.offsets(*V_SLAVE_STATE.names)
V_FORWARD = Block("tdpa-vector-forward", Field("v", "m/s", "master velocity", shape=AXES),
                  Field("e_in", "J", "running energy E_in at the master port"))
VFW_V, VFW_E_IN = V_FORWARD.offsets("v", "e_in")
V_BACKWARD = Block("tdpa-vector-backward", Field("f", "N", "slave coupling force", shape=AXES),
                   Field("e_in", "J", "running energy E_in at the slave port"))
VBW_F, VBW_E_IN = V_BACKWARD.offsets("f", "e_in")


@jitable
def vector_master_step(dt, pc, devs, st, rx, tdot, nd, x, v, tx, cmd):
    """Master half, one port: the observer on f_m . v_m, the impedance PC alpha on |v_m|^2."""
    fv = 0.0
    vv = 0.0
    for i in range(nd):
        fv += rx[VBW_F + i] * v[i]
        vv += v[i] * v[i]
        st[VM_R + i] = v[i] + pc[LAM] * x[i]
        tx[VFW_V + i] = v[i]
    e_avail = pc[E0] + rx[VBW_E_IN] - st[VM_E_OUT]
    b_loc = largest_local_damping(devs, nd)  # one alpha on every axis: room above the largest B_i
    alpha = tdpa_master_pc(fv, vv, e_avail, dt, pc[V_EPS], master_pc_bound(pc[ALPHA_MAX], pc[ALPHA_CAP], b_loc))
    p_post = 0.0
    for i in range(nd):
        p_post += (rx[VBW_F + i] + alpha * v[i]) * v[i]
    st[VM_E_IN], st[VM_E_OUT] = split_energy(st[VM_E_IN], st[VM_E_OUT], p_post, dt)
    tx[VFW_E_IN] = st[VM_E_IN]
    st[VM_ALPHA] = alpha
    st[VM_P_OBS] = fv
    st[VM_P] = p_post
    st[VM_E] = pc[E0] + rx[VBW_E_IN] - st[VM_E_OUT]
    for i in range(nd):
        o = i * DEVICE_STRIDE
        cmd[0, i] = -rx[VBW_F + i]
        cmd[1, i] = devs[o + D_LOC_B] + alpha
        cmd[2, i] = devs[o + D_LOC_K]


@jitable
def vector_slave_step(dt, pc, devs, st, rx, tdot, nd, x, v, e, tx, cmd):
    """Slave half, one port: the PD of slave_step on each axis, then one admittance PC on
    f . v_sd acting along the force direction."""
    kc = pc[K_COUPLE]
    bc = pc[B_COUPLE]
    fv = 0.0
    ff = 0.0
    for i in range(nd):
        dev = devs[i * DEVICE_STRIDE:(i + 1) * DEVICE_STRIDE]
        c = dev[D_LOC_B]
        k = dev[D_LOC_K]
        rho, f_free = port_response(dev, x[i], v[i], c + bc, k + kc, e[0, i], e[1, i], e[2, i], dt)
        f = saturate(rho * (kc * st[VS_X_SD + i] + bc * st[VS_V_CMD + i]) + f_free, dev[D_FMAX])
        st[VS_F + i] = f
        v_sd = rx[VFW_V + i]
        st[VS_V_SD + i] = v_sd
        fv += f * v_sd
        ff += f * f
    e_avail = pc[E0] + rx[VFW_E_IN] - st[VS_E_OUT]
    active, u = tdpa_slave_pc_along(fv, ff, e_avail, dt, pc[F_EPS])
    f_norm = math.sqrt(ff)
    along = 0.0  # v_sd . f / |f|, summed over the unit vector's components (exact along one axis)
    if active:
        for i in range(nd):
            along += (st[VS_F + i] / f_norm) * st[VS_V_SD + i]
    p_cmd = 0.0
    for i in range(nd):
        f = st[VS_F + i]
        v_sd = st[VS_V_SD + i]
        # the part of v_sd across the force, plus u along it
        v_cmd = (v_sd - (f / f_norm) * along) + (f / f_norm) * u if active else v_sd
        o = i * DEVICE_STRIDE
        cmd[0, i] = kc * st[VS_X_SD + i] + bc * st[VS_V_CMD + i]
        cmd[1, i] = devs[o + D_LOC_B] + bc
        cmd[2, i] = devs[o + D_LOC_K] + kc
        st[VS_X_SD + i] += dt * v_cmd
        st[VS_V_CMD + i] = v_cmd
        p_cmd += f * v_cmd
        tx[VBW_F + i] = f
    st[VS_BETA] = (u - along) / f_norm if active else 0.0
    st[VS_P_OBS] = fv
    st[VS_P] = p_cmd
    # Energy flowing out of the channel here is positive f . v; into it, negative.
    st[VS_E_IN], st[VS_E_OUT] = split_energy(st[VS_E_IN], st[VS_E_OUT], -p_cmd, dt)
    tx[VBW_E_IN] = st[VS_E_IN]
    st[VS_E] = pc[E0] + rx[VFW_E_IN] - st[VS_E_OUT]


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
    # passivity.mode = "vector": one observer and PC per port (docs/ndof.md)
).with_vector(master_state=V_MASTER_STATE, slave_state=V_SLAVE_STATE, forward=V_FORWARD, backward=V_BACKWARD,
              master_step=vector_master_step, slave_step=vector_slave_step)
