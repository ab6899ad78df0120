"""A slave plant simulated by MuJoCo: the tool of an arm, driven by task-space impedance.

The slave axis is the motion of a site on the tool (environment.mujoco.site) along a world
direction (environment.mujoco.axis); x = 0 at the model's "home" keyframe (or qpos0). The arm's
joint torques are, once per control period (a robot's torque interface runs at the control rate),

    tau = J^T F + qfrc_bias + N^T (-D_null qdot)                                   (A1)

with J the 6 x nv task Jacobian of the site in the task frame: rows e_1 = axis, e_2, e_3 (an
orthonormal completion) for the position, then world x, y, z for the orientation; qfrc_bias the
Coriolis, centrifugal and gravity forces (MuJoCo's inverse-dynamics bias at the current state),
so gravity is compensated; N = I - J^+ J the null-space projector of the minimum-norm inverse
J^+ = J^T (J J^T)^-1 with D_null the model's null-space damping; and the task wrench F

    F_i = f (the controller's command)                 for the commanded rows (COMMANDED_ROWS)
    F_i = -K_i e_i - B_i (J qdot)_i                    for the held rows                  (A2)

where e is the pose error from home (position along e_1..e_3; orientation as the rotation vector
of R R_home^T, small-angle: e_rot = 1/2 sum_j R_home[:, j] x R[:, j])
and K, B the model's task stiffness and damping (custom numerics task_stiffness, task_damping,
null_damping in the MJCF). Extending to three teleoperated axes is a change of COMMANDED_ROWS
(rows 0, 1, 2) and of what the half hands the plant (three commands instead of one).

Within the period the commanded force is rendered in each of the `substeps` physics steps as the
1-DOF MuJoCo plant does (plants/mujoco.py): under "sampled" rendering the half's command (F, 0, 0)
is held; under "ideal-servo" f = f0 - c v - k x is evaluated per sub-step on the tool's axis
velocity v = J_1 qdot and position x = x_k + J_1 (q - q_k) (the period's Jacobian), both
saturated at the slave's force limit; the held part of (A1) is held over the period.

What the half sees is what a robot reports: the site's position and velocity along the axis
(through the slave's encoder model, plants/builtin.device_read) and the tool's force/torque
sensor rotated to world and projected on the axis (the force the tool applies to its environment
along +x). Logged f_e is the truth: the contact normal forces on the tool's geoms along the axis,
averaged over the period.
"""

from __future__ import annotations

import numpy as np

from ..core.layout import D_FMAX, P_DT, P_SAMPLED, P_SLAVE, SE_WIDTH
from .base import PlantConfigError
from .mujoco import MujocoPlant, import_mujoco, load_model

# task rows: 0-2 position along (axis, e_2, e_3), 3-5 orientation about world x, y, z
COMMANDED_ROWS = (0,)
HELD_ROWS = tuple(i for i in range(6) if i not in COMMANDED_ROWS)
COMMANDED_ROWS_INDEX = list(COMMANDED_ROWS)


def task_frame(axis) -> np.ndarray:
    """3 x 3 rotation whose first row is the unit `axis`, the others an orthonormal completion."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    helper = np.array([0.0, 0.0, 1.0]) if abs(a[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e2 = np.cross(helper, a)
    e2 /= np.linalg.norm(e2)
    return np.vstack([a, e2, np.cross(a, e2)])


def orientation_error(R: np.ndarray, R_home: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Rotation vector (small-angle) that takes R_home to R, in the world frame [rad]:
    1/2 sum_j R_home[:, j] x R[:, j], i.e. the vee of the skew part of A = R R_home^T (for
    R = exp([w]) R_home, A = I + [w] + O(w^2)). Written into `out` (3 values) if given.
    (np.cross costs 15 us a call; this about 1 us: the six entries as Python floats, the same
    IEEE subtractions and halvings as on NumPy scalars.)"""
    a = (R @ R_home.T).ravel().tolist()
    if out is None:
        out = np.empty(3)
    out[0] = 0.5 * (a[7] - a[5])
    out[1] = 0.5 * (a[2] - a[6])
    out[2] = 0.5 * (a[3] - a[1])
    return out


