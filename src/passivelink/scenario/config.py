"""Typed scenario configuration (pydantic), loaded from TOML.

Every field is SI and carries its unit in its name or description. Unknown keys are errors.
A scenario holds everything a run needs, its seed included: same scenario, same trace.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from ..core.layout import N_COLUMNS

PosFloat = Annotated[float, Field(gt=0)]
# Fields where "no limit" is meaningful take inf; NaN still fails their comparison constraint.
PosOrInf = Annotated[float, Field(gt=0, allow_inf_nan=True)]
NonNegOrInf = Annotated[float, Field(ge=0, allow_inf_nan=True)]
NonNeg = Annotated[float, Field(ge=0)]
Prob = Annotated[float, Field(ge=0, le=1)]


def _ordered(model, low: str, high: str):
    """Validation shared by the bounded distributions: `high` must not be below `low`."""
    if getattr(model, high) < getattr(model, low):
        raise ValueError(f"{high} must be >= {low}")
    return model


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False)


# --- devices -----------------------------------------------------------------------------------
class Encoder(Strict):
    """Optional incremental encoder on a pulley; velocity then comes from filtered differences."""

    enabled: bool = False
    counts_per_rev: Annotated[int, Field(gt=0)] = 32000  # the paper's rig: 32,000 PPR
    pulley_radius_m: PosFloat = 0.013  # the paper's rig: R = 13 mm
    velocity_cutoff_hz: PosOrInf = 100.0  # first-order low-pass on the backward difference (inf: none)


class Device(Strict):
    """A 1-DOF device, eq 22-24."""

    mass_kg: PosFloat = 0.01
    viscosity_Ns_per_m: NonNeg = 10.0  # physical b_i of eq 22
    local_damping_Ns_per_m: NonNeg = 0.0  # B_i of eq 24 (local feedback)
    local_stiffness_N_per_m: NonNeg = 0.0  # K_i of eq 24 (local feedback)
    force_limit_N: PosOrInf = math.inf  # actuator saturation
    encoder: Encoder = Encoder()


# --- operator ----------------------------------------------------------------------------------
class Sinusoid(Strict):
    kind: Literal["sinusoid"] = "sinusoid"
    amplitude_m: float = 0.01
    frequency_hz: NonNeg = 0.5
    offset_m: float = 0.0
    phase_rad: float = 0.0


class Move(Strict):
    """One segment: go to `to_m` in `duration_s` (smooth min-jerk), or hold if `to_m` is omitted."""

    duration_s: PosFloat
    to_m: float | None = None


class Moves(Strict):
    """A sequence of reach-hold-return segments, starting at x = 0."""

    kind: Literal["moves"] = "moves"
    segments: list[Move] = Field(min_length=1)


class CsvReference(Strict):
    """Reference from a CSV file with columns `t` [s] and `x` [m] (linear interpolation)."""

    kind: Literal["csv"] = "csv"
    path: Path


Reference = Annotated[Union[Sinusoid, Moves, CsvReference], Field(discriminator="kind")]


class ForceStep(Strict):
    """Scripted operator force: `force_N` applied from `start_s` to `stop_s`."""

    start_s: NonNeg = 0.0
    stop_s: NonNegOrInf = math.inf
    force_N: float = 0.0


class Operator(Strict):
    """Human operator: a hand (PD spring-damper) tracking a reference, plus scripted forces."""

    kind: Literal["hand", "force"] = "hand"
    stiffness_N_per_m: NonNeg = 300.0
    damping_Ns_per_m: NonNeg = 2.0
    reference: Reference = Sinusoid()
    forces: list[ForceStep] = []


# --- environment -------------------------------------------------------------------------------
class Wall(Strict):
    """A unilateral wall at `position_m`; side +1 occupies x > position, -1 x < position."""

    position_m: float = 0.01
    side: Literal[1, -1] = 1
    stiffness_N_per_m: NonNeg = 2000.0
    damping_Ns_per_m: NonNeg = 2.0
    model: Literal["kelvin-voigt", "hunt-crossley"] = "kelvin-voigt"
    exponent: PosFloat = 1.5  # Hunt-Crossley exponent n


class MujocoModel(Strict):
    """The slave's environment simulated by MuJoCo (environment.kind = "mujoco"; plants/mujoco.py).

    The slave axis is one joint of the model; the half sees what a rig reports: the joint's
    position and velocity (through the slave's encoder model) and a force sensor's reading.
    """

    # a shipped model's name (plants/models/<name>.xml, e.g. "slide-wall") or a path to an MJCF
    # file (*.xml, relative to the scenario file)
    model: str
    joint: str = "x"  # the slide joint of the slave axis
    # a MuJoCo force sensor (at a site on the tool), projected on the joint axis; "" = the
    # constraint (contact) force on the joint
    force_sensor: str = "tool_ft"
    # physics steps per control period (the model's timestep becomes dt / this); 0 = simulation.physics_substeps
    physics_substeps: Annotated[int, Field(ge=0, le=1000)] = 0


class Environment(Strict):
    # "walls": the analytic walls below (blocks/environment.py); "mujoco": the MJCF model of `mujoco`
    kind: Literal["walls", "mujoco"] = "walls"
    walls: list[Wall] = Field(default=[], max_length=4)
    mujoco: MujocoModel | None = None

    @model_validator(mode="after")
    def _one_environment(self):
        if self.kind == "mujoco" and self.mujoco is None:
            raise ValueError("kind 'mujoco' needs an [environment.mujoco] table (model = ...)")
        if self.kind == "mujoco" and self.walls:
            raise ValueError("kind 'mujoco' takes its walls from the MJCF model; remove environment.walls")
        if self.kind == "walls" and self.mujoco is not None:
            raise ValueError("[environment.mujoco] needs kind = 'mujoco'")
        return self


# --- channel -----------------------------------------------------------------------------------
class ConstantDelay(Strict):
    kind: Literal["constant"] = "constant"
    value_s: NonNeg = 0.0


class SinusoidalDelay(Strict):
    kind: Literal["sinusoidal"] = "sinusoidal"
    mean_s: NonNeg = 0.1
    amplitude_s: NonNeg = 0.02
    frequency_hz: NonNeg = 0.5

    @model_validator(mode="after")
    def _nonneg(self):
        return _ordered(self, "amplitude_s", "mean_s")  # delay >= 0


class UniformDelay(Strict):
    kind: Literal["uniform"] = "uniform"
    low_s: NonNeg = 0.05
    high_s: NonNeg = 0.1

    @model_validator(mode="after")
    def _order(self):
        return _ordered(self, "low_s", "high_s")


class NormalDelay(Strict):
    """Normal distribution truncated to [low_s, high_s]."""

    kind: Literal["normal"] = "normal"
    mean_s: NonNeg = 0.1
    std_s: NonNeg = 0.02
    low_s: NonNeg = 0.0
    high_s: NonNeg = 1.0

    @model_validator(mode="after")
    def _order(self):
        return _ordered(self, "low_s", "high_s")


class ExponentialDelay(Strict):
    """shift_s + Exp(scale_s), truncated at max_s."""

    kind: Literal["exponential"] = "exponential"
    shift_s: NonNeg = 0.05
    scale_s: PosFloat = 0.02
    max_s: PosFloat = 1.0

    @model_validator(mode="after")
    def _order(self):
        return _ordered(self, "shift_s", "max_s")


class TraceDelay(Strict):
    """Replay of recorded delays from CSV: column `delay_s`, optional `t` [s] (else one per packet)."""

    kind: Literal["trace"] = "trace"
    path: Path


Delay = Annotated[
    Union[ConstantDelay, SinusoidalDelay, UniformDelay, NormalDelay, ExponentialDelay, TraceDelay],
    Field(discriminator="kind"),
]


class NoLoss(Strict):
    kind: Literal["none"] = "none"


class BernoulliLoss(Strict):
    kind: Literal["bernoulli"] = "bernoulli"
    probability: Prob = 0.0


class GilbertElliottLoss(Strict):
    """Two-state burst loss: good <-> bad with per-packet transition probabilities."""

    kind: Literal["gilbert-elliott"] = "gilbert-elliott"
    p_good_to_bad: Prob = 0.01
    p_bad_to_good: Prob = 0.3
    loss_good: Prob = 0.0
    loss_bad: Prob = 1.0


Loss = Annotated[Union[NoLoss, BernoulliLoss, GilbertElliottLoss], Field(discriminator="kind")]


class Link(Strict):
    """One direction of the channel."""

    delay: Delay = ConstantDelay()
    loss: Loss = NoLoss()


class Channel(Strict):
    forward: Link = Link()  # master -> slave (T1)
    backward: Link = Link()  # slave -> master (T2)
    max_delay_s: PosFloat = 2.0  # packets delayed beyond this are dropped (sizes the buffers)


# --- controller --------------------------------------------------------------------------------
class Gains(Strict):
    """Controller parameters of all architectures (each uses the ones it needs)."""

    coupling_stiffness_N_per_m: NonNeg = 250.0  # slave PD K for direct/wave/tdpa (Table I K_s)
    coupling_damping_Ns_per_m: NonNeg = 31.0  # slave PD B for direct/wave/tdpa (Table I, 0.031 N s/mm)
    k_pr_Ns_per_m: PosFloat = 32.0  # eq 25 K_pr (Table I, 0.032 N s/mm)
    lambda_per_s: PosFloat = 2.0  # eq 21 lambda
    wave_impedance_Ns_per_m: PosFloat = 10.0  # b of the wave channel (rendered from sampled velocity)
    observer_impedance_Ns_per_m: PosFloat = 100.0  # b of the power observers, eq 27-28
    zeta_m2_per_s2: PosFloat = 0.01  # eq 30: B_act = -P_m/zeta
    b_act_const_Ns_per_m: NonNeg = 0.0  # eq 30 constant branch
    b_act_max_Ns_per_m: NonNeg = 20.0  # largest damping the master actuator can render
    alpha_max_Ns_per_m: NonNegOrInf = math.inf  # bound of the master PC gain; |alpha v| <= |f_m| anyway
    tdot_filter_s: NonNeg = 0.05  # time constant of the delay-rate estimate
    # delay-rate estimator of the power observers (channel/receiver.py): the derivative of the
    # low-passed packet delay (unbiased), the first per-packet rate filter (biased), or Tdot = 0
    tdot_estimator: Literal["delay-derivative", "rate-filter", "zero"] = "delay-derivative"
    tdot_bound: Annotated[float, Field(ge=0, lt=1)] = 0.5  # |Tdot| bound
    # E_i of eq 1, credited to each TDPA observer at the start (the standard TDPA starts from 0).
    tdpa_initial_energy_J: NonNeg = 0.0
    force_eps_N: PosFloat = 1e-9  # PCs do not divide by |f| below this
    velocity_eps_m_per_s: PosFloat = 1e-9  # PCs do not divide by |r| or |v| below this
    # The local virtual wall (controller virtual-wall): the master renders it itself, no channel.
    virtual_wall_stiffness_N_per_m: NonNeg = 1000.0  # virtual wall stiffness K
    virtual_wall_damping_Ns_per_m: float = 0.0  # virtual wall damping B (negative: active)
    virtual_wall_position_m: float = 0.0  # surface; the wall occupies x > position
    # false: the spring-damper acts on both sides (a bilateral virtual coupling to the position)
    virtual_wall_unilateral: bool = True


MAX_STEPS = 10_000_000


class Simulation(Strict):
    dt_s: PosFloat = 0.001  # control period (1 kHz)
    duration_s: PosFloat = 10.0
    seed: Annotated[int, Field(ge=0)] = 0
    position_bound_m: PosFloat = 1.0  # |x| beyond this = diverged
    velocity_bound_m_per_s: PosFloat = 50.0  # |v| beyond this = diverged
    # physics integration steps per control period (the command is held over the period)
    physics_substeps: Annotated[int, Field(ge=1, le=1000)] = 1

    @field_validator("duration_s")
    @classmethod
    def _at_least_one_step(cls, v, info):
        dt = info.data.get("dt_s")
        if dt is not None and round(v / dt) < 1:
            raise ValueError(f"must be at least one control period (dt_s = {dt:g} s)")
        if dt is not None and round(v / dt) > MAX_STEPS:
            raise ValueError(f"must be at most {MAX_STEPS:,} control periods (a trace of that length "
                             f"takes {MAX_STEPS * N_COLUMNS * 8 / 2**30:.1f} GiB)")
        return v


class Control(Strict):
    """How the actuators render the controllers' commands."""

    # "ideal-servo": the command F = f0 - c v - k x is rendered on the device's end-of-period state
    # (an idealisation: a continuous servo inside the period). "sampled": F is evaluated at the
    # sampling instant from the measured state and held over the period (zero-order hold), as a
    # digital controller does.
    rendering: Literal["ideal-servo", "sampled"] = "ideal-servo"


class Metrics(Strict):
    contact_threshold_N: PosFloat = 1e-3  # |f_e| above this counts as contact
    free_motion_guard_s: NonNeg = 0.3  # free motion = no contact within +- this
    energy_eps_J: PosFloat = 1e-9  # tolerance of the energy passivity checks
    power_eps_W: PosFloat = 1e-9  # tolerance of the power passivity checks
    # a felt-force step larger than this, reversed by the next step, counts as chatter
    chatter_threshold_N: PosFloat = 0.01
    # cutoff of the one-pole high-pass of free_motion_feedback_hf_rms_N
    hf_cutoff_hz: PosFloat = 50.0


# --- device drivers (a live node's plant; devices/) ------------------------------------------------
class Calibration(Strict):
    """One axis of a driver: device units -> SI. x = sign position_scale_m p + position_offset_m,
    v = sign position_scale_m p'; the device's force units = sign F / force_scale_N."""

    sign: Literal[1, -1] = 1  # -1: the device's positive direction is the scenario's -x
    position_scale_m: PosFloat = 1.0  # metres per device position unit (e.g. a stage's pitch per turn)
    position_offset_m: float = 0.0  # x at device position 0
    force_scale_N: PosFloat = 1.0  # newtons per device force unit (e.g. 2 pi / pitch per N m)


class DeviceDriver(Strict):
    """The device a live node drives on one side: a registered driver and its options."""

    # "sim": the built-in simulated device; else a driver name from `passivelink device list`
    # (entry point group passivelink.devices)
    driver: str = "sim"
    # the driver's own options, validated by the driver (`passivelink device list` shows them)
    options: dict[str, Union[bool, int, float, str]] = {}
    calibration: Calibration = Calibration()


class Devices(Strict):
    master: DeviceDriver = DeviceDriver()
    slave: DeviceDriver = DeviceDriver()


class Scenario(Strict):
    """A complete, reproducible teleoperation experiment."""

    name: str = "custom"
    description: str = ""
    controller: str = "proposed"
    simulation: Simulation = Simulation()
    master: Device = Device()
    slave: Device = Device()
    operator: Operator = Operator()
    environment: Environment = Environment()
    channel: Channel = Channel()
    gains: Gains = Gains()
    control: Control = Control()  # how the actuators render the commands (sampled or ideal servo)
    metrics: Metrics = Metrics()
    devices: Devices = Devices()  # the live nodes' devices (ignored by the simulated engines)

    @property
    def n_steps(self) -> int:
        return int(round(self.simulation.duration_s / self.simulation.dt_s))
