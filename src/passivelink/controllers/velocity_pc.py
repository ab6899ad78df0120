"""velocity-pc: power-pc with the textbook master PC, acting on the measured velocity instead of r_m.

The same halves as power-pc (power_pc.py): r_m = v_m + lambda x_m is sent (eq 21), the master
observer is eq 27 on (f_m, r_m), the slave is the eq 25 r-controller with the eq 31-32 admittance
PC (r_passivity.slave_r_controller). Only the master impedance PC differs: the felt force is
f_m + alpha v_m with

    alpha = -P_m^o / v_m^2   when P_m^o < 0 and |v_m| >= velocity_eps  [N s/m], else 0,

bounded by alpha_max (blocks/passivity.master_impedance_pc, called with v_m). It is rendered as
actuator damping, c = B + alpha, k = K: there is no alpha lambda x_m spring towards the origin,
which is what power-pc's alpha r_m adds in free motion. The power booked after the PC is
P_m = P_m^o + alpha v_m^2, the textbook booking of a velocity-port PC: 0 while alpha acts and is
not saturated, P_m^o >= 0 while it does not act. (The observer's port carries r_m, so this is a
bookkeeping choice, not an identity of the channel's power: what the PC adds to the r-port power
is alpha v_m r_m.)
"""

from ..blocks.passivity import master_impedance_pc
from ..core.jit import jitable
from ..core.layout import D_LOC_B, D_LOC_K
from ..core.schema import Block, Field
from . import r_passivity as rp
from .base import Controller

PARAMS = Block(
    "velocity-pc",
    *rp.PARAMS.fields,
    Field("alpha_max", "N s/m", "bound on the master PC gain", source="gains.alpha_max_Ns_per_m"),
    Field("v_eps", "m/s", "|v_m| below which the master PC does not divide by it",
          source="gains.velocity_eps_m_per_s"),
)
ALPHA_MAX, V_EPS = PARAMS.offsets("alpha_max", "v_eps")

MASTER_STATE = Block("velocity-pc-master", *rp.MASTER_STATE.fields,
                     Field("alpha", "N s/m", "master impedance-PC gain on v_m"))
M_ALPHA = MASTER_STATE.offset("alpha")


@jitable
def master_step(dt, pc, dev, st, rx, tdot, x, v, tx):
    """Master half: eq 27 observer on (f_m [N], r_m [m/s]); felt force f_m + alpha v_m, rendered as
    damping. Returns the command (f0 [N], c [N s/m], k [N/m]) = (-f_m, B + alpha, K)."""
    f_m, r_m, p_obs = rp.master_observe(dt, pc, st, rx, tdot, x, v, tx)
    alpha = master_impedance_pc(p_obs, v, pc[V_EPS], pc[ALPHA_MAX])
    st[M_ALPHA] = alpha
    rp.master_book(dt, st, p_obs + alpha * v * v)
    return -f_m, dev[D_LOC_B] + alpha, dev[D_LOC_K]



CONTROLLER = Controller(
    name="velocity-pc",
    summary="power-pc with the textbook master PC: impedance PC on the measured velocity, "
            "f_m + alpha v_m, alpha = -P_m^o/v_m^2 (no alpha lambda x_m spring).",
    paper="eq 21, 25, 27, 31-32 (Fig. 5 variant)",
    transmits="r_m / f_s",
    rank=6,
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
)
