"""One control period: the only place its order of operations is written.

`make_period(controller)` builds, from the controller's declarations, the jitable functions of one
period. Their offsets (signal columns, payload widths) are constants of the closure, so the
compiled code indexes plain addresses:

- `master_half` / `slave_half`: one side's period around the controller half --
    1. delivery: the receiver is offered the newest packet that has arrived (if any) and copies
       its payload if it is newer (channel/receiver.accept), and updates its delay-rate
       estimate for this period (channel/receiver.delay_rate);
    2. sensing has been done by the plant (its `read`, before this call);
    3. the controller half computes the packet payload it sends and the actuator command;
  and `make_log_half`, step 6 of a side (generated per controller): the receiver's packet age
  and delay rate and the controller's declared signals, into the row under the trace's own
  column names. (Kept out of the halves so that they stay small enough for LLVM to inline.) `master_packed` / `slave_packed` are half + log
  on one workspace: the live node calls these compiled (live/node.py), between its socket, its
  plant's read and its plant's command.
- `step`: one period of the simulated teleoperator (the reference loop, the compiled loop, the
  batch engine and the python-control benchmark model all call it) --
    sensing of both plants (and the slave plant's contact information), the master half, the slave
    half, the packets into the channel store, the operator hand and both plants advanced over the
    period (plants/builtin.py), then the plant and channel columns of the row.

Order inside step n (t_n = n dt); row n of the trace records it: states at t_n, forces applied over
[t_n, t_{n+1}), controller and channel quantities computed in step n. A packet sent at step n has
sequence number n and send time t_n; channel/schedule.py says when it arrives.
"""

from __future__ import annotations

import math
import re

from ..channel.receiver import accept, delay_rate
from ..controllers.base import Controller, state_signal_map
from ..core.jit import index, jitable, specialise
from ..core.layout import (
    DEVICE, MAX_DOF, N_PARAMS, RECEIVER, P_DT, P_MASTER, P_OP_HAND, P_SLAVE, P_TDOT_MAX, P_TDOT_MODE, P_TDOT_TAU,
    P_V_BOUND, P_X_BOUND, P_SAMPLED, RX_N_ACCEPTED, RX_SEND_T, RX_TDOT, SIGNAL_COLUMNS, TRACE,
)
from ..core.schema import Block, Field, Layout
from ..plants.builtin import device_read, master_advance, slave_advance, slave_contact

NAN = math.nan


def make_log_half(ctrl: Controller, side: str, nd: int = 1, rows: str = "full"):
    """Step 6 of one side, generated for controller `ctrl` on devices of nd axes: log(t, rx, st,
    row) writes the age and delay rate of the packet in use, the half's declared signals
    (row[column of axis i] = st[axis i's slot]) and NaN in the standard signal columns it does not
    log. rows="metrics": only those of analysis.metrics.METRIC_COLUMNS (make_period).

    Generated as straight-line code with constant offsets (one assignment per column), because a
    loop over index arrays compiles to gathers and scatters: measured 1.20 vs 1.05 ms for a 20 s
    proposed run, the whole cost of the declared layout over hand-written offsets
    (docs/benchmarks.md). The reference engine runs the same generated function interpreted.
    """
    signals = ctrl.master_signals if side == "master" else ctrl.slave_signals
    state = ctrl.master_state if side == "master" else ctrl.slave_state
    columns = ctrl.columns_for(nd)
    trace = trace_layout(ctrl, nd)
    c_age, c_tdot = (trace.offset("T2"), trace.offset("Tdot2")) if side == "master" else \
        (trace.offset("T1"), trace.offset("Tdot1"))
    name = f"log_{side}__{re.sub(r'[^0-9A-Za-z_]', '_', rows_tag(ctrl, nd, rows))}"
    written = _written_columns(trace, rows)
    pairs = []
    for col, slot in signals.items():
        k = state.offset(slot)
        if nd == 1:
            pairs.append((columns.index(col), k))
        elif ctrl.axes == "vector":  # a field of one value per axis, or one per port
            if state.field(slot).shape:
                pairs += [(columns.index(f"{col}.{i}"), k + i) for i in range(nd)]
            else:
                pairs.append((columns.index(col), k))
        else:
            pairs += [(columns.index(f"{col}.{i}"), i * state.width + k) for i in range(nd)]
    lines = [f"def {name}(t, rx, st, row):",
             f"    age = t - rx[{RX_SEND_T}] if rx[{RX_N_ACCEPTED}] > 0.0 else NAN",
             f"    tdot = rx[{RX_TDOT}]"]
    # every load before the first store: the compiler must assume that `row` may alias `st` and
    # `rx`, so a load after a store to the row could not be moved ahead of it
    lines += [f"    s{j} = st[{k}]" for j, (_, k) in enumerate(pairs)]
    lines += [f"    row[{c}] = {v}" for c, v in ((c_age, "age"), (c_tdot, "tdot")) if c in written]
    lines += [f"    row[{c}] = s{j}" for j, (c, _) in enumerate(pairs) if c in written]
    lines += [f"    row[{c}] = NAN" for c in _unlogged(ctrl, side, signals, nd) if c in written]
    namespace = {"NAN": NAN}
    exec(compile("\n".join(lines) + "\n", f"<passivelink.engine.period {name}>", "exec"), namespace)
    fn = namespace[name]
    fn.__doc__ = f"Logged signals of {ctrl.name}'s {side} half (generated by make_log_half)."
    return jitable(fn)


