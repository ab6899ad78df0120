"""The built-in plants (1 to 3 axes): the master device held by the operator, the slave device against walls.

The plant maths, as jitable functions the compiled engines inline (engine/period.py), and the same
functions behind the `Plant` objects the live node drives (SimMasterPlant, SimSlavePlant).

Integration: backward Euler on every linear term (blocks/device.py), walls in contact implicit
(slave_contact_step), `simulation.physics_substeps` integration steps per control period with the
actuator command held over the period; the forces returned are averages over the period
(impulse / dt), so they are the forces "applied over [t_n, t_{n+1})" whatever the sub-stepping.
Sensing: encoder quantization and the filtered-difference velocity (blocks/sensors.py).
"""

from __future__ import annotations

import math
import threading

import numpy as np

from ..blocks.device import actuated_step, coupled_step
from ..blocks.environment import environment_force, wall_terms
from ..blocks.operator import hand_force, hand_offset, hand_step
from ..blocks.sensors import sense
from ..core.jit import jitable
from ..core.layout import (
    D_ENC_RES, D_FMAX, D_MASS, D_VEL_ALPHA, D_VISC, DC_COUPLED, DC_MASS_OFF, DC_VISC_OFF, DEVICE, DEVICE_STRIDE,
    MAX_DOF, P_DT, P_MASTER, P_MASTER_COUPLING, P_NDOF, P_OP_B, P_OP_HAND, P_OP_K, P_SLAVE, P_SLAVE_COUPLING,
    P_SUBSTEPS, SE_WIDTH,
)
from .base import Plant


# Scratch of the n-DOF plant steps (no allocation inside a period): PLANT_WORK 3 x 3 planes.
PLANT_WORK = 8
WK_C, WK_K, WK_D, WK_S, WK_VEC, WK_STATE, WK_OUT, WK_M = range(PLANT_WORK)  # planes; vectors are rows of a plane


def plant_work() -> np.ndarray:
    """The scratch array the plant's n-DOF functions take (PLANT_WORK planes of 3 x 3)."""
    return np.zeros((PLANT_WORK, MAX_DOF, MAX_DOF))


@jitable
def coupling_offset(d):
    """Start of the COUPLING block (core/layout) of the device whose axis-0 DEVICE block is p[d]."""
    return P_MASTER_COUPLING if d == P_MASTER else P_SLAVE_COUPLING


@jitable
def device_coupled(p, d):
    """True if the device at p[d] has a full (non-diagonal) mass or viscosity matrix."""
    return p[coupling_offset(d) + DC_COUPLED] > 0.0


@jitable
def device_matrices(p, d, nd, mass, viscosity):
    """The mass matrix M [kg] and viscosity matrix B [N s/m] of eq 22 of the device at p[d] into
    the nd x nd corners of `mass` and `viscosity`: the diagonal from each axis's DEVICE block, the
    off-diagonal entries from its COUPLING block (zero for a diagonal device)."""
    o = coupling_offset(d)
    for i in range(nd):
        mass[i, i] = p[d + i * DEVICE_STRIDE + D_MASS]
        viscosity[i, i] = p[d + i * DEVICE_STRIDE + D_VISC]
    for i in range(nd):
        for j in range(i + 1, nd):
            k = i + j - 1  # (0, 1) -> 0, (0, 2) -> 1, (1, 2) -> 2
            mass[i, j] = mass[j, i] = p[o + DC_MASS_OFF + k]
            viscosity[i, j] = viscosity[j, i] = p[o + DC_VISC_OFF + k]


@jitable
def device_read(p, d, se, x, v, span, nd, x_meas, v_meas):
    """Measured position [m] and velocity [m/s] of the nd axes of the device whose axis-0 DEVICE
    block starts at p[d], into x_meas, v_meas; se: its sensor state (SE_WIDTH per axis); span [s]
    is the time since the previous reading (dt, or longer after a stall in a live run)."""
    for i in range(nd):
        o = d + i * DEVICE_STRIDE
        x_meas[i], v_meas[i] = sense(se[i * SE_WIDTH:(i + 1) * SE_WIDTH], x[i], v[i], p[o + D_ENC_RES],
                                     p[o + D_VEL_ALPHA], span)


