"""proposed: the paper's method -- slave PC (eq 31-32) plus adaptive master damping B_act (eq 29-30).

The r-passivity halves (r_passivity.py); the master turns the observed deficit into damping on the
velocity, B_act = -P_m/zeta when P_m < 0 (eq 30 with the sign corrected so that it dissipates),
the constant branch otherwise, bounded by what the actuator can render. The master energy balance
counts what the damping dissipates, B_act v_m^2 (eq 29).
"""

from ..blocks.passivity import adaptive_damping
from ..core.jit import jitable
from ..core.layout import D_LOC_B, D_LOC_K, DEVICE_STRIDE
from ..core.schema import Block, Field
from . import r_passivity as rp
from .base import Controller

PARAMS = Block(
    "proposed",
    *rp.PARAMS.fields,
    Field("zeta", "m^2/s^2", "eq 30 rate zeta [W/(N s/m)]", source="gains.zeta_m2_per_s2"),
    Field("b_act_const", "N s/m", "eq 30 constant branch", source="gains.b_act_const_Ns_per_m"),
    Field("b_act_max", "N s/m", "largest damping the master actuator can render",
          source="gains.b_act_max_Ns_per_m"),
)
ZETA, B_ACT_CONST, B_ACT_MAX = PARAMS.offsets("zeta", "b_act_const", "b_act_max")

MASTER_STATE = Block(
    "proposed-master",
    *rp.MASTER_STATE.fields,
    Field("b_act", "N s/m", "adaptive damping B_act, eq 30"),
    Field("e_bact", "J", "energy dissipated by the damping, integral B_act v_m^2 dt"),
)
M_B_ACT, M_E_BACT = MASTER_STATE.offsets("b_act", "e_bact")


@jitable
def master_step(dt, pc, dev, st, rx, tdot, x, v, tx):
    """Master half: observer eq 27 on (f_m, r_m); adaptive damping B_act on v_m (eq 29-30)."""
    f_m, r_m, p_obs = rp.master_observe(dt, pc, st, rx, tdot, x, v, tx)
    b_act = adaptive_damping(p_obs, pc[ZETA], pc[B_ACT_CONST], pc[B_ACT_MAX])
    st[M_B_ACT] = b_act
    st[M_E_BACT] += b_act * v * v * dt
    rp.master_book(dt, st, p_obs + b_act * v * v)
    return -f_m, dev[D_LOC_B] + b_act, dev[D_LOC_K]



V_MASTER_STATE = Block(
    "proposed-vector-master",
    *rp.V_MASTER_STATE.fields,
    Field("b_act", "N s/m", "adaptive damping B_act, eq 30, on every axis"),
    Field("e_bact", "J", "energy dissipated by the damping, integral B_act |v_m|^2 dt"),
)
VM_B_ACT, VM_E_BACT = V_MASTER_STATE.offsets("b_act", "e_bact")


@jitable
def vector_master_step(dt, pc, devs, st, rx, tdot, nd, x, v, tx, cmd):
    """Master half, one port: the eq 27 observer of the port; one B_act (eq 30) from its power,
    damping along the velocity (the same on every axis)."""
    p_obs, vv = rp.vector_master_observe(dt, pc, st, rx, tdot, nd, x, v, tx, cmd)
    b_act = adaptive_damping(p_obs, pc[ZETA], pc[B_ACT_CONST], pc[B_ACT_MAX])
    st[VM_B_ACT] = b_act
    st[VM_E_BACT] += b_act * vv * dt
    rp.vector_master_book(dt, st, p_obs + b_act * vv)
    for i in range(nd):
        o = i * DEVICE_STRIDE
        cmd[1, i] = devs[o + D_LOC_B] + b_act
        cmd[2, i] = devs[o + D_LOC_K]


CONTROLLER = Controller(
    name="proposed",
    summary="Slave PC (eq 31-32) plus adaptive master damping B_act (eq 29-30, sign corrected, bounded).",
    paper="eq 26-32, Fig. 6, 8, 9",
    transmits="r_m / f_s",
    rank=5,
    params=PARAMS,
    master_state=MASTER_STATE,
    slave_state=rp.SLAVE_STATE,
    forward=rp.FORWARD,
    backward=rp.BACKWARD,
    master_signals={**rp.MASTER_SIGNALS, "B_act": "b_act", "E_Bact": "e_bact"},
    slave_signals={**rp.SLAVE_SIGNALS, "beta": "beta"},
    passivity="power",
    master_step=master_step,
    slave_step=rp.slave_step_with_pc,
    r_passive_devices=True,
    # passivity.mode = "vector": one observer and PC per port (docs/ndof.md)
).with_vector(master_state=V_MASTER_STATE, slave_state=rp.V_SLAVE_STATE, forward=rp.V_FORWARD, backward=rp.V_BACKWARD,
              master_step=vector_master_step, slave_step=rp.vector_slave_step_with_pc)
