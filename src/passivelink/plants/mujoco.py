"""Slave plants simulated by MuJoCo: what they share, and the MJCF values the cross-check needs.

The plants: one slide joint per slave axis (plants/mujoco_cartesian.py: MujocoCartesianPlant, and
MujocoSlavePlant, its 1-DOF case on environment.mujoco.joint), an arm's tool
(plants/mujoco_arm.py). Needs the optional extra `passivelink[mujoco]` (the `mujoco-core` package,
imported as `mujoco`); it is imported only when a plant is built, so the core install does not need
it. What the joint plants do per period (the Plant contract, plants/base.py), on each joint:

- `read`: mj_forward at the current state, then the joint's position and velocity through the
  slave's encoder model (plants/builtin.device_read, the built-in slave's sensing);
- `force_sensor` / `contact`: what the rig's force sensor reads at the sample instant -- the named
  3-axis force sensor, rotated to world and projected on the joint axis (the force the slave applies
  to its environment along +x), or, without a sensor, the constraint force on the joint
  (-qfrc_constraint). Nothing about the environment's stiffness or position is handed to the half;
- `command`: `substeps` mj_step calls of dt / substeps each, the actuator force applied as a
  generalized force on the joint (qfrc_applied) and saturated at the slave's force limit. Under
  "sampled" rendering the half's command is (F, 0, 0), held over the period (zero-order hold);
  under "ideal-servo" the plant renders F = f0 - c v' - k x in every sub-step, the damping on
  the end-of-sub-step velocity v' (added to the joint's damping, which MuJoCo's implicit
  integrators integrate implicitly, as the built-in plants' backward Euler does) and the spring
  on the sub-step's start (explicit); above the force limit the clamped force is held instead. The forces logged are averages over
  the period (impulse / dt), like the built-in plants': f_e = -qfrc_constraint of each sub-step.

MJCF values the cross-check needs are computed here, not typed by hand: `kelvin_voigt_solref`
(for a contact of any normal: the n-DOF Cartesian slave, plants/mujoco_cartesian.py, uses it too).
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path

import numpy as np

from ..core.layout import P_SLAVE
from .base import Plant, PlantConfigError
from .builtin import device_read_1dof

MODELS_PACKAGE = "passivelink.plants.models"


def import_mujoco():
    """The `mujoco` module, or a one-line error saying how to install it."""
    try:
        import mujoco  # lazy: optional extra passivelink[mujoco] (mujoco-core)
    except ImportError:
        raise PlantConfigError("environment.kind 'mujoco' needs MuJoCo: pip install 'passivelink[mujoco]' "
                               "(the mujoco-core package)") from None
    return mujoco


def shipped_models() -> list[str]:
    """Names of the MJCF models shipped with passivelink (plants/models/*.xml)."""
    return sorted(p.name[:-4] for p in resources.files(MODELS_PACKAGE).iterdir() if p.name.endswith(".xml"))


def model_path(name: str) -> Path:
    """An MJCF file: a shipped model's name, or a path."""
    if "/" not in name and not name.endswith(".xml"):
        if name not in shipped_models():
            raise PlantConfigError(f"environment.mujoco.model {name!r}: no such shipped model "
                                   f"(shipped: {', '.join(shipped_models())}; or give a path to an MJCF file)")
        return Path(str(resources.files(MODELS_PACKAGE) / f"{name}.xml"))
    path = Path(name)
    if not path.is_file():
        raise PlantConfigError(f"environment.mujoco.model {name!r}: no such file")
    return path


def load_model(name: str):
    mujoco = import_mujoco()
    path = model_path(name)
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:  # MuJoCo's XML and compile errors
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise PlantConfigError(f"environment.mujoco.model {name!r}: MuJoCo cannot load it ({first})") from None


def _names(model, obj) -> list[str]:
    mujoco = import_mujoco()
    n = {mujoco.mjtObj.mjOBJ_JOINT: model.njnt, mujoco.mjtObj.mjOBJ_SENSOR: model.nsensor}[obj]
    return [mujoco.mj_id2name(model, obj, i) or f"#{i}" for i in range(n)]


def joint_names(model) -> list[str]:
    """The model's joint names (for error messages)."""
    return _names(model, import_mujoco().mjtObj.mjOBJ_JOINT)


def force_sensor_id(model, spec, without: str) -> int:
    """The id of the force sensor spec.force_sensor names (-1 for ""), or a one-line error naming
    environment.mujoco.force_sensor; `without` says what "" reads instead."""
    mujoco = import_mujoco()
    if not spec.force_sensor:
        return -1
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, spec.force_sensor)
    if sid < 0:
        raise PlantConfigError(f"environment.mujoco.force_sensor {spec.force_sensor!r}: not in {spec.model!r} "
                               f"(sensors: {', '.join(_names(model, mujoco.mjtObj.mjOBJ_SENSOR)) or 'none'}; "
                               f"{without})")
    if model.sensor_type[sid] != mujoco.mjtSensor.mjSENS_FORCE:
        raise PlantConfigError(f"environment.mujoco.force_sensor {spec.force_sensor!r}: must be a force sensor")
    return int(sid)


def contact_force_scale(model, pair: int = 0, probe_m: float = 1e-3) -> float:
    """s [kg] of contact pair `pair` such that its normal force is s (k_ref r + b_ref v) under a
    direct solref (-k_ref, -b_ref) and impedance 1e-4: measured on a copy of the model, with solref
    (-1, 0), at a penetration r = probe_m along the contact normal, reached by moving the tool (the
    pair's geom on a moving body) from qpos0 along the normal through its joints (the least-squares
    joint step of the tool point's translational Jacobian; exact for slide joints, i.e. the 1-DOF
    carriage and the Cartesian stage). (MuJoCo takes s from the bodies' inverse weights, which are
    not the mass along the normal in general: 3 m for one slide joint, m for three.)"""
    mujoco = import_mujoco()
    m = model.__copy__() if hasattr(model, "__copy__") else model
    saved = (m.pair_solref[pair].copy(), m.pair_solimp[pair].copy())
    try:
        m.pair_solref[pair] = (-1.0, 0.0)
        m.pair_solimp[pair, :2] = (1e-4, 1e-4)
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        # move the tool along the contact normal until the pair touches, then probe_m deeper
        g1, g2 = int(m.pair_geom1[pair]), int(m.pair_geom2[pair])
        fromto = np.zeros(6)
        dist = mujoco.mj_geomDistance(m, d, g1, g2, 1.0, fromto)
        tool_first = m.geom_bodyid[g1] != 0  # the geom on a moving body; the other is the world's
        tool_point, other_point = (fromto[:3], fromto[3:]) if tool_first else (fromto[3:], fromto[:3])
        normal = other_point - tool_point
        normal /= np.linalg.norm(normal)
        jacp = np.zeros((3, m.nv))
        tool = g1 if tool_first else g2
        mujoco.mj_jac(m, d, jacp, None, tool_point, int(m.geom_bodyid[tool]))
        dq = np.linalg.lstsq(jacp, normal * (dist + probe_m), rcond=None)[0]
        mujoco.mj_integratePos(m, d.qpos, dq, 1.0)
        mujoco.mj_forward(m, d)
        f = 0.0
        wrench = np.zeros(6)
        for i in range(d.ncon):
            if {int(d.contact[i].geom1), int(d.contact[i].geom2)} == {g1, g2}:
                mujoco.mj_contactForce(m, d, i, wrench)
                f += wrench[0]  # the normal force (contact frame row 0)
    finally:
        m.pair_solref[pair], m.pair_solimp[pair] = saved
    return f / probe_m


def kelvin_voigt_solref(model, stiffness_N_per_m: float, damping_Ns_per_m: float, pair: int = 0) -> tuple[float, float]:
    """The direct solref (-k_ref, -b_ref) that makes contact pair `pair` (with solimp d = 1e-4) the
    Kelvin-Voigt wall f_e = K d + B d' of blocks/environment.wall_force."""
    s = contact_force_scale(model, pair)
    return -stiffness_N_per_m / s, -damping_Ns_per_m / s


class MujocoPlant(Plant):
    """What the MuJoCo slaves share (MujocoSlavePlant: a joint; plants/mujoco_arm.MujocoArmPlant: an
    arm's tool): forwarding the model once per state, reading the axis through the encoder model,
    saturation, coasting, the logged row. A subclass gives _true(), force_sensor and command."""

    _read_work = None  # device_read_1dof's arrays, made on the first read
    _xv = None  # what a subclass caches per forwarded state (plants/mujoco_arm.py): dropped on forwarding

    def _forward(self):
        if not self._fresh:
            self._mj.mj_forward(self.model, self.data)
            self._fresh = True
            self._xv = None

    def read(self, k):
        self._forward()
        span = self.dt * self._periods_since_read
        self._periods_since_read = 0
        x, v = self._true()
        work = self._read_work
        if work is None:
            work = self._read_work = tuple(np.zeros((4, 1)))
        self._last_read = device_read_1dof(self.p, P_SLAVE, self.se, x, v, span, work)
        return self._last_read

    def _saturate(self, f: float) -> float:
        if not math.isfinite(f):
            return 0.0
        return max(-self.f_max, min(self.f_max, f))

    def coast(self, k):
        self.contact(k)
        return self.command(k, *self._cmd)

    def log_values(self):
        return self._row