@jitable
def slave_contact(p, x, v, nd, e0, ec, ek):
    """What the built-in slave plant tells its controller about the contact over the next period,
    per axis: f_e = e0 + ec v' + ek x'. Only what a rig can measure: its force sensor's reading at
    the sample instant (the wall force at the state (x, v)), held, and 0, 0 -- not the walls'
    impedance, which no physics engine or real robot hands its controller."""
    environment_force(p, x, v, nd, e0)
    for i in range(nd):
        ec[i] = 0.0
        ek[i] = 0.0


@jitable
def coupled_actuated_step(p, d, nd, x, v, c_ext, k_ext, f_ext, f0, c, k, dt, x1, v1, fa, w):
    """actuated_step in nd axes coupled by the passive external terms f_ext - C_ext v' - K_ext x'
    (nd x nd, e.g. a wall's normal normal^T) and by the device's own mass and viscosity matrices
    (device_matrices): the actuator renders F_i = f0_i - c_i v'_i - k_i x'_i on each axis of the
    device at p[d]. An axis whose |F_i| would exceed its force limit is held at +-limit and the
    step redone once (as actuated_step does in 1-DOF). Writes x1, v1 and the actuator forces fa [N]."""
    mass = w[WK_M]
    dmp = w[WK_D]
    stf = w[WK_S]
    force = w[WK_VEC, 2]
    held = w[WK_OUT, 2]
    device_matrices(p, d, nd, mass, dmp)
    for i in range(nd):
        for j in range(nd):
            if j != i:
                dmp[i, j] = dmp[i, j] + c_ext[i, j]
            stf[i, j] = k_ext[i, j]
        dmp[i, i] = dmp[i, i] + c_ext[i, i] + c[i]
        stf[i, i] = k_ext[i, i] + k[i]
        force[i] = f_ext[i] + f0[i]
        held[i] = 0.0
    coupled_step(nd, x, v, mass, dmp, stf, force, dt, x1, v1)
    saturated = False
    for i in range(nd):
        fa[i] = f0[i] - c[i] * v1[i] - k[i] * x1[i]
        f_max = p[d + i * DEVICE_STRIDE + D_FMAX]
        if fa[i] > f_max or fa[i] < -f_max:
            fa[i] = f_max if fa[i] > 0.0 else -f_max
            o = d + i * DEVICE_STRIDE
            dmp[i, i] = p[o + D_VISC] + c_ext[i, i]
            stf[i, i] = k_ext[i, i]
            force[i] = f_ext[i] + fa[i]
            held[i] = 1.0
            saturated = True
    if saturated:
        coupled_step(nd, x, v, mass, dmp, stf, force, dt, x1, v1)
        for i in range(nd):
            if held[i] == 0.0:
                fa[i] = f0[i] - c[i] * v1[i] - k[i] * x1[i]


