"""power-pc: the power-based PO/PC benchmark of the paper's Fig. 5.

The r-passivity halves (r_passivity.py) with power observers (eq 26-28) and the slave admittance
PC on r (eq 31-32); the master has an impedance PC on its felt force,

    f_fb = f_m + alpha u,   alpha = -P_m^o / u^2   when P_m^o < 0 and |u| >= velocity_eps, else 0,

(blocks/passivity.master_impedance_pc) on the port variable u chosen by `gains.power_pc_port`:

- "velocity" (the default, the textbook PC): u = v_m, the measured velocity; alpha is rendered
  as actuator damping, c = B + alpha, k = K.
- "r" (0.1.0's reading of Fig. 5): u = r_m = v_m + lambda x_m, so the PC also renders
  alpha lambda x_m, a spring towards the origin: c = B + alpha, k = K + alpha lambda.

Both are u = v_m + l x_m with l = 0 or lambda (the derived parameter `port_lambda`), which is
bit-for-bit v_m and r_m. The power booked after the PC is P_m = P_m^o + alpha u^2: 0 while alpha
acts unsaturated. (For u = v_m the observer's port still carries r_m, so this is a bookkeeping
choice: what the PC adds to the r-port power is alpha v_m r_m.)

alpha is bounded by `gains.alpha_max_Ns_per_m` and, under sampled rendering, by
alpha_zoh_fraction * (zero-order-hold damping limit of the master device) - B: alpha = -P/u^2
grows without bound as u -> 0, and a sampled actuator that renders more damping than the ZOH
limit b (1 + a)/(1 - a), a = exp(-b dt/m), diverges (docs/paper.md, "Sampled control").
"""

from ..blocks.device import largest_local_damping
from ..blocks.passivity import master_impedance_pc, master_pc_bound
from ..core.jit import jitable
from ..core.layout import D_LOC_B, D_LOC_K, DEVICE_STRIDE
from ..core.schema import Block, Field
from . import r_passivity as rp
from .base import Controller, master_damping_cap

PARAMS = Block(
    "power-pc",
    *rp.PARAMS.fields,
    Field("alpha_max", "N s/m", "bound on the master PC gain", source="gains.alpha_max_Ns_per_m"),
    Field("u_eps", "m/s", "|u| below which the master PC does not divide by it",
          source="gains.velocity_eps_m_per_s"),
    Field("port_lambda", "1/s", "l of the PC's port variable u = v_m + l x_m: 0 (velocity) or lambda (r)",
          source="derived"),
    Field("alpha_cap", "N s/m", "largest total master damping B + alpha the actuator may render "
          "(alpha_zoh_fraction x ZOH limit under sampled rendering, else inf)", source="derived"),
)
ALPHA_MAX, U_EPS, PORT_LAMBDA, ALPHA_CAP = PARAMS.offsets("alpha_max", "u_eps", "port_lambda", "alpha_cap")

MASTER_STATE = Block("power-pc-master", *rp.MASTER_STATE.fields,
                     Field("alpha", "N s/m", "master impedance-PC gain on u"))
M_ALPHA = MASTER_STATE.offset("alpha")


def derive(sc) -> dict:
    """The derived parameters from scenario `sc`: the PC's port and its damping cap."""
    port_lambda = sc.gains.lambda_per_s if sc.gains.power_pc_port == "r" else 0.0
    return {"port_lambda": port_lambda, "alpha_cap": master_damping_cap(sc)}


@jitable
def master_step(dt, pc, dev, st, rx, tdot, x, v, tx):
    """Master half: observer eq 27 on (f_m [N], r_m [m/s]); felt force f_m + alpha u. Returns the
    command (f0 [N], c [N s/m], k [N/m]) = (-f_m, B + alpha, K + alpha l)."""
    f_m, r_m, p_obs = rp.master_observe(dt, pc, st, rx, tdot, x, v, tx)
    u = v + pc[PORT_LAMBDA] * x
    alpha = master_impedance_pc(p_obs, u * u, pc[U_EPS], master_pc_bound(pc[ALPHA_MAX], pc[ALPHA_CAP], dev[D_LOC_B]))
    st[M_ALPHA] = alpha
    rp.master_book(dt, st, p_obs + alpha * u * u)
    return -f_m, dev[D_LOC_B] + alpha, dev[D_LOC_K] + alpha * pc[PORT_LAMBDA]


V_MASTER_STATE = Block("power-pc-vector-master", *rp.V_MASTER_STATE.fields,
                       Field("alpha", "N s/m", "master impedance-PC gain on u, on every axis"))
VM_ALPHA = V_MASTER_STATE.offset("alpha")


@jitable
def vector_master_step(dt, pc, devs, st, rx, tdot, nd, x, v, tx, cmd):
    """Master half, one port: the eq 27 observer of the port; one impedance PC gain alpha =
    -P_m^o/|u|^2 on the port variable u = v_m + l x_m (off below |u| < u_eps), on every axis."""
    p_obs, _ = rp.vector_master_observe(dt, pc, st, rx, tdot, nd, x, v, tx, cmd)
    uu = 0.0
    for i in range(nd):
        u = v[i] + pc[PORT_LAMBDA] * x[i]
        uu += u * u
    alpha = master_impedance_pc(p_obs, uu, pc[U_EPS], master_pc_bound(pc[ALPHA_MAX], pc[ALPHA_CAP],
                                                                    largest_local_damping(devs, nd)))
    st[VM_ALPHA] = alpha
    rp.vector_master_book(dt, st, p_obs + alpha * uu)
    for i in range(nd):
        o = i * DEVICE_STRIDE
        cmd[1, i] = devs[o + D_LOC_B] + alpha
        cmd[2, i] = devs[o + D_LOC_K] + alpha * pc[PORT_LAMBDA]


CONTROLLER = Controller(
    name="power-pc",
    summary="Power observers (eq 26-28), slave admittance PC on r (eq 31-32), impedance PC on the felt "
            "force on v_m (gains.power_pc_port = r: on r_m): the benchmark of Fig. 5.",
    paper="eq 26-28, 31-32, Fig. 5",
    transmits="r_m / f_s",
    rank=4,
    params=PARAMS,
    master_state=MASTER_STATE,
    slave_state=rp.SLAVE_STATE,
    forward=rp.FORWARD,
    backward=rp.BACKWARD,
    master_signals={**rp.MASTER_SIGNALS, "alpha": "alpha"},
    slave_signals={**rp.SLAVE_SIGNALS, "beta": "beta"},
    passivity="power",
    master_step=master_step,
    slave_step=rp.slave_step_with_pc,
    r_passive_devices=True,
    derive=derive,
    # passivity.mode = "vector": one observer and PC per port (docs/ndof.md)
).with_vector(master_state=V_MASTER_STATE, slave_state=rp.V_SLAVE_STATE, forward=rp.V_FORWARD, backward=rp.V_BACKWARD,
              master_step=vector_master_step, slave_step=rp.vector_slave_step_with_pc)
