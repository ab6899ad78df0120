"""The built-in 1-DOF plants: the master device held by the operator, the slave device against walls.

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

import numpy as np

from ..blocks.device import actuated_step
from ..blocks.environment import environment_force, wall_terms
from ..blocks.operator import hand_step
from ..blocks.sensors import sense
from ..core.jit import jitable
from ..core.layout import (
    D_ENC_RES, D_FMAX, D_MASS, D_VEL_ALPHA, D_VISC, DEVICE, P_DT, P_MASTER, P_OP_B, P_OP_HAND, P_OP_K,
    P_SLAVE, P_SUBSTEPS, SE_WIDTH,
)
from .base import Plant


@jitable
def device_read(p, d, se, x, v, span):
    """Measured (x [m], v [m/s]) of the device whose DEVICE block starts at p[d]; span [s] is the
    time since the previous reading (dt, or longer after a stall in a live run)."""
    return sense(se, x, v, p[d + D_ENC_RES], p[d + D_VEL_ALPHA], span)


@jitable
def slave_contact(p, x, v):
    """What the built-in slave plant tells its controller about the contact over the next period:
    (e0, ec, ek) with f_e = e0 + ec v' + ek x'. Only what a rig can measure: its force sensor's
    reading at the sample instant (the wall force at the state (x, v)), held, and 0, 0 -- not the
    walls' impedance, which no physics engine or real robot hands its controller."""
    return environment_force(p, x, v), 0.0, 0.0


@jitable
def slave_contact_step(p, x, v, f0, c, k, dt):
    """Advance the slave by dt against the walls, the contact integrated implicitly.

    Returns (x', v', actuator force, f_e applied over the step). If the linear wall model would
    pull the slave (it leaves the wall during the step), the step is redone without the wall,
    as actuated_step does for saturation: a wall only pushes.
    """
    m = p[P_SLAVE + D_MASS]
    visc = p[P_SLAVE + D_VISC]
    fmax = p[P_SLAVE + D_FMAX]
    e0, ec, ek, side = wall_terms(p, x, v)
    if side == 0.0:
        x1, v1, fa = actuated_step(x, v, m, visc, 0.0, 0.0, 0.0, f0, c, k, fmax, dt)
        return x1, v1, fa, 0.0
    x1, v1, fa = actuated_step(x, v, m, visc, ek, ec, -e0, f0, c, k, fmax, dt)
    f_e = e0 + ec * v1 + ek * x1
    if side * f_e < 0.0:
        x1, v1, fa = actuated_step(x, v, m, visc, 0.0, 0.0, 0.0, f0, c, k, fmax, dt)
        f_e = 0.0
    return x1, v1, fa, f_e


@jitable
def master_advance(p, x, v, f_script, x_ref, v_ref, f0, c, k):
    """The master over one control period, held by the operator hand, command (f0, c, k) held.

    Returns (x', v', actuator force, hand force f_h), forces averaged over the period.
    """
    n_sub = int(p[P_SUBSTEPS])
    hand = p[P_OP_HAND]
    k_h = p[P_OP_K] * hand
    b_h = p[P_OP_B] * hand
    if n_sub == 1:
        return hand_step(x, v, p[P_MASTER + D_MASS], p[P_MASTER + D_VISC], k_h, b_h, f_script, x_ref, v_ref,
                         f0, c, k, p[P_MASTER + D_FMAX], p[P_DT])
    h = p[P_DT] / n_sub
    fa_sum = 0.0
    fh_sum = 0.0
    for _ in range(n_sub):
        x, v, fa, f_h = hand_step(x, v, p[P_MASTER + D_MASS], p[P_MASTER + D_VISC], k_h, b_h, f_script,
                                  x_ref, v_ref, f0, c, k, p[P_MASTER + D_FMAX], h)
        fa_sum += fa
        fh_sum += f_h
    return x, v, fa_sum / n_sub, fh_sum / n_sub


@jitable
def slave_advance(p, x, v, f0, c, k):
    """The slave over one control period against the walls, command (f0, c, k) held.

    Returns (x', v', actuator force, f_e), forces averaged over the period.
    """
    n_sub = int(p[P_SUBSTEPS])
    if n_sub == 1:
        return slave_contact_step(p, x, v, f0, c, k, p[P_DT])
    h = p[P_DT] / n_sub
    fa_sum = 0.0
    fe_sum = 0.0
    for _ in range(n_sub):
        x, v, fa, f_e = slave_contact_step(p, x, v, f0, c, k, h)
        fa_sum += fa
        fe_sum += f_e
    return x, v, fa_sum / n_sub, fe_sum / n_sub


class _SimPlant(Plant):
    """Shared part of the simulated plants: true state, encoder model, the period's command."""

    port_model = True  # the scenario's device is exactly this plant

    def __init__(self, p: np.ndarray, d: int):
        self.p = p
        self.d = d
        self.dt = float(p[P_DT])
        self.se = np.zeros(SE_WIDTH)
        self.x = 0.0
        self.v = 0.0
        self._periods_since_read = 1
        self._cmd = (0.0, 0.0, 0.0)
        self._row = ()

    @property
    def device_params(self) -> dict:
        return DEVICE.view(self.p[self.d:self.d + DEVICE.width]).as_dict()

    def read(self, k):
        # After a stall the encoder difference spans several periods: divide by the real interval.
        span = self.dt * self._periods_since_read
        self._periods_since_read = 0
        self._last_read = device_read(self.p, self.d, self.se, self.x, self.v, span)
        return self._last_read

    def coast(self, k):
        self.contact(k)
        return self.command(k, *self._cmd)

    def log_values(self):
        return self._row

    def state(self):
        return self.x, self.v


class SimMasterPlant(_SimPlant):
    """The built-in master device held by the operator model (master_advance)."""

    log_columns = ("x", "v", "f_h", "x_ref")

    def __init__(self, p, x_ref, v_ref, f_script):
        super().__init__(p, P_MASTER)
        self.hand = p[P_OP_HAND] > 0.0
        self.x_ref = np.asarray(x_ref, dtype=float)
        self.v_ref = np.asarray(v_ref, dtype=float)
        self.f_script = np.asarray(f_script, dtype=float)

    def _inputs(self, k):
        j = min(k, self.x_ref.shape[0] - 1)  # past the script's end the operator holds still
        return self.f_script[j], self.x_ref[j], self.v_ref[j]

    def command(self, k, f0, c, k_):
        self._cmd = (f0, c, k_)
        self._periods_since_read += 1
        fs, xr, vr = self._inputs(k)
        x1, v1, fa, f_h = master_advance(self.p, self.x, self.v, fs, xr, vr, f0, c, k_)
        self._row = (self.x, self.v, f_h, xr if self.hand else math.nan)
        self.x, self.v = x1, v1
        return fa


class SimSlavePlant(_SimPlant):
    """The built-in slave device against the scenario's walls (slave_advance)."""

    log_columns = ("x", "v", "f_e")

    def __init__(self, p):
        super().__init__(p, P_SLAVE)

    def contact(self, k):
        return slave_contact(self.p, self.x, self.v)

    def force_sensor(self, k):
        return environment_force(self.p, self.x, self.v)  # what a force sensor would read now

    def command(self, k, f0, c, k_):
        self._cmd = (f0, c, k_)
        self._periods_since_read += 1
        x1, v1, fa, f_e = slave_advance(self.p, self.x, self.v, f0, c, k_)
        self._row = (self.x, self.v, f_e)
        self.x, self.v = x1, v1
        return fa
