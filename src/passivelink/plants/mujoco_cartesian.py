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
# own ~7 us step. The same IEEE operations in the same order as element-wise NumPy, so the same
# doubles (the cross-check and dry-run tests compare traces bit for bit).
@njit(cache=True, nogil=True)
def servo_load(f0, c, k, qpos, qvel, qadr, dofs, f_max, b0, dof_damping, qfrc_applied, sub):
    """Before a sub-step: each axis's impedance command F = f0 - c v - k x at the sub-step's start.
    An axis whose damping is integrated implicitly (c != 0, F finite, |F| within the force limit)
    gets c added to its joint damping b0 and its spring f0 - k x applied; the others hold their
    force clamped at the limit (a non-finite F: zero). sub[0] = implicit?, sub[1] = the held force,
    sub[2] = the spring, per axis, for servo_accumulate."""
    for i in range(dofs.shape[0]):
        x, v = qpos[qadr[i]], qvel[dofs[i]]
        f = f0[i] - c[i] * v - k[i] * x
        finite = math.isfinite(f)
        implicit = c[i] != 0.0 and finite and abs(f) <= f_max[i]
        held = min(max(f, -f_max[i]), f_max[i]) if finite else 0.0
        spring = f0[i] - k[i] * x
        dof_damping[dofs[i]] = b0[i] + (c[i] if implicit else 0.0)
        qfrc_applied[dofs[i]] = spring if implicit else held
        sub[0, i], sub[1, i], sub[2, i] = 1.0 if implicit else 0.0, held, spring


@njit(cache=True, nogil=True)
def servo_accumulate(c, qvel, qfrc_constraint, dofs, sub, sums):
    """After the sub-step: add the force the servo applied over it to sums[0] (the spring minus c
    times the end-of-step velocity, or the held force) and the constraint force on each axis,
    -qfrc_constraint, to sums[1] [N]."""
    for i in range(dofs.shape[0]):
        sums[0, i] += sub[2, i] - c[i] * qvel[dofs[i]] if sub[0, i] != 0.0 else sub[1, i]
        sums[1, i] += -qfrc_constraint[dofs[i]]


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
        self._f0, self._c, self._k = np.zeros(nd), np.zeros(nd), np.zeros(nd)  # the command, per axis
        self._substep = np.zeros((3, nd))  # servo_load -> servo_accumulate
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
        f0a, ca, ka = self._f0, self._c, self._k
        f0a[:], ca[:], ka[:] = f0, c, k_
        self._cmd = (f0, c, k_)
        self._periods_since_read += 1
        x0, v0 = self._true_axes()
        x0, v0 = self._axes(x0), self._axes(v0)  # copies: qpos/qvel move on below
        sums = np.zeros((2, self.ndof))  # the sub-steps' applied and constraint forces [N]
        ax = (self.qadr, self.dofs, self.f_max_axes, self.joint_damping)
        sub = self._substep  # implicit?, held force, spring per axis
        qpos, qvel, damping, applied, constraint = d.qpos, d.qvel, m.dof_damping, d.qfrc_applied, d.qfrc_constraint
        mj_step = self._mj.mj_step
        for _ in range(self.substeps):
            servo_load(f0a, ca, ka, qpos, qvel, *ax, damping, applied, sub)
            mj_step(m, d)
            servo_accumulate(ca, qvel, constraint, self.dofs, sub, sums)
        m.dof_damping[self.dofs] = self.joint_damping
        self._fresh = False
        n = self.substeps
        self._row = (x0, v0, self._axes(sums[1] / n))
        self._last_force = self._axes(sums[0] / n)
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