@jitable
def slave_contact_step(p, nd, x, v, f0, c, k, dt, x1, v1, fa, fe, w):
    """Advance the slave (nd axes) by dt against the walls, the contact integrated implicitly.

    Writes x1, v1, the actuator force fa and f_e applied over the step (arrays of nd). Out of
    contact the axes of a diagonal device are independent (actuated_step per axis); a device with
    a full mass or viscosity matrix, and any device in contact, takes coupled_actuated_step. If the
    linear wall model would pull the slave along the normal of the wall in contact (it leaves the
    wall during the step), the step is redone without the wall, as actuated_step does for
    saturation: a wall only pushes. (One call of coupled_actuated_step, in the loop: every copy of
    it the compiler inlines into the period costs the n-DOF period speed.)
    """
    ef0 = w[WK_VEC, 0]
    normal = w[WK_VEC, 1]
    cw = w[WK_C]
    kw = w[WK_K]
    contact = wall_terms(p, x, v, nd, ef0, cw, kw, normal)
    coupled = nd > 1 and device_coupled(p, P_SLAVE)
    if not contact and not coupled:
        _free_step(p, nd, x, v, f0, c, k, dt, x1, v1, fa, fe)
        return
    f_ext = w[WK_OUT, 1]
    for _ in range(2):  # the second pass: the coupled device without the wall that would pull
        for i in range(nd):
            f_ext[i] = -ef0[i]
        coupled_actuated_step(p, P_SLAVE, nd, x, v, cw, kw, f_ext, f0, c, k, dt, x1, v1, fa, w)
        pull = 0.0
        for i in range(nd):
            cv = cw[i, 0] * v1[0]
            kx = kw[i, 0] * x1[0]
            for j in range(1, nd):
                cv += cw[i, j] * v1[j]
                kx += kw[i, j] * x1[j]
            fe[i] = ef0[i] + cv + kx
            pull += normal[i] * fe[i]
        if not contact or pull >= 0.0:
            if not contact:
                for i in range(nd):
                    fe[i] = 0.0
            return
        if not coupled:
            _free_step(p, nd, x, v, f0, c, k, dt, x1, v1, fa, fe)
            return
        contact = False
        for i in range(nd):
            ef0[i] = 0.0
            for j in range(nd):
                cw[i, j] = 0.0
                kw[i, j] = 0.0


@jitable
def _free_step(p, nd, x, v, f0, c, k, dt, x1, v1, fa, fe):
    """A diagonal slave out of contact: each axis its own actuated_step (no coupling), f_e = 0."""
    for i in range(nd):
        o = P_SLAVE + i * DEVICE_STRIDE
        x1[i], v1[i], fa[i] = actuated_step(x[i], v[i], p[o + D_MASS], p[o + D_VISC], 0.0, 0.0, 0.0, f0[i],
                                            c[i], k[i], p[o + D_FMAX], dt)
        fe[i] = 0.0


@jitable
def master_axis_advance(p, o, x, v, f_script, x_ref, v_ref, f0, c, k):
    """One axis of the master (DEVICE block at p[o]) over one control period, held by the
    operator's hand (isotropic, so the axes are independent), command (f0, c, k) held.

    Returns (x', v', actuator force, hand force f_h), forces averaged over the period.
    """
    n_sub = int(p[P_SUBSTEPS])
    hand = p[P_OP_HAND]
    k_h = p[P_OP_K] * hand
    b_h = p[P_OP_B] * hand
    if n_sub == 1:
        return hand_step(x, v, p[o + D_MASS], p[o + D_VISC], k_h, b_h, f_script, x_ref, v_ref,
                         f0, c, k, p[o + D_FMAX], p[P_DT])
    h = p[P_DT] / n_sub
    fa_sum = 0.0
    fh_sum = 0.0
    for _ in range(n_sub):
        x, v, fa, f_h = hand_step(x, v, p[o + D_MASS], p[o + D_VISC], k_h, b_h, f_script,
                                  x_ref, v_ref, f0, c, k, p[o + D_FMAX], h)
        fa_sum += fa
        fh_sum += f_h
    return x, v, fa_sum / n_sub, fh_sum / n_sub


@jitable
def master_advance(p, nd, x, v, f_script, x_ref, v_ref, f0, c, k, x1, v1, fa, f_h, w=None):
    """The master (nd axes) over one control period, held by the operator hand, command (f0, c,
    k) held: writes x1, v1, the actuator force fa and the hand force f_h (forces averaged over the
    period). f_script, x_ref, v_ref: this period's operator inputs, one per axis. w: plant_work(),
    needed only by a device with a full mass or viscosity matrix (its axes are integrated
    together, master_coupled_advance); a diagonal device's axes are independent."""
    if nd > 1 and device_coupled(p, P_MASTER):
        master_coupled_advance(p, nd, x, v, f_script, x_ref, v_ref, f0, c, k, x1, v1, fa, f_h, w)
        return
    for i in range(nd):
        x1[i], v1[i], fa[i], f_h[i] = master_axis_advance(p, P_MASTER + i * DEVICE_STRIDE, x[i], v[i], f_script[i],
                                                          x_ref[i], v_ref[i], f0[i], c[i], k[i])


