"""The declared blocks every run shares: parameters, receiver and sensor state, the trace columns.

Controllers declare their own state, parameters and payloads (passivelink/controllers); what is
here is what every controller and plant sees. Each block is a list of fields (core/schema.py) and
the integer offsets below are derived from it -- Numba compiles indexing with these module-level
constants to plain addresses. docs/design.md ("Layouts") explains the scheme; docs/trace.md is
generated from TRACE.
"""

from __future__ import annotations

from dataclasses import replace

from .schema import Block, Field, Layout

# --- parameters of a run (SI) ------------------------------------------------------------------
SIMULATION = Block(
    "simulation",
    Field("dt", "s", "control period"),
    Field("x_bound", "m", "divergence bound on |x| of either device"),
    Field("v_bound", "m/s", "divergence bound on |v| of either device"),
    Field("tdot_tau", "s", "time constant of the delay-rate filter (channel/receiver.py)"),
    Field("tdot_max", "-", "bound on |Tdot|"),
    Field("tdot_mode", "", "delay-rate estimator (channel/receiver.TDOT_ESTIMATORS)"),
    Field("physics_substeps", "", "physics integration steps per control period"),
    Field("sampled", "", "1: actuators hold the command evaluated at the sample instant (zero-order "
          "hold); 0: ideal servo (the command acts on the end-of-period state)"),
    Field("ndof", "", "degrees of freedom n of both devices (Cartesian axes x, y, z; 1 to MAX_DOF)"),
)

# Devices of up to MAX_DOF Cartesian axes. A device's parameters are one DEVICE block per axis, axis
# after axis, so that a controller half sees one axis's block (dev[D_MASS], ...) whatever n.
MAX_DOF = 3

DEVICE = Block(
    "device",
    Field("mass", "kg", "device mass m (eq 22)"),
    Field("viscosity", "N s/m", "physical viscosity b (eq 22)"),
    Field("local_damping", "N s/m", "eq 24 local damping B"),
    Field("local_stiffness", "N/m", "eq 24 local stiffness K"),
    Field("force_limit", "N", "actuator force limit (inf = none)"),
    Field("encoder_resolution", "m", "encoder resolution (0 = ideal sensing)"),
    Field("velocity_alpha", "-", "velocity low-pass coefficient per period (1 = raw difference)"),
    Field("port_model", "", "1: mass and viscosity are a nominal port model the half may use to "
          "predict the force it renders; 0: none (the half assumes F = f0 - c v - k x at the sample)"),
)

OPERATOR = Block(
    "operator",
    Field("hand", "", "1 = PD hand tracking a reference, 0 = scripted force only"),
    Field("stiffness", "N/m", "hand stiffness K_h"),
    Field("damping", "N s/m", "hand damping B_h"),
)

DEVICES = Block("devices", Field("axes", "", "MAX_DOF DEVICE blocks, one per axis (core/layout.DEVICE)",
                                  shape=(MAX_DOF * DEVICE.width,)))

WALL = Block(
    "wall",
    Field("point", "m", "a point of the wall's surface (one coordinate per axis)", shape=(MAX_DOF,)),
    Field("normal", "-", "unit normal pointing into the wall: it occupies normal . (x - point) > 0",
          shape=(MAX_DOF,)),
    Field("stiffness", "N/m", "wall stiffness"),
    Field("damping", "N s/m", "wall damping"),
    Field("model", "", "0 Kelvin-Voigt, 1 Hunt-Crossley"),
    Field("exponent", "-", "Hunt-Crossley exponent n"),
    Field("shape", "", "0 plane (point, normal), 1 sphere, 2 axis-aligned box (both centred at point; "
          "blocks/environment.contact_frame)"),
    Field("size", "m", "sphere: its radius in size[0]; box: its half-extent along each axis", shape=(MAX_DOF,)),
)
MAX_WALLS = 4
ENVIRONMENT = Block(
    "environment",
    Field("n_walls", "", "walls in use (planes, then the obstacles: spheres and boxes)"),
    Field("walls", "", "MAX_WALLS wall blocks (core/layout.WALL)", shape=(MAX_WALLS * WALL.width,)),
)

# The off-diagonal entries of a device's full mass and viscosity matrices (the diagonal is the mass
# and viscosity of each axis's DEVICE block). Appended after the other blocks so that no earlier
# offset moved when full matrices were added.
COUPLING = Block(
    "coupling",
    Field("coupled", "", "1: the device's mass or viscosity matrix has off-diagonal entries (its axes "
          "are integrated together, plants/builtin.coupled_actuated_step); 0: diagonal, axis by axis"),
    Field("mass_offdiag", "kg", "mass matrix entries M01, M02, M12 (symmetric)", shape=(3,)),
    Field("viscosity_offdiag", "N s/m", "viscosity matrix entries B01, B02, B12 (symmetric)", shape=(3,)),
)

