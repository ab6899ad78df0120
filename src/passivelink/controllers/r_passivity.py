"""The r-passivity controller (the paper's eq 21-25), and the pieces its family shares.

The channel carries r = v + lambda x (eq 21) instead of velocity; the slave renders the
r-controller f_s = K_pr (r_sm - r_s), r_s = v_s + lambda x_s (eq 25), over the period. The power
observers (eq 26-28) run on (f_m, r_m) and (f_s, r_sd) and are logged, but this controller has no
PC: it relies on the devices being r-passive (b + B >= lambda m). power_pc.py and proposed.py add
passivity controllers to the same halves.
"""

from ..blocks.device import port_response, saturate
from ..blocks.observers import power_observer_master, power_observer_slave
from ..blocks.passivity import slave_admittance_pc, slave_admittance_scale
from ..core.jit import jitable
from ..core.layout import D_FMAX, D_LOC_B, D_LOC_K, DEVICE_STRIDE, MAX_DOF
from ..core.schema import Block, Field
from .base import Controller

PARAMS = Block(
    "r-passivity",
    Field("k_pr", "N s/m", "r-controller gain K_pr, eq 25", source="gains.k_pr_Ns_per_m"),
    Field("lam", "1/s", "lambda of r = v + lambda x, eq 21", source="gains.lambda_per_s"),
    Field("b_obs", "N s/m", "b of the power observers, eq 27-28", source="gains.observer_impedance_Ns_per_m"),
    Field("f_eps", "N", "|f| below which the slave PC does not divide by f", source="gains.force_eps_N"),
)
K_PR, LAM, B_OBS, F_EPS = PARAMS.offsets(*PARAMS.names)

MASTER_STATE = Block(
    "r-passivity-master",
    Field("r", "m/s", "r_m = v_m + lambda x_m from the measured state"),
    Field("p_obs", "W", "observer power P_m^o, eq 27"),
    Field("e_obs", "J", "integral of P_m^o"),
    Field("p", "W", "observer power after the PC (plus what the PC dissipates)"),
    Field("e", "J", "integral of p"),
    Field("p_ch", "W", "power into the channel at the master port, f_m r_m"),
)
M_R, M_P_OBS, M_E_OBS, M_P, M_E, M_P_CH = MASTER_STATE.offsets(*MASTER_STATE.names)

SLAVE_STATE = Block(
    "r-passivity-slave",
    Field("r_sd", "m/s", "r_m received"),
    Field("r_sm", "m/s", "r after the slave PC, eq 31"),
    Field("beta", "m/(N s)", "slave PC gain, eq 32"),
    Field("p_obs", "W", "observer power P_s^o, eq 28"),
    Field("e_obs", "J", "integral of P_s^o"),
    Field("p", "W", "P_s^o after the PC"),
    Field("e", "J", "integral of p"),
    Field("f", "N", "force rendered on the slave this period"),
    Field("p_ch", "W", "power out of the channel at the slave port, f_s r_sd"),
)
S_R_SD, S_R_SM, S_BETA, S_P_OBS, S_E_OBS, S_P, S_E, S_F, S_P_CH = SLAVE_STATE.offsets(*SLAVE_STATE.names)

FORWARD = Block("r-forward", Field("r", "m/s", "r_m = v_m + lambda x_m"))
FW_R = FORWARD.offset("r")
BACKWARD = Block("r-backward", Field("f", "N", "slave coupling force"))
BW_F = BACKWARD.offset("f")

MASTER_SIGNALS = {"P_m": "p", "E_m": "e", "r_m": "r", "P_m_obs": "p_obs", "E_m_obs": "e_obs", "P_ch_m": "p_ch"}
SLAVE_SIGNALS = {"P_s": "p", "E_s": "e", "r_sd": "r_sd", "r_sm": "r_sm", "P_s_obs": "p_obs", "E_s_obs": "e_obs",
                 "P_ch_s": "p_ch"}


@jitable
def master_observe(dt, pc, st, rx, tdot, x, v, tx):
    """Send r_m and run the eq 27 observer on (f_m, r_m). Returns (f_m, r_m, P_m^o)."""
    f_m = rx[BW_F]
    r_m = v + pc[LAM] * x
    tx[FW_R] = r_m
    st[M_R] = r_m
    st[M_P_CH] = f_m * r_m
    p_obs = power_observer_master(f_m, r_m, tdot, pc[B_OBS])
    st[M_P_OBS] = p_obs
    st[M_E_OBS] += p_obs * dt
    return f_m, r_m, p_obs


@jitable
def master_book(dt, st, p_post):
    """Book the port power after the PC (observer plus what the PC dissipates)."""
    st[M_P] = p_post
    st[M_E] += p_post * dt


