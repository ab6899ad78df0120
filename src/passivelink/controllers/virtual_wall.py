"""virtual-wall: a local configuration -- the master device renders a virtual wall itself.

No teleoperation: the master half renders F = -K (x - x_w) - B v (for x > x_w, or on both sides
when `gains.virtual_wall_unilateral` is false) from its own measured state, and the slave idles.
It is the textbook haptic-rendering loop (Colgate & Brown 1994: the range of (K, B) a device
renders stably and passively at a sampling period is its Z-width), and the analytic oracle for
the sampled-data core: with `control.rendering = "sampled"` the closed loop of a mass-damper,
zero-order hold and the wall is a linear discrete-time system whose eigenvalues are known
exactly (tests/test_virtual_wall.py); with "ideal-servo" the wall is integrated implicitly and is
stable for every K, B >= 0 -- the idealisation that hides sampled-data instability.
Passivity is judged at the operator's port (the energy the operator puts in, from the trace).
"""

from ..core.jit import jitable
from ..core.layout import D_LOC_B, D_LOC_K
from ..core.schema import Block, Field
from .base import Controller

PARAMS = Block(
    "virtual-wall",
    Field("k", "N/m", "wall stiffness K", source="gains.virtual_wall_stiffness_N_per_m"),
    Field("b", "N s/m", "wall damping B", source="gains.virtual_wall_damping_Ns_per_m"),
    Field("x_w", "m", "wall surface (the wall occupies x > x_w)", source="gains.virtual_wall_position_m"),
    Field("unilateral", "", "1: acts only for x > x_w; 0: on both sides", source="gains.virtual_wall_unilateral"),
)
K, B, X_W, UNILATERAL = PARAMS.offsets(*PARAMS.names)

MASTER_STATE = Block(
    "virtual-wall-master",
    Field("engaged", "", "1 while the wall acts"),
    Field("f_cmd", "N", "wall force at the sample instant, -K (x - x_w) - B v (0 when not engaged)"),
    Field("p", "W", "power the wall command takes from the device at the sample instant, -f_cmd v"),
)
M_ENGAGED, M_F_CMD, M_P = MASTER_STATE.offsets(*MASTER_STATE.names)
SLAVE_STATE = Block("virtual-wall-slave", Field("idle", "", "always 0: the slave takes no part"))

FORWARD = Block("virtual-wall-forward", Field("x", "m", "master position (monitoring only)"))
BACKWARD = Block("virtual-wall-backward", Field("f", "N", "always 0: nothing is reflected"))


@jitable
def master_step(dt, pc, dev, st, rx, tdot, x, v, tx):
    """Render the wall: (f0, c, k) = (K x_w, B, K) on top of the local loop while engaged."""
    tx[0] = x
    kw = pc[K]
    bw = pc[B]
    engaged = pc[UNILATERAL] == 0.0 or x > pc[X_W]
    if not engaged:
        st[M_ENGAGED] = 0.0
        st[M_F_CMD] = 0.0
        st[M_P] = 0.0
        return 0.0, dev[D_LOC_B], dev[D_LOC_K]
    f = -kw * (x - pc[X_W]) - bw * v
    st[M_ENGAGED] = 1.0
    st[M_F_CMD] = f
    st[M_P] = -f * v
    return kw * pc[X_W], dev[D_LOC_B] + bw, dev[D_LOC_K] + kw


@jitable
def slave_step(dt, pc, dev, st, rx, tdot, x, v, env_f0, env_c, env_k, tx):
    """The slave idles: its local loop only."""
    tx[0] = 0.0
    return 0.0, dev[D_LOC_B], dev[D_LOC_K]


CONTROLLER = Controller(
    name="virtual-wall",
    summary="Local configuration: the master renders a virtual wall (K, B) from its own sampled state; "
            "no channel, the slave idles (Z-width and sampled-data oracle).",
    paper="Colgate & Brown 1994",
    transmits="x_m (monitoring) / -",
    rank=100,
    params=PARAMS,
    master_state=MASTER_STATE,
    slave_state=SLAVE_STATE,
    forward=FORWARD,
    backward=BACKWARD,
    master_signals={"P_m": "p"},
    slave_signals={},
    passivity="none",
    master_step=master_step,
    slave_step=slave_step,
    local=True,
)