PARAMS = Layout(
    ("simulation", SIMULATION),
    ("master", DEVICES),
    ("slave", DEVICES),
    ("operator", OPERATOR),
    ("environment", ENVIRONMENT),
    ("master_coupling", COUPLING),
    ("slave_coupling", COUPLING),
)
N_PARAMS = PARAMS.width

P_DT, P_X_BOUND, P_V_BOUND, P_TDOT_TAU, P_TDOT_MAX, P_TDOT_MODE, P_SUBSTEPS, P_SAMPLED, P_NDOF = (
    PARAMS.at("simulation", f) for f in SIMULATION.names)
P_MASTER = PARAMS.start("master")  # first slot of the master's axis-0 DEVICE block
P_SLAVE = PARAMS.start("slave")
DEVICE_STRIDE = DEVICE.width  # axis i's DEVICE block starts at P_MASTER + i * DEVICE_STRIDE
P_OP_HAND, P_OP_K, P_OP_B = (PARAMS.at("operator", f) for f in OPERATOR.names)
P_N_WALLS = PARAMS.at("environment", "n_walls")
P_MASTER_COUPLING = PARAMS.start("master_coupling")
P_SLAVE_COUPLING = PARAMS.start("slave_coupling")
P_WALL0 = PARAMS.at("environment", "walls")
WALL_STRIDE = WALL.width

# offsets inside a DEVICE block (the same block for master and slave)
D_MASS, D_VISC, D_LOC_B, D_LOC_K, D_FMAX, D_ENC_RES, D_VEL_ALPHA, D_PORT_MODEL = DEVICE.offsets(*DEVICE.names)
# offsets inside a COUPLING block
DC_COUPLED, DC_MASS_OFF, DC_VISC_OFF = COUPLING.offsets(*COUPLING.names)
# offsets inside a WALL block
W_POINT, W_NORMAL, W_K, W_B, W_MODEL, W_EXP, W_SHAPE, W_SIZE = WALL.offsets(*WALL.names)
SHAPE_PLANE, SHAPE_SPHERE, SHAPE_BOX = 0.0, 1.0, 2.0

# --- receiver state (one per half; channel/receiver.py) -------------------------------------------
RECEIVER = Block(
    "receiver",
    Field("seq", "", "newest accepted sequence number (-1 = none yet)"),
    Field("send_t", "s", "send time of that packet (sender's clock)"),
    Field("recv_t", "s", "local time it was accepted"),
    Field("tdot", "-", "delay-rate estimate in use"),
    Field("n_accepted", "", "packets accepted so far"),
    Field("delay", "s", "delay of the newest accepted packet, recv_t - send_t (clock offset included)"),
    Field("delay_lp", "s", "low-passed delay (delay-derivative estimator)"),
    Field("tick_t", "s", "local time of the estimator's last update"),
)
RX_SEQ, RX_SEND_T, RX_RECV_T, RX_TDOT, RX_N_ACCEPTED, RX_DELAY, RX_DELAY_LP, RX_TICK_T = RECEIVER.offsets(*RECEIVER.names)
RX_WIDTH = RECEIVER.width

# --- sensor state (one per device; blocks/sensors.py) ---------------------------------------------
SENSOR = Block(
    "sensor",
    Field("q_prev", "m", "previous quantized position"),
    Field("v_filtered", "m/s", "filtered velocity"),
    Field("init", "", "0 until the first reading"),
)
SE_Q_PREV, SE_V_F, SE_INIT = SENSOR.offsets(*SENSOR.names)
SE_WIDTH = SENSOR.width  # per axis: a device of n axes has n SENSOR blocks

