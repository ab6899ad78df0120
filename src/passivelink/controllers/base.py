"""What a controller module declares (docs/writing-a-controller.md walks through one).

A controller is one module in passivelink/controllers that defines `CONTROLLER = Controller(...)`:

- `params`: a Block of the gains it uses, each Field with `source`, the scenario field it comes from
  (e.g. "gains.k_pr_Ns_per_m"), or "derived" for a value computed from the scenario by the
  controller's `derive(scenario) -> {field name: value}`; packed into its parameter vector `pc`;
- `master_state`, `slave_state`: Blocks of each half's state (all zero at t = 0);
- `forward`, `backward`: Blocks of the packet payloads (master -> slave, slave -> master);
- `master_signals`, `slave_signals`: trace column -> state field it logs from (columns of
  core/layout.TRACE, or new ones declared in `extra_signals`); every TRACE column a controller
  does not log is NaN in its traces;
- `passivity`: what `passivity_violations` counts for it (PASSIVITY_CHECKS);
- `r_passive_devices`: True if it needs devices with b + B >= lambda m (section II-C);
- `local`: True for a local configuration that is not teleoperation (the master renders a virtual
  environment itself; the slave idles): listed, runnable, but left out of the teleoperation
  comparisons (`compare`'s default, the paper's claims);
- `master_step(dt, pc, dev, st, rx, tdot, x, v, tx) -> (f0, c, k)` and
  `slave_step(dt, pc, dev, st, rx, tdot, x, v, env_f0, env_c, env_k, tx) -> (f0, c, k)`:
  jitable functions (core/jit.jitable). dt: control period [s]; pc: the controller parameters;
  dev: this side's DEVICE parameter block; st: this half's state (in/out); rx: payload of the
  newest accepted packet; tdot: the receiver's delay-rate estimate; x, v: measured position [m]
  and velocity [m/s] at the sample instant; env_*: what the plant tells the slave about its
  contact (f_e = env_f0 + env_c v' + env_k x' over the period; every plant gives its force-sensor
  reading at the sample instant and 0, 0); tx: the payload to send (out). The return value is the
  actuator command in impedance form: the actuator renders F = f0 - c v - k x over the period.

The engines (engine/period.py) build the control period of a controller from these declarations:
its layout offsets are constants of the compiled code, so a controller costs nothing at run time
for being a module.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable

import math

from ..blocks.device import device_zoh_damping_limit, zoh_damping_limit
from ..core.layout import TRACE, TRACE_COLUMNS, trace_block
from ..core.schema import Block, Field

# What passivity_violations means (analysis/metrics.py): rows where ...
PASSIVITY_CHECKS = {
    "none": "nothing is observed: passivity_violations is null (-1 in the compiled metric vector)",
    "energy": "an observed port energy E_m or E_s is below -metrics.energy_eps_J",
    "channel-energy": "the energy in the channel, E_m - E_s, is below -metrics.energy_eps_J",
    "power": "a post-PC port power P_m or P_s is below -metrics.power_eps_W",
}
PASSIVITY_CODES = {name: i for i, name in enumerate(PASSIVITY_CHECKS)}


@dataclass(frozen=True)
class Controller:
    name: str
    summary: str
    paper: str
    transmits: str
    rank: int  # listing order (CLI, reports)
    params: Block
    master_state: Block
    slave_state: Block
    forward: Block
    backward: Block
    master_signals: dict[str, str]
    slave_signals: dict[str, str]
    passivity: str
    master_step: Callable
    slave_step: Callable
    r_passive_devices: bool = False
    local: bool = False
    extra_signals: tuple[Field, ...] = field(default=())
    derive: Callable | None = None  # scenario -> {param name: value} for params with source "derived"
    # n-DOF (docs/ndof.md): "per-axis" halves (the steps above, run once per axis on that axis's
    # state and payload) or "vector" halves, run once per port on all axes:
    #   master_step(dt, pc, devs, st, rx, tdot, nd, x, v, tx, cmd) and
    #   slave_step(dt, pc, devs, st, rx, tdot, nd, x, v, e, tx, cmd), x, v, arrays of nd axes,
    #   devs the axes' DEVICE blocks, e[0..2, i] the contact of axis i, cmd[0..2, i] the command
    #   (f0, c, k) of axis i (out); their state and payload fields of shape (MAX_DOF,) hold one
    #   value per axis (logged as per-axis columns), scalar fields one per port.
    axes: str = "per-axis"
    vector: "Controller | None" = None  # the controller's vector-mode variant (passivity.mode = "vector")

    def __post_init__(self):
        if self.axes not in ("per-axis", "vector"):
            raise ValueError(f"controller {self.name!r}: axes {self.axes!r} is not per-axis or vector")
        if self.passivity not in PASSIVITY_CHECKS:
            raise ValueError(f"controller {self.name!r}: passivity {self.passivity!r} is not one of "
                             f"{', '.join(PASSIVITY_CHECKS)}")
        extra = {f.name for f in self.extra_signals}
        for col in extra:
            if col in TRACE:
                raise ValueError(f"controller {self.name!r}: extra signal {col!r} is a standard trace column")
        for side, signals, state in (("master", self.master_signals, self.master_state),
                                     ("slave", self.slave_signals, self.slave_state)):
            for col, slot in signals.items():
                if col not in TRACE and col not in extra:
                    raise ValueError(f"controller {self.name!r}: {side} signal {col!r} is neither a trace "
                                     "column nor declared in extra_signals")
                if col in TRACE and TRACE.field(col).owner not in ("", side):
                    raise ValueError(f"controller {self.name!r}: {col!r} belongs to the "
                                     f"{TRACE.field(col).owner} side, not the {side}")
                state.offset(slot)  # raises with the fields it has
        for f in self.params.fields:
            if not f.source:
                raise ValueError(f"controller {self.name!r}: parameter {f.name!r} has no scenario source")
            if f.source == "derived" and self.derive is None:
                raise ValueError(f"controller {self.name!r}: parameter {f.name!r} is derived but the "
                                 "controller declares no derive()")

    @property
    def passivity_code(self) -> int:
        return PASSIVITY_CODES[self.passivity]

    @property
    def columns(self) -> tuple[str, ...]:
        """Trace columns of a 1-DOF run with this controller: the standard ones, then its own."""
        return self.columns_for(1)

    def columns_for(self, ndof: int) -> tuple[str, ...]:
        """Trace columns of a run on devices of ndof axes: the standard ones (core/layout.trace_block),
        then its own; above one axis every per-axis column is name.0 ... name.{ndof-1} (a vector
        variant's per-port quantities stay one column)."""
        if ndof == 1:
            return TRACE_COLUMNS + tuple(n for f in self.extra_signals for n in f.flat_names())
        extra = tuple(f"{n}.{i}" for f in self.extra_signals for n in f.flat_names() for i in range(ndof))
        return trace_block(ndof, self.port_signals).flat_names() + extra

    @property
    def port_signals(self) -> tuple[str, ...]:
        """Columns a vector variant logs once per port (from a scalar state field); () per axis."""
        if self.axes != "vector":
            return ()
        out = []
        for signals, state in ((self.master_signals, self.master_state), (self.slave_signals, self.slave_state)):
            out += [c for c, slot in signals.items() if not state.field(slot).shape]
        return tuple(out)

    def copies(self, ndof: int) -> int:
        """How many state and payload blocks a run on ndof axes holds: one per axis, or one (vector)."""
        return ndof if self.axes == "per-axis" else 1

    def with_vector(self, **changes) -> "Controller":
        """This controller with a vector variant: the same declaration with `changes` (its vector
        blocks and halves) and axes = "vector"."""
        return replace(self, vector=replace(self, axes="vector", **changes))

    def for_mode(self, mode: str) -> "Controller":
        """The variant for passivity.mode: the vector one if it has one (controllers without a
        passivity controller have none: their per-axis halves are the vector ones too)."""
        return self.vector if mode == "vector" and self.vector is not None else self

    @property
    def signals(self) -> dict[str, str]:
        """Every column this controller logs -> 'master' or 'slave'."""
        return {**{c: "master" for c in self.master_signals}, **{c: "slave" for c in self.slave_signals}}


def master_damping_cap(sc) -> float:
    """Largest total damping [N s/m] a master PC may render: under sampled rendering
    gains.alpha_zoh_fraction times the master device's zero-order-hold limit b (1 + a)/(1 - a),
    a = exp(-b dt/m) (more diverges: docs/paper.md, "Sampled control"); an ideal servo has none."""
    if sc.control.rendering != "sampled":
        return math.inf
    m = sc.master
    nd = sc.simulation.dof
    if m.isotropic:
        return sc.gains.alpha_zoh_fraction * zoh_damping_limit(m.mass_kg, m.viscosity_Ns_per_m, sc.simulation.dt_s)
    # per-axis or full matrices: the smallest limit over the device's axes / modes (docs/ndof.md)
    return sc.gains.alpha_zoh_fraction * device_zoh_damping_limit(m.mass_matrix(nd), m.viscosity_matrix(nd),
                                                                  sc.simulation.dt_s)


def state_signal_map(signals: dict[str, str], state: Block, columns: tuple[str, ...]):
    """(column indices, state offsets) of a half's logged signals, as tuples for compiled code."""
    cols = tuple(columns.index(c) for c in signals)
    slots = tuple(state.offset(s) for s in signals.values())
    return cols, slots
