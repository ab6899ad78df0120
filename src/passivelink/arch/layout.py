"""Flat array layouts shared by the engines and the live nodes.

Numba compiles array indexing with module-level integer constants to plain offsets, so parameters,
controller state, packet payloads and trace columns are float64 arrays indexed by the names below.
`tests/test_layout.py` checks that every block of indices is contiguous and unique.
"""

# --- architectures -----------------------------------------------------------------------------
ARCH_DIRECT = 0
ARCH_WAVE = 1
ARCH_TDPA = 2
ARCH_RPASS = 3
ARCH_POWERPC = 4
ARCH_PROPOSED = 5

# --- parameters (SI) ---------------------------------------------------------------------------
P_DT = 0  # control period [s]
# master device (eq 22-24)
P_M_MASS = 1  # [kg]
P_M_VISC = 2  # physical viscosity b_m [N s/m]
P_M_LOC_B = 3  # eq 24 local damping B_m [N s/m]
P_M_LOC_K = 4  # eq 24 local stiffness K_m [N/m]
P_M_FMAX = 5  # actuator force limit [N] (inf = none)
P_M_ENC_RES = 6  # encoder resolution [m] (0 = ideal sensing)
P_M_VEL_ALPHA = 7  # velocity low-pass coefficient per step (1 = raw difference)
# slave device
P_S_MASS = 8
P_S_VISC = 9
P_S_LOC_B = 10
P_S_LOC_K = 11
P_S_FMAX = 12
P_S_ENC_RES = 13
P_S_VEL_ALPHA = 14
# operator hand
P_OP_HAND = 15  # 1 = PD hand tracking a reference, 0 = scripted force only
P_OP_K = 16  # hand stiffness [N/m]
P_OP_B = 17  # hand damping [N s/m]
# controller gains
P_K_COUPLE = 18  # slave PD stiffness for direct/wave/tdpa [N/m]
P_B_COUPLE = 19  # slave PD damping for direct/wave/tdpa [N s/m]
P_K_PR = 20  # r-controller gain K_pr, eq 25 [N s/m]
P_LAMBDA = 21  # lambda of r = v + lambda x, eq 21 [1/s]
P_WAVE_B = 22  # wave impedance b of the wave channel [N s/m]
P_ZETA = 23  # eq 30 rate zeta [W/(N s/m)] = [m^2/s^2]
P_BACT_CONST = 24  # eq 30 constant branch [N s/m]
P_BACT_MAX = 25  # largest damping the master actuator can render [N s/m]
P_ALPHA_MAX = 26  # bound on the master impedance-PC gain [N s/m]
P_TDOT_TAU = 27  # time constant of the delay-rate filter [s]
P_TDOT_MAX = 28  # bound |Tdot| [-]
P_F_EPS = 29  # |f| below which a PC does not divide by f [N]
P_R_EPS = 30  # |r| or |v| below which a PC does not divide by it [m/s]
P_X_BOUND = 31  # divergence bound on positions [m]
P_V_BOUND = 32  # divergence bound on velocities [m/s]
P_E0 = 33  # TDPA initial energy credited to each port's observer, E_i of eq 1 [J]
P_OBS_B = 34  # b of the power observers, eq 27-28 [N s/m]
P_N_WALLS = 35
P_WALL0 = 36  # first wall block
WALL_STRIDE = 6  # position [m], side (+1/-1), stiffness [N/m], damping [N s/m], model (0 KV, 1 HC), exponent
W_POS = 0
W_SIDE = 1
W_K = 2
W_B = 3
W_MODEL = 4
W_EXP = 5
MAX_WALLS = 4
N_PARAMS = P_WALL0 + WALL_STRIDE * MAX_WALLS

