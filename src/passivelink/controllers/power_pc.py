"""power-pc: the power-based PC benchmark of the paper's Fig. 5.

The r-passivity halves (r_passivity.py) with power observers (eq 26-28), the slave admittance PC
on r (eq 31-32) and an impedance PC on the master's felt force: f_m + alpha r_m, alpha = -P/r_m^2
when the observer power P < 0 (blocks/passivity.master_impedance_pc). Because it acts on r_m, the
PC also renders alpha lambda x_m, a spring towards the origin.
"""

from ..blocks.passivity import master_impedance_pc
from ..core.jit import jitable
from ..core.layout import D_LOC_B, D_LOC_K
from ..core.schema import Block, Field
from . import r_passivity as rp
from .base import Controller

PARAMS = Block(
    "power-pc",
    *rp.PARAMS.fields,
    Field("alpha_max", "N s/m", "bound on the master PC gain", source="gains.alpha_max_Ns_per_m"),
    Field("r_eps", "m/s", "|r| below which the master PC does not divide by it",
          source="gains.velocity_eps_m_per_s"),
)
ALPHA_MAX, R_EPS = PARAMS.offsets("alpha_max", "r_eps")

MASTER_STATE = Block("power-pc-master", *rp.MASTER_STATE.fields,
                     Field("alpha", "N s/m", "master impedance-PC gain on r_m"))
M_ALPHA = MASTER_STATE.offset("alpha")


@jitable
def master_step(dt, pc, dev, st, rx, tdot, x, v, tx):
    """Master half: observer eq 27 on (f_m, r_m); felt force f_m + alpha (v_m + lambda x_m)."""
    f_m, r_m, p_obs = rp.master_observe(dt, pc, st, rx, tdot, x, v, tx)
    alpha = master_impedance_pc(p_obs, r_m, pc[R_EPS], pc[ALPHA_MAX])
    st[M_ALPHA] = alpha
    rp.master_book(dt, st, p_obs + alpha * r_m * r_m)
    return -f_m, dev[D_LOC_B] + alpha, dev[D_LOC_K] + alpha * pc[rp.LAM]



CONTROLLER = Controller(
    name="power-pc",
    summary="Power observers (eq 26-28), slave admittance PC on r (eq 31-32), impedance PC on the felt "
            "force: the benchmark of Fig. 5.",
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
)