# --- trace columns ------------------------------------------------------------------------------
# Every trace has these columns, in this order; a controller logs the ones it computes (its declared
# signals) and the others are NaN in every row. Controllers may add columns of their own after
# these (controllers/base.py). owner: which side's node writes the column in a live run.
M, S = "master", "slave"
TRACE = Block(
    "trace",
    Field("t", "s", "n dt"),
    Field("x_m", "m", "master position at t_n (true state)", owner=M),
    Field("v_m", "m/s", "master velocity at t_n (true state)", owner=M),
    Field("x_s", "m", "slave position at t_n (true state)", owner=S),
    Field("v_s", "m/s", "slave velocity at t_n (true state)", owner=S),
    Field("f_h", "N", "operator force on the master over the period", owner=M),
    Field("f_e", "N", "force the slave applies to the environment over the period", owner=S),
    Field("f_fb", "N", "force felt by the operator: -(force applied to the master device)", owner=M),
    Field("f_s", "N", "force applied to the slave by its actuator", owner=S),
    Field("T1", "s", "age at t_n of the forward packet in use", owner=S),
    Field("T2", "s", "age at t_n of the backward packet in use", owner=M),
    Field("Tdot1", "-", "forward delay-rate estimate", owner=S),
    Field("Tdot2", "-", "backward delay-rate estimate", owner=M),
    Field("P_m", "W", "master port power after the PC", owner=M),
    Field("P_s", "W", "slave port power after the PC", owner=S),
    Field("E_m", "J", "master port energy after the PC", owner=M),
    Field("E_s", "J", "slave port energy after the PC", owner=S),
    Field("alpha", "N s/m", "master impedance-PC gain", owner=M),
    Field("beta", "m/(N s)", "slave PC gain", owner=S),
    Field("B_act", "N s/m", "adaptive master damping, eq 30", owner=M),
    Field("r_m", "m/s", "v_m + lambda x_m from the measured state", owner=M),
    Field("r_sd", "m/s", "what the slave takes from the channel", owner=S),
    Field("r_sm", "m/s", "the same after the slave PC", owner=S),
    Field("x_sd", "m", "desired slave position", owner=S),
    Field("x_ref", "m", "operator reference", owner=M),
    Field("P_m_obs", "W", "raw master observer power before the PC", owner=M),
    Field("P_s_obs", "W", "raw slave observer power before the PC", owner=S),
    Field("E_m_obs", "J", "integral of the raw master observer power", owner=M),
    Field("E_s_obs", "J", "integral of the raw slave observer power", owner=S),
    Field("E_Bact", "J", "energy dissipated by the adaptive damping, integral B_act v_m^2 dt", owner=M),
    Field("wave_u", "sqrt(W)", "forward wave sent at step n", owner=M),
    Field("wave_v", "sqrt(W)", "backward wave sent at step n", owner=S),
    Field("P_ch_m", "W", "power into the channel at the master port: force received x flow sent", owner=M),
    Field("P_ch_s", "W", "power out of the channel at the slave port: force sent x flow received", owner=S),
    Field("delay_fwd", "s", "realised delay of the forward packet sent at step n (NaN = lost)"),
    Field("delay_bwd", "s", "realised delay of the backward packet sent at step n (NaN = lost)"),
)
TRACE_COLUMNS = TRACE.flat_names()
N_COLUMNS = len(TRACE_COLUMNS)
(C_T, C_XM, C_VM, C_XS, C_VS, C_FH, C_FE, C_FFB, C_FS, C_T1, C_T2, C_TDOT1, C_TDOT2, C_PM, C_PS, C_EM,
 C_ES, C_ALPHA, C_BETA, C_BACT, C_RM, C_RSD, C_RSM, C_XSD, C_XREF, C_PM_OBS, C_PS_OBS, C_EM_OBS, C_ES_OBS,
 C_EBACT, C_WAVE_U, C_WAVE_V, C_P_CH_M, C_P_CH_S, C_DELAY_FWD, C_DELAY_BWD) = TRACE.offsets(*TRACE.names)

# Columns written by the plants and the channel (the rest are controller signals).
PLANT_COLUMNS = ("x_m", "v_m", "x_s", "v_s", "f_h", "f_e", "f_fb", "f_s", "x_ref")
CHANNEL_COLUMNS = ("t", "T1", "T2", "Tdot1", "Tdot2", "delay_fwd", "delay_bwd")
SIGNAL_COLUMNS = tuple(c for c in TRACE_COLUMNS if c not in PLANT_COLUMNS + CHANNEL_COLUMNS)


def column_owner(name: str) -> str:
    """'master', 'slave' or '' (written by neither node alone: time, proxy delays). An n-DOF
    column "x_m.1" is owned as "x_m"."""
    return TRACE.field(base_column(name)).owner


# --- n-DOF traces ---------------------------------------------------------------------------------
# Columns with one value per port, not per axis, whatever n: time, the packet ages and delay-rate
# estimates (one receiver per side), the channel's realised delays (one packet per period).
PORT_COLUMNS = CHANNEL_COLUMNS


def trace_block(ndof: int, scalar: tuple[str, ...] = ()) -> Block:
    """The standard columns of a run whose devices have `ndof` axes. ndof = 1 is TRACE itself (the
    1-DOF names: x_m, f_e, ...); above, every column but PORT_COLUMNS and `scalar` (the quantities a
    vector-mode controller keeps once per port: its energies, powers and PC gains) has one value per
    axis, named x_m.0, x_m.1, ... (core/schema.Field.flat_names)."""
    if ndof == 1:
        return TRACE
    return Block("trace", *(f if f.name in PORT_COLUMNS or f.name in scalar else replace(f, shape=(ndof,))
                            for f in TRACE.fields))


def base_column(name: str) -> str:
    """The declared field of a trace column: "x_m.2" -> "x_m", "x_m" -> "x_m"."""
    head, dot, tail = name.rpartition(".")
    return head if dot and tail.isdigit() else name
