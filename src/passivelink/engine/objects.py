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
from .period import IO_C, IO_E0, IO_EC, IO_EK, IO_F0, IO_K, IO_SEND_T, IO_SEQ, IO_T, IO_V, IO_X, make_period, trace_layout
from .prepare import RunInputs

SIDES = ("master", "slave")


class _Side:
    """One side's workspace (engine/period.workspace_layout), its plant and its packed half, on
    the run's nd axes (a plant of nd > 1 axes takes and returns arrays: plants/base.py)."""

    def __init__(self, inp: RunInputs, side: str, plant: Plant, compiled: bool):
        ctrl = inp.controller
        nd = self.nd = inp.ndof
        if getattr(plant, "ndof", 1) != nd:
            raise ValueError(f"the {side} plant has {getattr(plant, 'ndof', 1)} axes; the scenario has {nd}")
        period = make_period(ctrl, nd)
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
            for i in range(nd):
                view["params"][d + i * L.DEVICE_STRIDE + L.D_PORT_MODEL] = 0.0
        if compiled:
            from .compiled import half_jit  # lazy: Numba compiles the halves on first use

            self.half = half_jit(ctrl.name, side, nd, ctrl.axes)
        else:
            self.half = period.master_packed if side == "master" else period.slave_packed
        self.plant = plant
        self.slave = side == "slave"
        suffix = "_s" if self.slave else "_m"
        trace = trace_layout(ctrl, nd)
        self.cols = []  # (index in plant.log_values(), first trace column, values: nd per axis or 1)
        for j, name in enumerate(plant.log_columns):
            col = name + suffix if name in ("x", "v") else name
            if col in L.TRACE and L.TRACE.field(col).owner == side:
                self.cols.append((j, trace.offset(col), trace.field(col).size))

    def decide(self, n: int, t: float, seq: int, dt: float, ring: np.ndarray, row: np.ndarray) -> tuple:
        """Sensing, delivery and the half for period n: the command (f0, c, k), floats on one axis,
        arrays of nd on more."""
        io, nd = self.io, self.nd
        x, v = self.plant.read(n)
        io[IO_T] = t
        io[IO_SEQ] = seq
        io[IO_SEND_T] = seq * dt
        io[IO_X:IO_X + nd] = x
        io[IO_V:IO_V + nd] = v
        self.offered[:] = ring[seq % ring.shape[0]]
        if self.slave:
            io[IO_E0:IO_E0 + nd], io[IO_EC:IO_EC + nd], io[IO_EK:IO_EK + nd] = self.plant.contact(n)
        self.half(self.ws, row)
        if nd == 1:
            return io[IO_F0], io[IO_C], io[IO_K]
        return io[IO_F0:IO_F0 + nd].copy(), io[IO_C:IO_C + nd].copy(), io[IO_K:IO_K + nd].copy()

    def log(self, row: np.ndarray) -> None:
        values = self.plant.log_values()
        for j, c, size in self.cols:
            row[c:c + size] = values[j]


def run_with_plants(inp: RunInputs, master: Plant, slave: Plant, compiled: bool = False):
    """Run one prepared scenario with plant objects. Returns (trace array [rows_valid x columns],
    diverged), as reference.simulate_arrays. compiled=True calls the halves compiled (the live
    node's call); the plants run in Python either way."""
    ctrl = inp.controller
    p = inp.params
    dt = float(p[L.P_DT])
    n_steps = inp.n_steps
    nd = inp.ndof
    trace = trace_layout(ctrl, nd)
    c_t, c_ffb, c_fs, c_dfw, c_dbw = (trace.offset(c) for c in ("t", "f_fb", "f_s", "delay_fwd", "delay_bwd"))
    out = np.full((n_steps, len(inp.columns)), np.nan)
    m_side = _Side(inp, "master", master, compiled)
    s_side = _Side(inp, "slave", slave, compiled)
    copies = ctrl.copies(nd)
    ring_f = np.zeros((inp.ring_n, ctrl.forward.width * copies))
    ring_b = np.zeros((inp.ring_n, ctrl.backward.width * copies))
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
            row[c_t] = t
            row[c_ffb:c_ffb + nd] = -np.asarray(fa_m)
            row[c_fs:c_fs + nd] = fa_s
            row[c_dfw] = inp.delay_fwd[n]
            row[c_dbw] = inp.delay_bwd[n]
            if _out_of_bounds(master.state(), xb, vb) or _out_of_bounds(slave.state(), xb, vb):
                rows, diverged = n + 1, True
                break
    finally:
        for plant in (master, slave):
            plant.close()
    return out[:rows], diverged


def _out_of_bounds(state, xb: float, vb: float) -> bool:
    """True if the state (x, v) -- floats, or arrays of the axes -- is non-finite or out of bounds
    on any axis."""
    if state is None:
        return False
    x, v = state
    if isinstance(x, float):  # one axis: no arrays per period
        return not (math.isfinite(x) and math.isfinite(v)) or abs(x) > xb or abs(v) > vb
    x, v = (np.atleast_1d(np.asarray(a, dtype=float)) for a in state)
    return bool(not (np.isfinite(x).all() and np.isfinite(v).all()) or (np.abs(x) > xb).any()
                or (np.abs(v) > vb).any())
