"""Simulated runs whose plants are Python objects (a MuJoCo slave, a driver in a dry run).

The simulated engines inline the built-in plants' jitable functions (engine/period.step); a plant
that is a Python object (plants/base.Plant: MuJoCo, a hardware driver's fake) cannot be inlined.
`run_with_plants` runs such a run with the period functions the live node runs: the packed halves
of engine/period.py (`master_packed` / `slave_packed`; interpreted, or compiled by
engine/compiled.half_jit) between `plant.read`, `plant.contact` and `plant.command`, the channel
given by the run's held-packet schedule (engine/prepare.RunInputs), as in the simulator.

This is the node's order (docs/design.md, "One control period"): per side, read, (contact), the
packed half, the packet into the channel store, command; then the row. It differs from `step` only
in interleaving the two sides, which share nothing within a period (a packet sent in period n is
read at n + 1 at the earliest), so with the built-in plants as objects it reproduces the reference
engine bit for bit (tests/test_plant_objects.py): the same functions on the same doubles. No
order of operations is written here besides that loop over the two sides.
"""

from __future__ import annotations

import math

import numpy as np

from ..core import layout as L
from ..plants.base import Plant
from .loop import new_receiver
from .period import IO_C, IO_E0, IO_EC, IO_EK, IO_F0, IO_K, IO_SEND_T, IO_SEQ, IO_T, IO_V, IO_X, make_period
from .prepare import RunInputs

SIDES = ("master", "slave")


class _Side:
    """One side's workspace (engine/period.workspace_layout), its plant and its packed half."""

    def __init__(self, inp: RunInputs, side: str, plant: Plant, compiled: bool):
        ctrl = inp.controller
        period = make_period(ctrl)
        lay = period.workspace(side)
        self.ws = ws = np.zeros(lay.width)
        view = {key: ws[lay.start(key):lay.start(key) + block.width] for key, block in lay.parts}
        view["params"][:] = inp.params
        view["pc"][:] = inp.controller_params
        view["rx"][:] = new_receiver()
        self.io, self.offered, self.tx = view["io"], view["offered"], view["tx"]
        d = L.P_MASTER if side == "master" else L.P_SLAVE
        # what the plant declares: a nominal port model only if the scenario's rendering allows one
        if not getattr(plant, "port_model", True):
            view["params"][d + L.D_PORT_MODEL] = 0.0
        if compiled:
            from .compiled import half_jit  # lazy: Numba compiles the halves on first use

            self.half = half_jit(ctrl.name, side)
        else:
            self.half = period.master_packed if side == "master" else period.slave_packed
        self.plant = plant
        self.slave = side == "slave"
        suffix = "_s" if self.slave else "_m"
        self.cols = []
        for j, name in enumerate(plant.log_columns):
            col = name + suffix if name in ("x", "v") else name
            if col in L.TRACE and L.TRACE.field(col).owner == side:
                self.cols.append((j, L.TRACE.offset(col)))

    def decide(self, n: int, t: float, seq: int, dt: float, ring: np.ndarray, row: np.ndarray) -> tuple:
        """Sensing, delivery and the half for period n: the command (f0, c, k)."""
        io = self.io
        x, v = self.plant.read(n)
        io[IO_T] = t
        io[IO_SEQ] = seq
        io[IO_SEND_T] = seq * dt
        io[IO_X] = x
        io[IO_V] = v
        self.offered[:] = ring[seq % ring.shape[0]]
        if self.slave:
            io[IO_E0], io[IO_EC], io[IO_EK] = self.plant.contact(n)
        self.half(self.ws, row)
        return io[IO_F0], io[IO_C], io[IO_K]

    def log(self, row: np.ndarray) -> None:
        values = self.plant.log_values()
        for j, c in self.cols:
            row[c] = values[j]


def run_with_plants(inp: RunInputs, master: Plant, slave: Plant, compiled: bool = False):
    """Run one prepared scenario with plant objects. Returns (trace array [rows_valid x columns],
    diverged), as reference.simulate_arrays. compiled=True calls the halves compiled (the live
    node's call); the plants run in Python either way."""
    ctrl = inp.controller
    p = inp.params
    dt = float(p[L.P_DT])
    n_steps = inp.n_steps
    out = np.full((n_steps, len(ctrl.columns)), np.nan)
    m_side = _Side(inp, "master", master, compiled)
    s_side = _Side(inp, "slave", slave, compiled)
    ring_f = np.zeros((inp.ring_n, ctrl.forward.width))
    ring_b = np.zeros((inp.ring_n, ctrl.backward.width))
    xb, vb = p[L.P_X_BOUND], p[L.P_V_BOUND]
    rows = n_steps
    diverged = False
    try:
        for n in range(n_steps):
            t = n * dt
            row = out[n]
            cmd_m = m_side.decide(n, t, int(inp.held_bwd[n]), dt, ring_b, row)
            cmd_s = s_side.decide(n, t, int(inp.held_fwd[n]), dt, ring_f, row)
            slot = n % inp.ring_n
            ring_f[slot] = m_side.tx
            ring_b[slot] = s_side.tx
            fa_m = master.command(n, *cmd_m)
            fa_s = slave.command(n, *cmd_s)
            m_side.log(row)
            s_side.log(row)
            row[L.C_T] = t
            row[L.C_FFB] = -fa_m
            row[L.C_FS] = fa_s
            row[L.C_DELAY_FWD] = inp.delay_fwd[n]
            row[L.C_DELAY_BWD] = inp.delay_bwd[n]
            if _out_of_bounds(master.state(), xb, vb) or _out_of_bounds(slave.state(), xb, vb):
                rows, diverged = n + 1, True
                break
    finally:
        for plant in (master, slave):
            plant.close()
    return out[:rows], diverged


def _out_of_bounds(state, xb: float, vb: float) -> bool:
    if state is None:
        return False
    x, v = state
    return not (math.isfinite(x) and math.isfinite(v)) or abs(x) > xb or abs(v) > vb