def _custom(model, mujoco, name: str, n: int, where: str) -> np.ndarray:
    nid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    if nid < 0:
        raise PlantConfigError(f"{where}: the model has no <numeric name={name!r}> (the arm's task-space gains; "
                               f"see plants/models/arm7-wall.xml)")
    adr, size = int(model.numeric_adr[nid]), int(model.numeric_size[nid])
    if size != n:
        raise PlantConfigError(f"{where}: <numeric name={name!r}> must have {n} values (has {size})")
    vals = np.array(model.numeric_data[adr:adr + n], dtype=float)
    if not np.all(np.isfinite(vals) & (vals >= 0)):
        raise PlantConfigError(f"{where}: <numeric name={name!r}> values must be finite and >= 0")
    return vals


class MujocoArmPlant(MujocoPlant):
    """The slave axis as a tool site of a MuJoCo arm under task-space impedance (module docstring)."""

    log_columns = ("x", "v", "f_e")
    port_model = True  # the scenario's slave device (mass, viscosity) is a nominal model of the tool's axis

    def __init__(self, spec, p: np.ndarray, substeps: int):
        mujoco = self._mj = import_mujoco()
        self.spec = spec
        self.p = p
        self.model = model = load_model(spec.model)
        where = f"environment.mujoco.model {spec.model!r}"
        self.site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, spec.site)
        if self.site < 0:
            names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, i) or f"#{i}" for i in range(model.nsite)]
            raise PlantConfigError(f"environment.mujoco.site {spec.site!r}: not in {spec.model!r} "
                                   f"(sites: {', '.join(names) or 'none'})")
        if model.nu != 0:
            raise PlantConfigError(f"{where}: has actuators; the arm plant applies joint torques itself (remove them)")
        if model.nv != model.nq or model.nv < 6:
            raise PlantConfigError(f"{where}: the arm plant needs hinge/slide joints only, at least 6 "
                                   f"(has nq = {model.nq}, nv = {model.nv})")
        if model.opt.integrator not in (mujoco.mjtIntegrator.mjINT_IMPLICITFAST, mujoco.mjtIntegrator.mjINT_IMPLICIT):
            raise PlantConfigError(f"{where}: needs integrator=\"implicitfast\" or \"implicit\"")
        self.k_task = _custom(model, mujoco, "task_stiffness", 6, where)
        self.b_task = _custom(model, mujoco, "task_damping", 6, where)
        self.d_null = float(_custom(model, mujoco, "null_damping", 1, where)[0])
        self.sensor = -1
        if spec.force_sensor:
            sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, spec.force_sensor)
            if sid < 0:
                names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, i) or f"#{i}" for i in range(model.nsensor)]
                raise PlantConfigError(f"environment.mujoco.force_sensor {spec.force_sensor!r}: not in {spec.model!r} "
                                       f"(sensors: {', '.join(names) or 'none'}; '' reads the tool's contact forces)")
            if model.sensor_type[sid] != mujoco.mjtSensor.mjSENS_FORCE:
                raise PlantConfigError(f"environment.mujoco.force_sensor {spec.force_sensor!r}: must be a force sensor")
            self.sensor = sid
            self.s_adr = int(model.sensor_adr[sid])
            self.s_site = int(model.sensor_objid[sid])
        # the geoms of the tool: those of the site's body and its descendants (contacts with the world)
        body = int(model.site_bodyid[self.site])
        tool_bodies = {body}
        for b in range(model.nbody):
            a = b
            while a > 0 and a not in tool_bodies:
                a = int(model.body_parentid[a])
            if a in tool_bodies:
                tool_bodies.add(b)
        self.tool_geoms = {g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in tool_bodies}

        self.substeps = int(substeps)
        self.dt = float(p[P_DT])
        model.opt.timestep = self.dt / self.substeps
        self.sampled = p[P_SAMPLED] > 0.0
        self.f_max = float(p[P_SLAVE + D_FMAX])
        self.E = task_frame(spec.axis)
        self.axis = self.E[0].copy()
        self.data = d = mujoco.MjData(model)
        key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
        if key >= 0:
            mujoco.mj_resetDataKeyframe(model, d, key)
        mujoco.mj_forward(model, d)
        # views into MjData (the bindings build a new view per attribute access: ~1 us each)
        self._xpos = d.site_xpos[self.site]
        self._xmat = d.site_xmat[self.site].reshape(3, 3)
        self._qpos, self._qvel, self._bias, self._applied = d.qpos, d.qvel, d.qfrc_bias, d.qfrc_applied
        self.p_home = self._xpos.copy()
        self.R_home = self._xmat.copy()
        self.jacp = np.zeros((3, model.nv))
        self.jacr = np.zeros((3, model.nv))
        self.J = np.zeros((6, model.nv))
        self._cf = np.zeros(6)
        self._cf3 = self._cf[:3]  # the force part of mj_contactForce's wrench (a view)
        self.se = np.zeros(SE_WIDTH)
        self._periods_since_read = 1
        self._cmd = (0.0, 0.0, 0.0)
        self._row = ()
        self._fresh = True
        # Per-period work space (docs/plants.md, "The arm node's period"): the period's arithmetic
        # writes into these instead of allocating temporaries -- the same NumPy operations on the
        # same operands, so the same doubles.
        nv = model.nv
        self._xv = None  # (x, v) along the axis at the current forwarded state; jacp, jacr, _dp at it
        self._dp = np.zeros(3)  # site position - home
        self._err = np.zeros(6)  # the pose error e of (A2)
        self._Jqd = np.zeros(6)  # J qdot
        self._F = np.zeros(6)  # the task wrench of (A2)
        self._tau_d = np.zeros(nv)  # -D_null qdot
        self._y = np.zeros(6)
        self._y_rhs = np.zeros(6)
        self._tau_held = np.zeros(nv)
        self._tau_tmp = np.zeros(nv)
        self._j1 = self.J[COMMANDED_ROWS[0]]  # views: the commanded row of J, its blocks, e's
        self._J_pos, self._J_rot = self.J[:3], self.J[3:]
        self._err_pos, self._err_rot = self._err[:3], self._err[3:]
        self._neg_k = -self.k_task
        self._neg_d_null = -self.d_null
        self._fs_site = self._fs_R = None
        if self.sensor >= 0:  # views into MjData (its buffers are allocated once per MjData)
            self._fs_site = d.sensordata[self.s_adr:self.s_adr + 3]
            self._fs_R = d.site_xmat[self.s_site].reshape(3, 3)
        self._tool_geom = [g in self.tool_geoms for g in range(model.ngeom)]
        self._warnings = d.warning.number  # a view: mj_checkPos/mj_checkVel count their resets here
        self._w_qpos, self._w_qvel = int(mujoco.mjtWarning.mjWARN_BADQPOS), int(mujoco.mjtWarning.mjWARN_BADQVEL)

    # --- kinematics ----------------------------------------------------------------------------
    def _jacobian(self) -> np.ndarray:
        """The task Jacobian J (6 x nv) at the current (forwarded) state: rows of (A1)."""
        self._true()  # jacp, jacr at this state
        np.matmul(self.E, self.jacp, out=self._J_pos)
        self._J_rot[:] = self.jacr
        return self.J

    def _true(self) -> tuple[float, float]:
        """(x, v) of the site along the axis at the current (forwarded) state; computed once per
        state (read and command of a period ask at the same state), with the site's Jacobians."""
        xv = self._xv
        if xv is None or not self._fresh:
            dp = self._dp
            np.subtract(self._xpos, self.p_home, out=dp)
            x = float(self.axis @ dp)
            self._mj.mj_jacSite(self.model, self.data, self.jacp, self.jacr, self.site)
            xv = self._xv = (x, float(self.axis @ (self.jacp @ self._qvel)))
        return xv

    def _contact_force(self) -> float:
        """Sum of the contact forces the tool's geoms apply to the world along +axis [N] (last step)."""
        d, mj = self.data, self._mj
        tool = self._tool_geom
        cf, cf3 = self._cf, self._cf3
        f = 0.0
        for i in range(d.ncon):
            c = d.contact[i]
            t1, t2 = tool[c.geom1], tool[c.geom2]
            if t1 == t2:
                continue
            mj.mj_contactForce(self.model, d, i, cf)
            # the force on geom2 from geom1, along the contact normal (frame row 0, geom1 -> geom2)
            f_world = c.frame.reshape(3, 3).T @ cf3
            f += float(self.axis @ f_world) * (1.0 if t1 else -1.0)
        return f

    def force_sensor(self, k):
        """The force [N] the tool applies to its environment along +axis, as its F/T sensor reads it."""
        self._forward()
        if self.sensor < 0:
            return self._contact_force()
        return float(self.axis @ (self._fs_R @ self._fs_site))

    # --- actuation -----------------------------------------------------------------------------
    def held_torques(self) -> tuple[np.ndarray, np.ndarray]:
        """(tau_held, J_1): the torques of (A1) without the commanded rows, and the commanded
        row's Jacobian, at the current (forwarded) state. Both are the plant's work arrays (valid
        until the state changes): copy them to keep them."""
        J = self._jacobian()
        qd = self._qvel
        err, F, Jqd = self._err, self._F, self._Jqd
        np.matmul(self.E, self._dp, out=self._err_pos)  # _dp: site - home at this state (_true)
        orientation_error(self._xmat, self.R_home, self._err_rot)
        np.matmul(J, qd, out=Jqd)
        np.multiply(self.b_task, Jqd, out=Jqd)
        np.multiply(self._neg_k, err, out=F)
        np.subtract(F, Jqd, out=F)  # (A2), held rows: -K e - B (J qdot)
        for i in COMMANDED_ROWS:
            F[i] = 0.0
        # null-space damping N^T (-D qd), N = I - J^+ J, J^+ = J^T (J J^T)^-1: tau_d - J^T (J J^T)^-1 J tau_d
        # (Cholesky with a floor on the diagonal: near a singular pose J J^T is damped, not inverted)
        tau_d, y, rhs = self._tau_d, self._y, self._y_rhs
        np.multiply(self._neg_d_null, qd, out=tau_d)
        JJt = J @ J.T
        self._mj.mju_cholFactor(JJt, 1e-10)
        np.matmul(J, tau_d, out=rhs)
        self._mj.mju_cholSolve(y, JJt, rhs)
        Jt = J.T
        tau, tmp = self._tau_held, self._tau_tmp
        np.matmul(Jt, F, out=tau)
        np.add(tau, self._bias, out=tau)
        np.add(tau, tau_d, out=tau)
        np.matmul(Jt, y, out=tmp)
        np.subtract(tau, tmp, out=tau)  # J^T F + qfrc_bias + tau_d - J^T y, left to right
        return tau, self._j1

    def command(self, k, f0, c, k_):
        mj, m, d = self._mj, self.model, self.data
        self._forward()
        self._cmd = (f0, c, k_)
        self._periods_since_read += 1
        x0, v0 = self._true()
        tau_held, j1 = self.held_torques()
        qpos, qvel, applied = self._qpos, self._qvel, self._applied
        servo = not (c == 0.0 and k_ == 0.0)
        q0 = qpos.copy() if servo else None
        push = self._tau_tmp  # j1 f (tau_held's scratch is free now)
        f = self._saturate(f0)
        fa_sum = 0.0
        fe_sum = 0.0
        for i in range(self.substeps):
            if servo:
                f = self._saturate(f0 - c * float(j1 @ qvel) - k_ * (x0 + float(j1 @ (qpos - q0))))
            # set every sub-step, also for a held command: MuJoCo's reset of a bad state zeroes qfrc_applied
            np.multiply(j1, f, out=push)
            np.add(tau_held, push, out=applied)
            if i == 0:  # the state is forwarded (self._forward above): its first step needs no forward
                self._step_forwarded()
            else:
                mj.mj_step(m, d)
            fa_sum += f
            if d.ncon:
                fe_sum += self._contact_force()
        self._fresh = False
        self._xv = None
        n = self.substeps
        self._row = (x0, v0, fe_sum / n)
        self._last_force = fa_sum / n
        return self._last_force

    def _step_forwarded(self) -> None:
        """One mj_step from a state that mj_forward has already computed at this qpos, qvel (only
        qfrc_applied changed since). mj_step is checkPos, checkVel, forward, checkAcc, integrate;
        forward's position and velocity stages at an unchanged qpos, qvel give the same doubles
        again, so mj_step2 (actuation, acceleration, constraint, acceleration sensors, checkAcc,
        integrate) finishes the same step without recomputing them (measured: 2.6 us instead of
        8.1 us). If the checks reset the data (a NaN or huge qpos/qvel), the reset state is
        forwarded first, as mj_step would."""
        mj, m, d, wn = self._mj, self.model, self.data, self._warnings
        bad = wn[self._w_qpos] + wn[self._w_qvel]
        mj.mj_checkPos(m, d)
        mj.mj_checkVel(m, d)
        if wn[self._w_qpos] + wn[self._w_qvel] != bad:
            mj.mj_forward(m, d)
        mj.mj_step2(m, d)

    def state(self):
        self._forward()
        return self._true()

    def effective_mass_kg(self) -> float:
        """Lambda_11 = [(J M^-1 J^T)^-1]_11 at the current state: the tool's inertia along the axis
        with the held rows held rigidly (the nominal slave mass of a scenario on this arm)."""
        self._forward()
        M = np.zeros((self.model.nv, self.model.nv))
        self._mj.mj_fullM(self.model, self.data, M)
        J = self._jacobian()
        return float(np.linalg.inv(J @ np.linalg.solve(M, J.T))[0, 0])

    def close(self):
        self.data.qfrc_applied[:] = 0.0