@jitable
def slave_r_controller(dt, pc, dev, st, rx, tdot, x, v, env_f0, env_c, env_k, tx, with_pc):
    """Eq 25 rendered over the period: f0 = K_pr r_sm, c = K_pr, k = K_pr lambda, so the port force
    is f_s = kappa r_sm + f_free; with_pc adds the eq 31-32 admittance PC on r (solved at the force
    it actually produces, blocks/passivity.slave_admittance_pc)."""
    kpr = pc[K_PR]
    lam = pc[LAM]
    b = pc[B_OBS]
    f_max = dev[D_FMAX]
    c = dev[D_LOC_B]
    k = dev[D_LOC_K]
    r_sd = rx[FW_R]
    rho, f_free = port_response(dev, x, v, c + kpr, k + kpr * lam, env_f0, env_c, env_k, dt)
    kappa = rho * kpr
    f_nom = kappa * r_sd + f_free
    if not with_pc:
        f = saturate(f_nom, f_max)
        beta = 0.0
        p_obs = power_observer_slave(f, r_sd, tdot, b)
        st[S_P] = p_obs
    else:
        f, beta, p_obs = slave_admittance_pc(f_nom, r_sd, kappa, tdot, b, pc[F_EPS])
        if f != saturate(f, f_max):
            # Saturated: the force no longer depends on r_sm; eq 32 books the deficit at it.
            f = saturate(f, f_max)
            p_obs = power_observer_slave(f, r_sd, tdot, b)
            beta = p_obs / (f * f) if p_obs < 0.0 else 0.0
        st[S_BETA] = beta
        # After the PC: the observer plus what the PC dissipated, -beta f^2 (= 0 when acting).
        st[S_P] = p_obs - beta * f * f
    r_sm = r_sd + beta * f  # eq 31
    if f == 0.0 and f_nom != 0.0:
        r_sm = -f_free / kappa  # port opened by the PC: the command that renders zero force
    st[S_P_OBS] = p_obs
    st[S_E_OBS] += p_obs * dt
    st[S_E] += st[S_P] * dt
    st[S_R_SD] = r_sd
    st[S_R_SM] = r_sm
    st[S_F] = f
    st[S_P_CH] = f * r_sd
    tx[BW_F] = f
    return kpr * r_sm, c + kpr, k + kpr * lam


@jitable
def master_step(dt, pc, dev, st, rx, tdot, x, v, tx):
    """Master half: render f_m, send r_m; the observer is logged, no PC."""
    f_m, r_m, p_obs = master_observe(dt, pc, st, rx, tdot, x, v, tx)
    master_book(dt, st, p_obs)
    return -f_m, dev[D_LOC_B], dev[D_LOC_K]


@jitable
def slave_step(dt, pc, dev, st, rx, tdot, x, v, env_f0, env_c, env_k, tx):
    """Slave half: the eq 25 r-controller, no PC."""
    return slave_r_controller(dt, pc, dev, st, rx, tdot, x, v, env_f0, env_c, env_k, tx, False)


@jitable
def slave_step_with_pc(dt, pc, dev, st, rx, tdot, x, v, env_f0, env_c, env_k, tx):
    """Slave half of the PC variants (power-pc, proposed): the eq 25 r-controller with
    the eq 31-32 admittance PC."""
    return slave_r_controller(dt, pc, dev, st, rx, tdot, x, v, env_f0, env_c, env_k, tx, True)


# --- vector mode (passivity.mode = "vector"; docs/ndof.md): the halves of power-pc and proposed --------
# The eq 27/28 observers of a port are quadratic forms in its vectors: the port's power is the sum
# of the per-axis eq 27/28 powers (exactly), one per port. The slave PC (eq 31-32) has one beta
# per port, r_sm = r_sd + beta f_s, dissipating along the force (blocks/passivity.
# slave_admittance_scale); the master PCs (power_pc.py, proposed.py) one gain on the velocity.
AXES = (MAX_DOF,)
V_MASTER_STATE = Block(
    "r-vector-master",
    Field("r", "m/s", "r_m = v_m + lambda x_m from the measured state", shape=AXES),
    *(f for f in MASTER_STATE.fields if f.name != "r"),
)
VM_R, VM_P_OBS, VM_E_OBS, VM_P, VM_E, VM_P_CH = V_MASTER_STATE.offsets(*V_MASTER_STATE.names)
V_SLAVE_STATE = Block(
    "r-vector-slave",
    Field("r_sd", "m/s", "r_m received", shape=AXES),
    Field("r_sm", "m/s", "r after the slave PC, eq 31", shape=AXES),
    Field("f", "N", "force rendered on the slave this period", shape=AXES),
    *(f for f in SLAVE_STATE.fields if f.name not in ("r_sd", "r_sm", "f")),
)
(VS_R_SD, VS_R_SM, VS_F, VS_BETA, VS_P_OBS, VS_E_OBS, VS_P, VS_E,
 VS_P_CH) = V_SLAVE_STATE.offsets(*V_SLAVE_STATE.names)
V_FORWARD = Block("r-vector-forward", Field("r", "m/s", "r_m = v_m + lambda x_m", shape=AXES))
V_BACKWARD = Block("r-vector-backward", Field("f", "N", "slave coupling force", shape=AXES))
VFW_R = V_FORWARD.offset("r")
VBW_F = V_BACKWARD.offset("f")