@jitable
def master_coupled_advance(p, nd, x, v, f_script, x_ref, v_ref, f0, c, k, x1, v1, fa, f_h, w):
    """master_advance for a device whose axes are coupled by its mass or viscosity matrix: the
    isotropic hand (K_h I, B_h I) is a passive external term of coupled_actuated_step, f_h =
    f_script + K_h (x_ref - x') + B_h (v_ref - v') per axis (blocks/operator.hand_offset and
    hand_force, the terms of hand_step: for a diagonal matrix the same doubles as per axis)."""
    n_sub = int(p[P_SUBSTEPS])
    h = p[P_DT] / n_sub
    hand = p[P_OP_HAND]
    k_h = p[P_OP_K] * hand
    b_h = p[P_OP_B] * hand
    c_ext = w[WK_C]
    k_ext = w[WK_K]
    f_ext = w[WK_OUT, 1]
    xt = w[WK_STATE, 0]
    vt = w[WK_STATE, 1]
    fa_t = w[WK_STATE, 2]
    for i in range(nd):
        for j in range(nd):
            c_ext[i, j] = 0.0
            k_ext[i, j] = 0.0
        c_ext[i, i] = b_h
        k_ext[i, i] = k_h
        f_ext[i] = hand_offset(k_h, b_h, f_script[i], x_ref[i], v_ref[i])
        x1[i] = x[i]
        v1[i] = v[i]
        fa[i] = 0.0
        f_h[i] = 0.0
    for _ in range(n_sub):
        coupled_actuated_step(p, P_MASTER, nd, x1, v1, c_ext, k_ext, f_ext, f0, c, k, h, xt, vt, fa_t, w)
        for i in range(nd):
            x1[i] = xt[i]
            v1[i] = vt[i]
            fa[i] += fa_t[i]
            f_h[i] += hand_force(k_h, b_h, f_script[i], x_ref[i], v_ref[i], xt[i], vt[i])
    if n_sub > 1:
        for i in range(nd):
            fa[i] = fa[i] / n_sub
            f_h[i] = f_h[i] / n_sub


@jitable
def slave_advance(p, nd, x, v, f0, c, k, x1, v1, fa, fe, w):
    """The slave (nd axes) over one control period against the walls, command (f0, c, k) held:
    writes x1, v1, the actuator force fa and f_e (averaged over the period). w: plant_work()."""
    n_sub = int(p[P_SUBSTEPS])
    if n_sub == 1:  # one sub-step: no sums to average (x / 1 is x); three divisions a period fewer
        slave_contact_step(p, nd, x, v, f0, c, k, p[P_DT], x1, v1, fa, fe, w)
        return
    h = p[P_DT] / n_sub
    xt = w[WK_STATE, 0]
    vt = w[WK_STATE, 1]
    fa_s = w[WK_STATE, 2]
    fe_s = w[WK_OUT, 0]
    for i in range(nd):
        x1[i] = x[i]
        v1[i] = v[i]
        fa[i] = 0.0
        fe[i] = 0.0
    for _ in range(n_sub):
        slave_contact_step(p, nd, x1, v1, f0, c, k, h, xt, vt, fa_s, fe_s, w)
        for i in range(nd):
            x1[i] = xt[i]
            v1[i] = vt[i]
            fa[i] += fa_s[i]
            fe[i] += fe_s[i]
    for i in range(nd):
        fa[i] = fa[i] / n_sub
        fe[i] = fe[i] / n_sub


# The blocks the plant objects below call once a period. compiled=True (the compiled engine's
# object path, engine/simulate.py: a MuJoCo slave's run; the MuJoCo plants' own read) calls them
# compiled by Numba (cached on disk) instead of interpreted: the same functions, so the same
# doubles (the reference and compiled engines give one trace bit for bit). A master with 10
# physics sub-steps: ~34 -> ~12 us a period, the rest the objects' own Python (docs/benchmarks.md).
PLANT_BLOCKS = ("device_read", "master_advance", "slave_advance", "slave_contact", "environment_force")