# --- packet payloads ---------------------------------------------------------------------------
# forward (master -> slave)
FW_X = 0  # master position [m]
FW_V = 1  # master velocity [m/s]
FW_R = 2  # r_m = v_m + lambda x_m [m/s]
FW_WAVE = 3  # forward wave u_m [sqrt(W)]
FW_ENERGY = 4  # running energy E_in at the master port [J] (TDPA)
# backward (slave -> master)
BW_F = 0  # slave coupling force at the sample instant [N]
BW_X = 1  # slave position [m]
BW_V = 2  # slave velocity [m/s]
BW_WAVE = 3  # backward wave v_s [sqrt(W)]
BW_ENERGY = 4  # running energy E_in at the slave port [J] (TDPA)
PAYLOAD_WIDTH = 5

# --- receiver state (one per half) -------------------------------------------------------------
RX_SEQ = 0  # newest accepted sequence number (-1 = none yet)
RX_SEND_T = 1  # send time of that packet [s]
RX_RECV_T = 2  # local time it was accepted [s]
RX_TDOT = 3  # filtered delay rate estimate [-]
RX_N_ACCEPTED = 4
RX_WIDTH = 5

# --- controller state: master half ---------------------------------------------------------------
MS_E_IN = 0  # energy that entered the channel at the master port [J]
MS_E_OUT = 1  # energy that left the channel at the master port [J]
MS_E = 2  # observed master energy after the PC [J] (E_m)
MS_E_OBS = 3  # integral of the raw observer power [J]
MS_E_BACT = 4  # energy dissipated by the adaptive damping, integral B_act v_m^2 [J]
MS_P_OBS = 5  # raw observer power [W]
MS_P = 6  # observer power after the PC [W]
MS_ALPHA = 7
MS_BACT = 8
MS_R = 9  # r_m [m/s]
MS_F_RX = 10  # received force f_m [N]
MS_WAVE = 11  # outgoing wave u_m
MS_WIDTH = 12

# --- controller state: slave half ----------------------------------------------------------------
SS_E_IN = 0
SS_E_OUT = 1
SS_E = 2
SS_E_OBS = 3
SS_X_SD = 4  # desired slave position integrated from the channel [m]
SS_P_OBS = 5
SS_P = 6
SS_BETA = 7
SS_R_SD = 8  # r (or velocity) out of the channel [m/s]
SS_R_SM = 9  # r (or velocity) after the PC [m/s]
SS_F = 10  # coupling force at the sample instant [N]
SS_WAVE = 11  # outgoing wave v_s
SS_WIDTH = 12

# --- sensor state (one per device) ---------------------------------------------------------------
SE_Q_PREV = 0  # previous quantized position [m]
SE_V_F = 1  # filtered velocity [m/s]
SE_INIT = 2  # 0 until the first reading
SE_WIDTH = 3

# --- trace columns ---------------------------------------------------------------------------------
TRACE_COLUMNS = (
    "t", "x_m", "v_m", "x_s", "v_s", "f_h", "f_e", "f_fb", "f_s",
    "T1", "T2", "Tdot1", "Tdot2", "P_m", "P_s", "E_m", "E_s", "alpha", "beta", "B_act",
    "r_m", "r_sd", "r_sm", "x_sd", "x_ref", "P_m_obs", "P_s_obs", "E_m_obs", "E_s_obs", "E_Bact",
    "wave_u", "wave_v", "delay_fwd", "delay_bwd",
)
C_T = 0
C_XM = 1
C_VM = 2
C_XS = 3
C_VS = 4
C_FH = 5
C_FE = 6
C_FFB = 7
C_FS = 8
C_T1 = 9
C_T2 = 10
C_TDOT1 = 11
C_TDOT2 = 12
C_PM = 13
C_PS = 14
C_EM = 15
C_ES = 16
C_ALPHA = 17
C_BETA = 18
C_BACT = 19
C_RM = 20
C_RSD = 21
C_RSM = 22
C_XSD = 23
C_XREF = 24
C_PM_OBS = 25
C_PS_OBS = 26
C_EM_OBS = 27
C_ES_OBS = 28
C_EBACT = 29
C_WAVE_U = 30
C_WAVE_V = 31
C_DELAY_FWD = 32
C_DELAY_BWD = 33
N_COLUMNS = len(TRACE_COLUMNS)