@jitable
def vector_master_observe(dt, pc, st, rx, tdot, nd, x, v, tx, cmd):
    """Send r_m and run the eq 27 observer of the port (the sum of its axes' eq 27 powers); the
    felt force's part -f_m goes to cmd[0] (the caller adds its PC's gains). Returns (P_m^o [W],
    |v_m|^2 [m^2/s^2])."""
    p_obs = 0.0
    p_ch = 0.0
    vv = 0.0
    for i in range(nd):
        f_m = rx[VBW_F + i]
        r_m = v[i] + pc[LAM] * x[i]
        tx[VFW_R + i] = r_m
        st[VM_R + i] = r_m
        p_ch += f_m * r_m
        p_obs += power_observer_master(f_m, r_m, tdot, pc[B_OBS])
        vv += v[i] * v[i]
        cmd[0, i] = -f_m
    st[VM_P_CH] = p_ch
    st[VM_P_OBS] = p_obs
    st[VM_E_OBS] += p_obs * dt
    return p_obs, vv


@jitable
def vector_master_book(dt, st, p_post):
    """Book the port power after the PC (observer plus what the PC dissipates)."""
    st[VM_P] = p_post
    st[VM_E] += p_post * dt


@jitable
def vector_slave_step_with_pc(dt, pc, devs, st, rx, tdot, nd, x, v, e, tx, cmd):
    """Slave half of power-pc and proposed in vector mode: the eq 25 r-controller on each axis,
    one eq 31-32 admittance PC per port (solved at the force it produces; isotropic devices, so
    the rendering gain kappa is axis 0's)."""
    kpr = pc[K_PR]
    lam = pc[LAM]
    b = pc[B_OBS]
    ff = 0.0
    fr = 0.0
    rr = 0.0
    p0 = 0.0
    kappa = 0.0
    for i in range(nd):
        dev = devs[i * DEVICE_STRIDE:(i + 1) * DEVICE_STRIDE]
        rho, f_free = port_response(dev, x[i], v[i], dev[D_LOC_B] + kpr, dev[D_LOC_K] + kpr * lam,
                                    e[0, i], e[1, i], e[2, i], dt)
        if i == 0:
            kappa = rho * kpr
        r_sd = rx[VFW_R + i]
        f_nom = kappa * r_sd + f_free
        st[VS_R_SD + i] = r_sd
        st[VS_F + i] = f_nom
        st[VS_R_SM + i] = f_free  # kept for the port-opened case below
        ff += f_nom * f_nom
        fr += f_nom * r_sd
        rr += r_sd * r_sd
        p0 += power_observer_slave(f_nom, r_sd, tdot, b)
    s, beta = slave_admittance_scale(ff, fr, rr, kappa, tdot, b, pc[F_EPS], p0)
    saturated = False
    for i in range(nd):
        f = s * st[VS_F + i]
        f_max = devs[i * DEVICE_STRIDE + D_FMAX]
        if f != saturate(f, f_max):
            saturated = True
            f = saturate(f, f_max)
        st[VS_F + i] = f
    p_obs = 0.0
    f2 = 0.0
    for i in range(nd):
        p_obs += power_observer_slave(st[VS_F + i], st[VS_R_SD + i], tdot, b)
        f2 += st[VS_F + i] * st[VS_F + i]
    if saturated:
        # Saturated: the force no longer depends on r_sm; eq 32 books the deficit at it.
        beta = p_obs / f2 if p_obs < 0.0 and f2 > 0.0 else 0.0
    st[VS_BETA] = beta
    st[VS_P] = p_obs - beta * f2  # after the PC: the observer plus what the PC dissipated
    p_ch = 0.0
    for i in range(nd):
        f = st[VS_F + i]
        r_sd = st[VS_R_SD + i]
        f_free = st[VS_R_SM + i]
        r_sm = r_sd + beta * f  # eq 31
        if s == 0.0 and kappa != 0.0:
            r_sm = -f_free / kappa  # port opened by the PC: the command that renders zero force
        st[VS_R_SM + i] = r_sm
        p_ch += f * r_sd
        tx[VBW_F + i] = f
        o = i * DEVICE_STRIDE
        cmd[0, i] = kpr * r_sm
        cmd[1, i] = devs[o + D_LOC_B] + kpr
        cmd[2, i] = devs[o + D_LOC_K] + kpr * lam
    st[VS_P_OBS] = p_obs
    st[VS_E_OBS] += p_obs * dt
    st[VS_E] += st[VS_P] * dt
    st[VS_P_CH] = p_ch


CONTROLLER = Controller(
    name="r-passivity",
    summary="r = v + lambda x sent (eq 21), slave r-controller (eq 25); no PO/PC (observers logged only).",
    paper="eq 21-25",
    transmits="r_m / f_s",
    rank=3,
    params=PARAMS,
    master_state=MASTER_STATE,
    slave_state=SLAVE_STATE,
    forward=FORWARD,
    backward=BACKWARD,
    master_signals=MASTER_SIGNALS,
    slave_signals=SLAVE_SIGNALS,
    passivity="power",
    master_step=master_step,
    slave_step=slave_step,
    r_passive_devices=True,
)