def trace_layout(ctrl: Controller, nd: int) -> Block:
    """The standard trace columns of controller `ctrl` on devices of nd axes (core/layout.trace_block)."""
    from ..core.layout import trace_block

    return trace_block(nd, ctrl.port_signals)


def period_tag(ctrl: Controller, nd: int) -> str:
    """The name the compiled functions of (ctrl, nd, its axes mode) carry (core/jit.specialise)."""
    return ctrl.name + (f"__dof{nd}" if nd > 1 else "") + ("__vector" if ctrl.axes == "vector" else "")


# What a period writes into its row: "full", every trace column (every engine, every kept trace);
# "metrics", only the columns the 1-DOF metric pass reads (analysis.metrics.METRIC_COLUMNS), for
# the batch kernel's runs whose trace is not kept: the other ~20 stores a period were ~7 % of such a
# run (docs/benchmarks.md). The period's operations and their order are the same in both.
ROWS = ("full", "metrics")


def rows_tag(ctrl: Controller, nd: int, rows: str) -> str:
    """period_tag, plus the row variant when it is not the full one."""
    return period_tag(ctrl, nd) + ("" if rows == "full" else "__metric_rows")


def _written_columns(trace: Block, rows: str) -> frozenset:
    """The column offsets a period of this row variant writes."""
    if rows not in ROWS:
        raise ValueError(f"rows {rows!r}: must be one of {', '.join(ROWS)}")
    if rows == "full":
        return frozenset(range(trace.width))
    from ..analysis.metrics import METRIC_COLUMNS  # the columns the metric pass reads

    return frozenset(trace.offset(c) for c in METRIC_COLUMNS)


@jitable
def ring_slot(seq, n, slot, ring_n):
    """seq % ring_n (Python's modulo: -1 gives ring_n - 1), the ring row of packet seq, given
    slot = n % ring_n of the current step n. Without a division where seq is at most ring_n
    packets old (the packet in use nearly always is: a held packet is at most ring_n - 2 steps
    late when it arrives): a period took three 64-bit integer divisions for its ring rows (this
    leaves one, slot), and doing without all three (a power-of-two ring, as an experiment) saved
    ~3 % of a 1-DOF batch run. Exact for every seq (tests/test_ring_slot.py)."""
    r = slot - (n - seq)
    if r < 0:
        r += ring_n
    if r < 0 or r >= ring_n:
        r = seq % ring_n
    return r


@jitable
def deliver(p, rx, pay, seq, send_t, offered, t):
    """Step 1 of a side at local time t [s]: offer the newest packet that has arrived (seq < 0:
    none) to the receiver, copy its payload into `pay` if it is newer, and return this period's
    delay-rate estimate (channel/receiver.py)."""
    if seq >= 0 and accept(rx, seq, send_t, t, p[P_TDOT_TAU], p[P_TDOT_MAX], p[P_TDOT_MODE]):
        for j in range(offered.shape[0]):
            pay[j] = offered[j]
    return delay_rate(rx, t, p[P_TDOT_TAU], p[P_TDOT_MAX], p[P_TDOT_MODE])


@jitable
def sample_command(f0, c, k, x, v):
    """The command a sampled (digital) actuator holds over the period: F = f0 - c v - k x at the
    sample instant from the measured (x, v), as the impedance command (F, 0, 0) -- zero-order hold.
    (control.rendering = "sampled"; with "ideal-servo" the plant renders (f0, c, k) implicitly.)"""
    return f0 - c * v - k * x, 0.0, 0.0


