"""An n-DOF slave simulated by MuJoCo: a Cartesian stage whose slide joints are the slave's axes.

Axis i of the slave is the slide joint environment.mujoco.joints[i] (qpos = its position [m]); with
`simulation.dof` = n > 1 the plant takes and returns arrays of n per axis (plants/base.py, "Axes"),
with one axis floats. The shipped model is `cartesian3-oblique` (plants/models): three orthogonal
slides of one carriage against an oblique plane. Joints of the model not in `joints` are left
unactuated.

Per control period, per axis what the 1-DOF MuJoCo plant (plants/mujoco.py) does on its joint, for
the same reasons:
- `read`: mj_forward at the current state, then each joint's position and velocity through the
  slave's encoder model of that axis (plants/builtin.device_read, the built-in slave's sensing);
- `force_sensor` / `contact`: what the rig's force sensor reads at the sample instant -- the named
  3-axis force sensor rotated to world, f_w, and its generalized force on each slide joint,
  F_i = a_i . f_w with a_i the joint's world axis (the force the slave applies to its environment
  along axis i; for the orthogonal stage the world components), or, without a sensor, the
  constraint force on the joints (-qfrc_constraint). (f_e, 0, 0): the half is told nothing about the
  environment's stiffness or position;
- `command`: `substeps` mj_step calls of dt / substeps; on each axis the impedance command
  F_i = f0_i - c_i v_i - k_i x_i (engine/period.py) as a generalized force (qfrc_applied) saturated
  at that axis's force limit. Under "sampled" rendering (c = k = 0) F is held over the period; under
  "ideal-servo" an axis's damping c_i acts on its end-of-sub-step velocity (added to the joint's
  damping, integrated implicitly by MuJoCo's implicit integrators, as the built-in plants' backward
  Euler does) and its spring on the sub-step's start; above the limit the clamped force is held
  instead. Forces logged are averages over the period (impulse / dt): f_e = -qfrc_constraint of
  each sub-step on the axes' joints.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..core.jitcache import configure_cache
from ..core.layout import D_FMAX, DEVICE_STRIDE, P_DT, P_NDOF, P_SAMPLED, P_SLAVE, SE_WIDTH
from .base import PlantConfigError
from .builtin import plant_blocks
from .mujoco import MujocoPlant, force_sensor_id, import_mujoco, joint_names, load_model


configure_cache()


# The arithmetic of a command's sub-step, compiled: per axis a handful of flops, which as NumPy
# operations on arrays of 1-3 elements cost ~25 temporaries (~15 us) per sub-step against MuJoCo's
# own ~5 us step. The same IEEE operations in the same order as element-wise NumPy, so the same
# doubles (the cross-check and dry-run tests compare traces bit for bit). A call from Python costs
# ~0.2 us plus ~0.14 us an array argument (measured: 1 array 0.36 us, 14 arrays 2.16 us), more
# than the arithmetic: hence the arrays packed by role (cmd, idx, lim, work) and one call between
# two sub-steps (servo_between), not two.
W_IMPLICIT, W_HELD, W_SPRING, W_APPLIED, W_CONSTRAINT = range(5)  # the rows of `work`, per axis


@njit(cache=True, nogil=True)
def servo_load(cmd, qpos, qvel, idx, lim, dof_damping, qfrc_applied, work):
    """Before a sub-step: each axis's impedance command F = f0 - c v - k x at the sub-step's start
    (cmd rows f0, c, k; idx rows the joints' qpos address and dof; lim rows the force limit f_max
    [N] and the joint's own damping b0 [N s/m]). An axis whose damping is integrated implicitly
    (c != 0, F finite, |F| <= f_max) gets c added to its joint damping b0 and its spring f0 - k x
    applied; the others hold their force clamped at the limit (a non-finite F: zero). work rows
    W_IMPLICIT, W_HELD, W_SPRING: implicit?, the held force, the spring, for servo_accumulate."""
    for i in range(idx.shape[1]):
        x, v = qpos[idx[0, i]], qvel[idx[1, i]]
        f0, c, k, f_max = cmd[0, i], cmd[1, i], cmd[2, i], lim[0, i]
        f = f0 - c * v - k * x
        finite = math.isfinite(f)
        implicit = c != 0.0 and finite and abs(f) <= f_max
        held = min(max(f, -f_max), f_max) if finite else 0.0
        spring = f0 - k * x
        dof_damping[idx[1, i]] = lim[1, i] + (c if implicit else 0.0)
        qfrc_applied[idx[1, i]] = spring if implicit else held
        work[W_IMPLICIT, i], work[W_HELD, i], work[W_SPRING, i] = 1.0 if implicit else 0.0, held, spring


@njit(cache=True, nogil=True)
def servo_accumulate(cmd, qvel, qfrc_constraint, idx, work):
    """After the sub-step: add the force the servo applied over it to work[W_APPLIED] (the spring
    minus c times the end-of-step velocity, or the held force) and the constraint force on each
    axis, -qfrc_constraint, to work[W_CONSTRAINT] [N]."""
    for i in range(idx.shape[1]):
        dof = idx[1, i]
        work[W_APPLIED, i] += work[W_SPRING, i] - cmd[1, i] * qvel[dof] if work[W_IMPLICIT, i] != 0.0 else work[W_HELD, i]
        work[W_CONSTRAINT, i] += -qfrc_constraint[dof]


@njit(cache=True, nogil=True)
def servo_between(cmd, qpos, qvel, qfrc_constraint, idx, lim, dof_damping, qfrc_applied, work):
    """Between two sub-steps: servo_accumulate of the one just taken, then servo_load of the next,
    in one call from Python."""
    servo_accumulate(cmd, qvel, qfrc_constraint, idx, work)
    servo_load(cmd, qpos, qvel, idx, lim, dof_damping, qfrc_applied, work)


class MujocoCartesianPlant(MujocoPlant):
    """The slave's n axes as n slide joints of a MuJoCo model (see the module docstring)."""

    log_columns = ("x", "v", "f_e")
    port_model = True  # the scenario's slave device (mass, viscosity per axis) is the nominal model of each joint

    # the scenario field naming the joints (errors name it): the list, or MujocoSlavePlant's one joint
    joints_field = "environment.mujoco.joints"

    def __init__(self, spec, p: np.ndarray, substeps: int):
        """spec: scenario.config.MujocoModel (its `joints`); p: the run's parameters
        (core/layout.PARAMS); substeps: physics steps per control period."""
        mujoco = self._mj = import_mujoco()
        # the built-in slave's encoder model (plants/builtin.device_read), compiled: this module
        # compiles its sub-step arithmetic anyway, and interpreted it was ~4 us of every read
        self._device_read = plant_blocks(compiled=True)["device_read"]
        self.spec = spec
        self.p = p
        self.ndof = nd = int(p[P_NDOF])
        joints = self._joints(spec)
        if len(joints) != nd:
            raise PlantConfigError(f"{self.joints_field} has {len(joints)} names; the scenario has {nd} axes")
        self.model = model = load_model(spec.model)
        jids = []
        for i, name in enumerate(joints):
            field = self._field(i)
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise PlantConfigError(f"{field} {name!r}: not in {spec.model!r} "
                                       f"(joints: {', '.join(joint_names(model)) or 'none'})")
            if model.jnt_type[jid] != mujoco.mjtJoint.mjJNT_SLIDE:
                raise PlantConfigError(f"{field} {name!r}: must be a slide joint (a Cartesian axis)")
            if jid in jids:
                raise PlantConfigError(f"{field} {name!r}: already axis {jids.index(jid)}")
            jids.append(jid)
        self.jids = np.array(jids)
        self.qadr = model.jnt_qposadr[self.jids].astype(np.intp)
        self.dofs = model.jnt_dofadr[self.jids].astype(np.intp)
        self.joint_damping = model.dof_damping[self.dofs].copy()  # the joints' own viscosity [N s/m]
        if model.opt.integrator not in (mujoco.mjtIntegrator.mjINT_IMPLICITFAST, mujoco.mjtIntegrator.mjINT_IMPLICIT):
            raise PlantConfigError(f"environment.mujoco.model {spec.model!r}: needs integrator=\"implicitfast\" or "
                                   f"\"implicit\" (the servo's damping is integrated implicitly)")
        self.sensor = force_sensor_id(model, spec, "'' reads the constraint force on the joints")
        if self.sensor >= 0:
            self.s_adr = int(model.sensor_adr[self.sensor])
            self.s_site = int(model.sensor_objid[self.sensor])
        self.substeps = int(substeps)
        self.dt = float(p[P_DT])
        model.opt.timestep = self.dt / self.substeps
        self.sampled = p[P_SAMPLED] > 0.0
        self.f_max_axes = np.array([p[P_SLAVE + i * DEVICE_STRIDE + D_FMAX] for i in range(nd)], dtype=float)
        self.data = mujoco.MjData(model)
        mujoco.mj_forward(model, self.data)
        self.se = np.zeros(SE_WIDTH * nd)
        self._meas = np.zeros((2, nd))
        self._periods_since_read = 1
        # the servo's arrays (servo_load): the command (f0, c, k), the joints' addresses, limits and
        # own damping per axis, and the sub-steps' work rows
        self._servo_cmd = np.zeros((3, nd))
        self._servo_idx = np.stack([self.qadr, self.dofs])
        self._servo_lim = np.stack([self.f_max_axes, self.joint_damping])
        self._servo_work = np.zeros((5, nd))
        zeros = 0.0 if nd == 1 else np.zeros(nd)
        self._cmd = (zeros, zeros, zeros)
        self._row = ()
        self._fresh = True  # mj_forward has run at the current state

    def _joints(self, spec) -> list[str]:
        return list(spec.joints)

    def _field(self, i: int) -> str:
        return f"{self.joints_field}.{i}"

    def _axes(self, a: np.ndarray):
        """What the Plant interface hands out for per-axis values `a`: a float on one axis, an
        array of the axes on more (plants/base.py, "Axes")."""
        return float(a[0]) if self.ndof == 1 else np.array(a, dtype=float)

    # --- sensing ---------------------------------------------------------------------------------
    def _true_axes(self) -> tuple[np.ndarray, np.ndarray]:
        return self.data.qpos[self.qadr], self.data.qvel[self.dofs]

    def _true(self):
        x, v = self._true_axes()
        return self._axes(x), self._axes(v)

    def read(self, k):
        self._forward()
        span = self.dt * self._periods_since_read
        self._periods_since_read = 0
        x, v = self._true_axes()
        self._device_read(self.p, P_SLAVE, self.se, x, v, span, self.ndof, self._meas[0], self._meas[1])
        self._last_read = (self._axes(self._meas[0]), self._axes(self._meas[1]))
        return self._last_read

    def sensed_force_world(self) -> np.ndarray:
        """The force [N] the tool applies to its environment, in world axes, as the force sensor
        reads it at the current state (its site-frame reading rotated to world)."""
        self._forward()
        d = self.data
        return d.site_xmat[self.s_site].reshape(3, 3) @ d.sensordata[self.s_adr:self.s_adr + 3]

    def _force_axes(self) -> np.ndarray:
        if self.sensor < 0:
            self._forward()
            return -self.data.qfrc_constraint[self.dofs]
        # a slide joint's generalized force from a force f at the tool is its world axis . f
        return self.data.xaxis[self.jids] @ self.sensed_force_world()

    def force_sensor(self, k):
        """The force [N] the slave applies to its environment along each axis, at the current state."""
        return self._axes(self._force_axes())

    def contact(self, k):
        f = self._force_axes()
        z = np.zeros(self.ndof)
        return self._axes(f), self._axes(z), self._axes(z)

    # --- actuation -------------------------------------------------------------------------------
    def command(self, k, f0, c, k_):
        m, d = self.model, self.data
        cmd, idx, lim, work = self._servo_cmd, self._servo_idx, self._servo_lim, self._servo_work
        cmd[0], cmd[1], cmd[2] = f0, c, k_
        work[W_APPLIED:] = 0.0  # the sub-steps' applied and constraint forces [N], summed
        self._cmd = (f0, c, k_)
        self._periods_since_read += 1
        x0, v0 = self._true_axes()
        x0, v0 = self._axes(x0), self._axes(v0)  # copies: qpos/qvel move on below
        qpos, qvel, damping, applied, constraint = d.qpos, d.qvel, m.dof_damping, d.qfrc_applied, d.qfrc_constraint
        mj_step = self._mj.mj_step
        servo_load(cmd, qpos, qvel, idx, lim, damping, applied, work)
        for _ in range(self.substeps - 1):
            mj_step(m, d)
            servo_between(cmd, qpos, qvel, constraint, idx, lim, damping, applied, work)
        mj_step(m, d)
        servo_accumulate(cmd, qvel, constraint, idx, work)
        m.dof_damping[self.dofs] = self.joint_damping
        self._fresh = False
        n = self.substeps
        self._row = (x0, v0, self._axes(work[W_CONSTRAINT] / n))
        self._last_force = self._axes(work[W_APPLIED] / n)
        return self._last_force

    def state(self):
        return self._true()

    def close(self):
        self.data.qfrc_applied[self.dofs] = 0.0
        self.model.dof_damping[self.dofs] = self.joint_damping


class MujocoSlavePlant(MujocoCartesianPlant):
    """The 1-DOF slave: one slide joint of a MuJoCo model (environment.mujoco.joint, default
    "slide" of `slide-wall`) is the slave axis -- the Cartesian stage of one axis, the same per-axis
    period (the module docstring)."""

    joints_field = "environment.mujoco.joint"

    def _joints(self, spec) -> list[str]:
        return [spec.joint]

    def _field(self, i: int) -> str:
        return self.joints_field