class _CompiledBlocks(dict):
    """PLANT_BLOCKS compiled, each on its first use (once per process: a Dask worker's threads may
    ask at once)."""

    _lock = threading.Lock()

    def __missing__(self, name):
        if name not in PLANT_BLOCKS:
            raise KeyError(f"{name!r} is not a plant block; allowed: {', '.join(PLANT_BLOCKS)}")
        with self._lock:
            if name not in self.keys():
                from numba import njit

                from ..core.jitcache import configure_cache

                configure_cache()
                dict.__setitem__(self, name, njit(cache=True, nogil=True)(globals()[name]))
        return dict.__getitem__(self, name)


_COMPILED_BLOCKS = _CompiledBlocks()


def plant_blocks(compiled: bool = False) -> dict:
    """{name: function} of PLANT_BLOCKS: the Python functions, or (compiled) their Numba
    compilations, made on first use."""
    if not compiled:
        return {name: globals()[name] for name in PLANT_BLOCKS}
    return _COMPILED_BLOCKS


class _SimPlant(Plant):
    """Shared part of the simulated plants: true state, encoder model, the period's command.

    They drive the n-DOF functions above on the scenario's number of axes (params P_NDOF): with
    one axis the Plant interface of plants/base.py takes and returns floats, with more, arrays of
    that many axes (plants/base.py, "Axes")."""

    port_model = True  # the scenario's device is exactly this plant

    def __init__(self, p: np.ndarray, d: int, compiled: bool = False):
        self.p = p
        self.d = d
        self._blocks = plant_blocks(compiled)
        self.dt = float(p[P_DT])
        self.ndof = nd = int(p[P_NDOF])
        self.se = np.zeros(SE_WIDTH * nd)
        self._x = np.zeros(nd)
        self._v = np.zeros(nd)
        self._x1 = np.zeros(nd)
        self._v1 = np.zeros(nd)
        self._meas = np.zeros((2, nd))
        self._cmd_arr = np.zeros((3, nd))
        self._out = np.zeros((2, nd))
        self._periods_since_read = 1
        self._cmd = (0.0, 0.0, 0.0) if nd == 1 else (np.zeros(nd),) * 3
        self._row = ()

    def _axes(self, a: np.ndarray):
        """What the Plant interface hands out for per-axis values `a`: a float on one axis, a copy
        of the array on more."""
        return float(a[0]) if self.ndof == 1 else a.copy()

    @property
    def x(self):
        return self._axes(self._x)

    @property
    def v(self):
        return self._axes(self._v)

    @property
    def device_params(self) -> dict:
        return DEVICE.view(self.p[self.d:self.d + DEVICE.width]).as_dict()

    def read(self, k):
        # After a stall the encoder difference spans several periods: divide by the real interval.
        span = self.dt * self._periods_since_read
        self._periods_since_read = 0
        self._blocks["device_read"](self.p, self.d, self.se, self._x, self._v, span, self.ndof, self._meas[0],
                                    self._meas[1])
        self._last_read = (self._axes(self._meas[0]), self._axes(self._meas[1]))
        return self._last_read

    def coast(self, k):
        self.contact(k)
        return self.command(k, *self._cmd)

    def log_values(self):
        return self._row

    def state(self):
        return self.x, self.v

    def _advance(self, f0, c, k_):
        self._cmd = (f0, c, k_)
        self._periods_since_read += 1
        self._cmd_arr[0], self._cmd_arr[1], self._cmd_arr[2] = f0, c, k_
        return self._cmd_arr

    def _commit(self):
        self._x, self._x1 = self._x1, self._x
        self._v, self._v1 = self._v1, self._v