@jitable
def sample_commands(cmd, x, v, nd):
    """sample_command on each of nd axes of a vector half's command cmd[0..2, i] (in place)."""
    for i in range(nd):
        cmd[0, i], cmd[1, i], cmd[2, i] = sample_command(cmd[0, i], cmd[1, i], cmd[2, i], x[i], v[i])


class Period:
    """The jitable functions of one controller's control period (see the module docstring).

    `master_packed` / `slave_packed` (ws, row) are the halves on one flat workspace laid out by
    `workspace(side)`: a compiled call with two arguments instead of seventeen, which is what the
    live node calls (the call overhead of a compiled function grows with its argument count).
    """

    def __init__(self, ctrl: Controller, nd: int, master_half, slave_half, step, master_packed, slave_packed):
        self.controller = ctrl
        self.ndof = nd
        self.master_half = master_half
        self.slave_half = slave_half
        self.step = step
        self.master_packed = master_packed
        self.slave_packed = slave_packed

    def workspace(self, side: str) -> Layout:
        return workspace_layout(self.controller, side, self.ndof)


# Scalars in and out of a packed half call (inputs first, the command last); one per axis where
# the quantity is per axis (a device of n axes uses the first n).
IO = Block(
    "io",
    Field("t", "s", "this node's time of the period"),
    Field("seq", "", "sequence number of the newest packet arrived (-1: none)"),
    Field("send_t", "s", "its send time"),
    Field("x", "m", "measured position", shape=(MAX_DOF,)),
    Field("v", "m/s", "measured velocity", shape=(MAX_DOF,)),
    Field("e0", "N", "contact model offset (slave)", shape=(MAX_DOF,)),
    Field("ec", "N s/m", "contact model damping (slave)", shape=(MAX_DOF,)),
    Field("ek", "N/m", "contact model stiffness (slave)", shape=(MAX_DOF,)),
    Field("f0", "N", "command: feed-forward force (out)", shape=(MAX_DOF,)),
    Field("c", "N s/m", "command: damping on the device's own velocity (out)", shape=(MAX_DOF,)),
    Field("k", "N/m", "command: stiffness on the device's own position (out)", shape=(MAX_DOF,)),
)
IO_T, IO_SEQ, IO_SEND_T, IO_X, IO_V, IO_E0, IO_EC, IO_EK, IO_F0, IO_C, IO_K = IO.offsets(*IO.names)

# The period's scratch (engine/loop.py allocates it once per run): PERIOD_WORK rows of MAX_DOF.
(PW_XM, PW_VM, PW_XS, PW_VS, PW_CM, PW_CS, PW_E, PW_FA_M, PW_FH, PW_FA_S, PW_FE) = (0, 1, 2, 3, 4, 7, 10, 13, 14, 15, 16)
PERIOD_WORK = 17  # measured x, v of both sides; the commands (f0, c, k) of both; contact (e0, ec, ek); plant forces


def workspace_layout(ctrl: Controller, side: str, nd: int = 1) -> Layout:
    """The flat workspace of one side's packed half: io, the run's parameters, the controller's
    parameters, the half's state, its receiver, the payload held, the packet offered, the payload
    sent (state and payloads: one block per axis)."""
    rx_block = ctrl.backward if side == "master" else ctrl.forward
    tx_block = ctrl.forward if side == "master" else ctrl.backward
    state = ctrl.master_state if side == "master" else ctrl.slave_state
    n = ctrl.copies(nd)
    return Layout(("io", IO), ("params", Block("params", Field("p", "", "core/layout.PARAMS", shape=(N_PARAMS,)))),
                  ("pc", ctrl.params), ("state", per_axis(state, n)),
                  ("rx", RECEIVER), ("pay", per_axis(rx_block, n)), ("offered", per_axis(rx_block, n)),
                  ("tx", per_axis(tx_block, n)))


def per_axis(block: Block, nd: int) -> Block:
    """`block` once per axis (itself for nd = 1): a per-axis controller's state or payload."""
    if nd == 1:
        return block
    return Block(f"{block.name}-x{nd}", Field("axes", "", f"{nd} {block.name} blocks", shape=(nd * block.width,)))


