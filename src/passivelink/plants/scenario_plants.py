"""The plants of a scenario as objects: which slave plant its environment section names."""

from __future__ import annotations

import numpy as np

from .base import Plant
from .builtin import SimMasterPlant, SimSlavePlant


def object_plants_needed(sc) -> bool:
    """True if the scenario's slave is not a built-in plant (the compiled loop cannot run it)."""
    return sc.environment.kind != "walls"


def slave_plant(sc, p: np.ndarray, compiled: bool = False) -> Plant:
    """The slave plant of scenario `sc` on the run's parameters `p` (core/layout.PARAMS);
    compiled: a built-in slave calls its blocks compiled (plants/builtin.plant_blocks)."""
    env = sc.environment
    if env.kind == "mujoco":
        n = env.mujoco.physics_substeps or sc.simulation.physics_substeps
        if env.mujoco.joints:
            from .mujoco_cartesian import MujocoCartesianPlant  # lazy: MuJoCo is an optional extra

            return MujocoCartesianPlant(env.mujoco, p, n)
        if env.mujoco.site:
            from .mujoco_arm import MujocoArmPlant  # lazy: MuJoCo is an optional extra

            return MujocoArmPlant(env.mujoco, p, n)
        from .mujoco_cartesian import MujocoSlavePlant  # lazy: MuJoCo is an optional extra

        return MujocoSlavePlant(env.mujoco, p, n)
    return SimSlavePlant(p, compiled)


def check_slave_plant(sc, p: np.ndarray) -> None:
    """Build the scenario's slave plant object once and close it, so that a model, joint or sensor
    that is not there (PlantConfigError) is refused before anything runs; nothing for a built-in
    slave. What prepare() and a sweep's plan call."""
    if object_plants_needed(sc):
        slave_plant(sc, p).close()


def master_plant(p: np.ndarray, x_ref, v_ref, f_script, compiled: bool = False) -> Plant:
    """The master plant: the built-in device held by the operator model (compiled: its blocks
    compiled, plants/builtin.plant_blocks)."""
    return SimMasterPlant(p, x_ref, v_ref, f_script, compiled)