class SimMasterPlant(_SimPlant):
    """The built-in master device held by the operator model (master_advance)."""

    log_columns = ("x", "v", "f_h", "x_ref")

    def __init__(self, p, x_ref, v_ref, f_script, compiled: bool = False):
        super().__init__(p, P_MASTER, compiled)
        self.hand = p[P_OP_HAND] > 0.0
        nd = self.ndof
        # the operator's inputs, one row per period (engine/prepare: nd values per period)
        self.x_ref = np.asarray(x_ref, dtype=float).reshape(-1, nd)
        self.v_ref = np.asarray(v_ref, dtype=float).reshape(-1, nd)
        self.f_script = np.asarray(f_script, dtype=float).reshape(-1, nd)
        self._op = np.zeros((3, nd))  # this period's (f_script, x_ref, v_ref) for master_advance
        self._work = plant_work()  # a device with a full mass or viscosity matrix steps its axes together

    def _inputs(self, k):
        j = min(k, self.x_ref.shape[0] - 1)  # past the script's end the operator holds still
        return self.f_script[j], self.x_ref[j], self.v_ref[j]

    def command(self, k, f0, c, k_):
        cmd = self._advance(f0, c, k_)
        op = self._op
        op[0], op[1], op[2] = self._inputs(k)
        self._blocks["master_advance"](self.p, self.ndof, self._x, self._v, op[0], op[1], op[2], cmd[0], cmd[1],
                                       cmd[2], self._x1, self._v1, self._out[0], self._out[1], self._work)
        x_ref = self._axes(op[1]) if self.hand else (math.nan if self.ndof == 1 else np.full(self.ndof, math.nan))
        self._row = (self.x, self.v, self._axes(self._out[1]), x_ref)  # the row logs the state at t_k
        self._commit()
        return self._axes(self._out[0])


class SimSlavePlant(_SimPlant):
    """The built-in slave device against the scenario's walls (slave_advance)."""

    log_columns = ("x", "v", "f_e")

    def __init__(self, p, compiled: bool = False):
        super().__init__(p, P_SLAVE, compiled)
        self._work = plant_work()
        self._contact = np.zeros((3, self.ndof))

    def contact(self, k):
        e = self._contact
        self._blocks["slave_contact"](self.p, self._x, self._v, self.ndof, e[0], e[1], e[2])
        return self._axes(e[0]), self._axes(e[1]), self._axes(e[2])

    def force_sensor(self, k):
        # what a force sensor would read now
        self._blocks["environment_force"](self.p, self._x, self._v, self.ndof, self._contact[0])
        return self._axes(self._contact[0])

    def command(self, k, f0, c, k_):
        cmd = self._advance(f0, c, k_)
        self._blocks["slave_advance"](self.p, self.ndof, self._x, self._v, cmd[0], cmd[1], cmd[2], self._x1, self._v1,
                                      self._out[0], self._out[1], self._work)
        self._row = (self.x, self.v, self._axes(self._out[1]))
        self._commit()
        return self._axes(self._out[0])


def slave_contact_step_1dof(p, x, v, f0, c, k, dt, work=None):
    """slave_contact_step for one axis with Python floats: (x', v', actuator force, f_e)."""
    a = np.array([[x], [v], [f0], [c], [k], [0.0], [0.0], [0.0], [0.0]])
    slave_contact_step(p, 1, a[0], a[1], a[2], a[3], a[4], dt, a[5], a[6], a[7], a[8],
                       plant_work() if work is None else work)
    return float(a[5, 0]), float(a[6, 0]), float(a[7, 0]), float(a[8, 0])


def device_read_1dof(p, d, se, x, v, span, work=None):
    """device_read of axis 0 with Python floats: the measured (x [m], v [m/s]). `work`: an optional
    tuple of four 1-value arrays to use instead of allocating them (a plant's per-period read)."""
    if work is None:
        a = np.array([[x], [v], [0.0], [0.0]])
        work = (a[0], a[1], a[2], a[3])
    xt, vt, xm, vm = work
    xt[0] = x
    vt[0] = v
    device_read(p, d, se, xt, vt, span, 1, xm, vm)
    return float(xm[0]), float(vm[0])