def _unlogged(ctrl: Controller, side: str, signals: dict, nd: int) -> list[int]:
    """Standard signal columns of `side` that the controller does not log: NaN in every row."""
    trace = trace_layout(ctrl, nd)
    out = []
    for c in SIGNAL_COLUMNS:
        if TRACE.field(c).owner == side and c not in signals:
            o = trace.offset(c)
            out += range(o, o + trace.field(c).size)
    return out


_CACHE: dict[tuple[str, int, str, str], Period] = {}


def make_period(ctrl: Controller, nd: int = 1, rows: str = "full") -> Period:
    """The period functions of controller `ctrl` on devices of nd axes (built once per controller,
    nd, row variant (ROWS) and process). Every axis runs the controller's halves on its own state
    and payload (the per-axis generalisation: docs/ndof.md)."""
    key = (ctrl.name, nd, ctrl.axes, rows)
    if key in _CACHE:
        return _CACHE[key]
    if not 1 <= nd <= MAX_DOF:
        raise ValueError(f"ndof {nd}: must be 1 to {MAX_DOF}")
    if rows != "full" and nd != 1:
        raise ValueError(f"rows {rows!r}: the metric pass's rows are those of one axis (nd = 1)")
    tag = rows_tag(ctrl, nd, rows)
    vector = ctrl.axes == "vector"
    log_master = make_log_half(ctrl, "master", nd, rows)
    log_slave = make_log_half(ctrl, "slave", nd, rows)
    master_step = ctrl.master_step
    slave_step = ctrl.slave_step
    w_ms, w_ss = ctrl.master_state.width, ctrl.slave_state.width  # one axis's (per-axis halves)
    w_fw, w_bw = ctrl.forward.width, ctrl.backward.width
    w_dev = DEVICE.width
    trace = trace_layout(ctrl, nd)
    c_t, c_xm, c_vm, c_xs, c_vs, c_fh, c_fe, c_ffb, c_fs, c_xref, c_dfw, c_dbw = (
        trace.offset(c) for c in ("t", "x_m", "v_m", "x_s", "v_s", "f_h", "f_e", "f_fb", "f_s", "x_ref",
                                  "delay_fwd", "delay_bwd"))
    # a constant of the closure, so the compiler drops the stores the metric rows do not make: the
    # plant and channel columns outside METRIC_COLUMNS (v_m, v_s, x_ref, the delays)
    full = rows == "full"
    written = _written_columns(trace, rows)
    if not all(c in written for c in (c_t, c_xm, c_xs, c_fh, c_fe, c_ffb, c_fs)):
        raise ValueError("analysis.metrics.METRIC_COLUMNS must hold t, x_m, x_s, f_h, f_e, f_fb and f_s")

    @jitable
    @specialise(tag)
    def master_half(t, p, pc, devs, st, rx, pay, seq, send_t, offered, x, v, tx, cmd):
        """The master side's period at time t [s] on the measured (x, v) (nd axes): writes the
        command (f0, c, k) of axis i into cmd[0, i], cmd[1, i], cmd[2, i].

        seq/send_t/offered: the newest packet that has arrived (seq < 0: none); pay: the payload
        held (in/out); tx: the payload to send (out); devs: the DEVICE blocks of the axes.
        """
        tdot = deliver(p, rx, pay, seq, send_t, offered, t)
        if vector:
            master_step(p[P_DT], pc, devs, st, pay, tdot, nd, x, v, tx, cmd)
            if p[P_SAMPLED] > 0.0:
                sample_commands(cmd, x, v, nd)
            return
        for i in range(nd):
            f0, c, k = master_step(p[P_DT], pc, devs[i * w_dev:(i + 1) * w_dev], st[i * w_ms:(i + 1) * w_ms],
                                   pay[i * w_bw:(i + 1) * w_bw], tdot, x[i], v[i], tx[i * w_fw:(i + 1) * w_fw])
            if p[P_SAMPLED] > 0.0:
                f0, c, k = sample_command(f0, c, k, x[i], v[i])
            cmd[0, i] = f0
            cmd[1, i] = c
            cmd[2, i] = k

    @jitable
    @specialise(tag)
    def slave_half(t, p, pc, devs, st, rx, pay, seq, send_t, offered, x, v, e, tx, cmd):
        """The slave side's period; e[0, i], e[1, i], e[2, i]: what the plant tells it about its
        contact on axis i (e0, ec, ek)."""
        tdot = deliver(p, rx, pay, seq, send_t, offered, t)
        if vector:
            slave_step(p[P_DT], pc, devs, st, pay, tdot, nd, x, v, e, tx, cmd)
            if p[P_SAMPLED] > 0.0:
                sample_commands(cmd, x, v, nd)
            return
        for i in range(nd):
            f0, c, k = slave_step(p[P_DT], pc, devs[i * w_dev:(i + 1) * w_dev], st[i * w_ss:(i + 1) * w_ss],
                                  pay[i * w_fw:(i + 1) * w_fw], tdot, x[i], v[i], e[0, i], e[1, i], e[2, i],
                                  tx[i * w_bw:(i + 1) * w_bw])
            if p[P_SAMPLED] > 0.0:
                f0, c, k = sample_command(f0, c, k, x[i], v[i])
            cmd[0, i] = f0
            cmd[1, i] = c
            cmd[2, i] = k

    @jitable
    @specialise(tag)
    def step(n, p, pc, devs_m, devs_s, x_m, v_m, x_s, v_s, x_m1, v_m1, x_s1, v_s1, ms, ss, rx_m, rx_s, se_m, se_s,
             pay_m, pay_s, tx_f, tx_b, ring_f, ring_b, held_fwd, held_bwd, delay_fwd, delay_bwd, f_script, x_ref,
             v_ref, row, pw, plw):
        """Period n of the simulated teleoperator from the true state (x_m, v_m, x_s, v_s) at t_n
        (arrays of nd axes); writes the state at t_{n+1} into (x_m1, v_m1, x_s1, v_s1).

        held_*: newest packet arrived by step n (channel/schedule.py); the ring buffers store the
        payloads in flight (row k % ring length holds packet k). f_script, x_ref, v_ref: the
        operator's inputs, nd per period (period n's at [n nd, (n + 1) nd)). pw: the period's
        scratch (PERIOD_WORK x MAX_DOF), plw: the plants' (plants/builtin.plant_work).
        Returns True if the new state is non-finite or out of the divergence bounds.
        """
        dt = p[P_DT]
        t = n * dt
        ring_n = ring_f.shape[0]
        xm_meas, vm_meas, xs_meas, vs_meas = pw[PW_XM], pw[PW_VM], pw[PW_XS], pw[PW_VS]
        cmd_m = pw[PW_CM:PW_CM + 3]
        cmd_s = pw[PW_CS:PW_CS + 3]
        e = pw[PW_E:PW_E + 3]
        fa_m, f_h, fa_s, f_e = pw[PW_FA_M], pw[PW_FH], pw[PW_FA_S], pw[PW_FE]
        # 2. sensing, and what the slave plant tells its controller about the contact
        device_read(p, P_MASTER, se_m, x_m, v_m, dt, nd, xm_meas, vm_meas)
        device_read(p, P_SLAVE, se_s, x_s, v_s, dt, nd, xs_meas, vs_meas)
        slave_contact(p, x_s, v_s, nd, e[0], e[1], e[2])
        # 1 + 3. delivery and the halves; the packets sent go into the channel store
        slot = n % ring_n
        kb = held_bwd[index(n)]  # index(): n, the ring rows are >= 0 (no wrap-around code compiled)
        master_half(t, p, pc, devs_m, ms, rx_m, pay_m, kb, kb * dt, ring_b[index(ring_slot(kb, n, slot, ring_n))],
                    xm_meas, vm_meas, tx_f, cmd_m)
        kf = held_fwd[index(n)]
        slave_half(t, p, pc, devs_s, ss, rx_s, pay_s, kf, kf * dt, ring_f[index(ring_slot(kf, n, slot, ring_n))],
                   xs_meas, vs_meas, e, tx_b, cmd_s)
        for j in range(tx_f.shape[0]):
            ring_f[index(slot), j] = tx_f[j]
        for j in range(tx_b.shape[0]):
            ring_b[index(slot), j] = tx_b[j]
        # 4-5. operator and plants over the period
        o = n * nd
        master_advance(p, nd, x_m, v_m, f_script[o:o + nd], x_ref[o:o + nd], v_ref[o:o + nd], cmd_m[0], cmd_m[1],
                       cmd_m[2], x_m1, v_m1, fa_m, f_h, plw)
        slave_advance(p, nd, x_s, v_s, cmd_s[0], cmd_s[1], cmd_s[2], x_s1, v_s1, fa_s, f_e, plw)
        # 6. the halves' signals (after the plants: no store into the row between the loads of the
        # period's arithmetic, which the compiler could not otherwise keep in registers), then the
        # plant and channel columns
        log_master(t, rx_m, ms, row)
        log_slave(t, rx_s, ss, row)
        row[c_t] = t
        hand = p[P_OP_HAND] > 0.0
        bad = False
        xb = p[P_X_BOUND]
        vb = p[P_V_BOUND]
        for i in range(nd):
            row[c_xm + i] = x_m[i]
            row[c_xs + i] = x_s[i]
            row[c_fh + i] = f_h[i]
            row[c_fe + i] = f_e[i]
            row[c_ffb + i] = -fa_m[i]
            row[c_fs + i] = fa_s[i]
            if full:
                row[c_vm + i] = v_m[i]
                row[c_vs + i] = v_s[i]
                row[c_xref + i] = x_ref[o + i] if hand else NAN
            xm1, vm1, xs1, vs1 = x_m1[i], v_m1[i], x_s1[i], v_s1[i]
            bad = bad or not (math.isfinite(xm1) and math.isfinite(vm1) and math.isfinite(xs1) and math.isfinite(vs1))
            bad = bad or abs(xm1) > xb or abs(xs1) > xb or abs(vm1) > vb or abs(vs1) > vb
        if full:
            row[c_dfw] = delay_fwd[n]
            row[c_dbw] = delay_bwd[n]
        return bad

    def packed(side):
        lay = workspace_layout(ctrl, side, nd)
        a_p, a_pc, a_st, a_rx, a_pay, a_off, a_tx = (lay.start(k) for k in ("params", "pc", "state", "rx", "pay", "offered", "tx"))
        end = lay.width
        d = (P_MASTER if side == "master" else P_SLAVE) + a_p
        return a_p, a_pc, a_st, a_rx, a_pay, a_off, a_tx, end, d

    ma_p, ma_pc, ma_st, ma_rx, ma_pay, ma_off, ma_tx, ma_end, ma_d = packed("master")
    sa_p, sa_pc, sa_st, sa_rx, sa_pay, sa_off, sa_tx, sa_end, sa_d = packed("slave")
    w_devs = MAX_DOF * w_dev
    io_cmd = IO_F0  # f0, c, k: three consecutive MAX_DOF vectors of io
    io_e = IO_E0

    @jitable
    @specialise(tag)
    def master_packed(ws, row):
        """master_half on workspace ws (workspace_layout(ctrl, "master", nd)); the command goes to io."""
        cmd = ws[io_cmd:io_cmd + 3 * MAX_DOF].reshape((3, MAX_DOF))
        master_half(ws[IO_T], ws[ma_p:ma_pc], ws[ma_pc:ma_st], ws[ma_d:ma_d + w_devs], ws[ma_st:ma_rx],
                    ws[ma_rx:ma_pay], ws[ma_pay:ma_off], int(ws[IO_SEQ]), ws[IO_SEND_T],
                    ws[ma_off:ma_tx], ws[IO_X:IO_X + MAX_DOF], ws[IO_V:IO_V + MAX_DOF], ws[ma_tx:ma_end], cmd)
        log_master(ws[IO_T], ws[ma_rx:ma_pay], ws[ma_st:ma_rx], row)

    @jitable
    @specialise(tag)
    def slave_packed(ws, row):
        """slave_half on workspace ws (workspace_layout(ctrl, "slave", nd)); the command goes to io."""
        cmd = ws[io_cmd:io_cmd + 3 * MAX_DOF].reshape((3, MAX_DOF))
        e = ws[io_e:io_e + 3 * MAX_DOF].reshape((3, MAX_DOF))
        slave_half(ws[IO_T], ws[sa_p:sa_pc], ws[sa_pc:sa_st], ws[sa_d:sa_d + w_devs], ws[sa_st:sa_rx],
                   ws[sa_rx:sa_pay], ws[sa_pay:sa_off], int(ws[IO_SEQ]), ws[IO_SEND_T],
                   ws[sa_off:sa_tx], ws[IO_X:IO_X + MAX_DOF], ws[IO_V:IO_V + MAX_DOF], e, ws[sa_tx:sa_end], cmd)
        log_slave(ws[IO_T], ws[sa_rx:sa_pay], ws[sa_st:sa_rx], row)

    period = Period(ctrl, nd, master_half, slave_half, step, master_packed, slave_packed)
    _CACHE[key] = period
    return period
