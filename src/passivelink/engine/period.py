"""One control period: the only place its order of operations is written.

`make_period(controller)` builds, from the controller's declarations, the jitable functions of one
period. Their offsets (signal columns, payload widths) are constants of the closure, so the
compiled code indexes plain addresses:

- `master_half` / `slave_half`: one side's period around the controller half --
    1. delivery: the receiver is offered the newest packet that has arrived (if any) and copies
       its payload if it is newer (channel/receiver.accept);
    2. sensing has been done by the plant (its `read`, before this call);
    3. the controller half computes the packet payload it sends and the actuator command;
  and `log_half`, step 6 of a side: the receiver's packet age and delay rate and the controller's
  declared signals, into the row under the trace's own column names. (Kept out of the halves so
  that they stay small enough for LLVM to inline.) `master_packed` / `slave_packed` are half + log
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

import numpy as np

from ..channel.receiver import accept
from ..controllers.base import Controller, state_signal_map
from ..core.jit import jitable, jitable_inline, specialise
from ..core.layout import (
    DEVICE, N_PARAMS, RECEIVER, C_DELAY_BWD, C_DELAY_FWD, C_FE, C_FFB, C_FH, C_FS, C_T, C_T1, C_T2, C_TDOT1, C_TDOT2, C_VM, C_VS,
    C_XM, C_XREF, C_XS, P_DT, P_MASTER, P_OP_HAND, P_SLAVE, P_TDOT_MAX, P_TDOT_TAU, P_V_BOUND, P_X_BOUND,
    P_SAMPLED, RX_N_ACCEPTED, RX_SEND_T, RX_TDOT, SIGNAL_COLUMNS, TRACE,
)
from ..core.schema import Block, Field, Layout
from ..plants.builtin import device_read, master_advance, slave_advance, slave_contact

NAN = math.nan


@jitable
def log_half(t, rx, st, row, c_age, c_tdot, cols, slots, unlogged):
    """Step 6 of one side: the age and delay rate of the packet in use, the half's declared signals
    (row[cols[j]] = st[slots[j]]) and NaN in the standard signal columns it does not log."""
    row[c_age] = t - rx[RX_SEND_T] if rx[RX_N_ACCEPTED] > 0.0 else NAN
    row[c_tdot] = rx[RX_TDOT]
    for j in range(cols.shape[0]):
        row[cols[j]] = st[slots[j]]
    for j in range(unlogged.shape[0]):
        row[unlogged[j]] = NAN


@jitable
def sample_command(f0, c, k, x, v):
    """The command a sampled (digital) actuator holds over the period: F = f0 - c v - k x at the
    sample instant from the measured (x, v), as the impedance command (F, 0, 0) -- zero-order hold.
    (control.rendering = "sampled"; with "ideal-servo" the plant renders (f0, c, k) implicitly.)"""
    return f0 - c * v - k * x, 0.0, 0.0


class Period:
    """The jitable functions of one controller's control period (see the module docstring).

    `master_packed` / `slave_packed` (ws, row) are the halves on one flat workspace laid out by
    `workspace(side)`: a compiled call with two arguments instead of seventeen, which is what the
    live node calls (the call overhead of a compiled function grows with its argument count).
    """

    def __init__(self, ctrl: Controller, master_half, slave_half, step, master_packed, slave_packed):
        self.controller = ctrl
        self.master_half = master_half
        self.slave_half = slave_half
        self.step = step
        self.master_packed = master_packed
        self.slave_packed = slave_packed

    def workspace(self, side: str) -> Layout:
        return workspace_layout(self.controller, side)


# Scalars in and out of a packed half call (inputs first, the command last).
IO = Block(
    "io",
    Field("t", "s", "this node's time of the period"),
    Field("seq", "", "sequence number of the newest packet arrived (-1: none)"),
    Field("send_t", "s", "its send time"),
    Field("x", "m", "measured position"),
    Field("v", "m/s", "measured velocity"),
    Field("e0", "N", "contact model offset (slave)"),
    Field("ec", "N s/m", "contact model damping (slave)"),
    Field("ek", "N/m", "contact model stiffness (slave)"),
    Field("f0", "N", "command: feed-forward force (out)"),
    Field("c", "N s/m", "command: damping on the device's own velocity (out)"),
    Field("k", "N/m", "command: stiffness on the device's own position (out)"),
)
IO_T, IO_SEQ, IO_SEND_T, IO_X, IO_V, IO_E0, IO_EC, IO_EK, IO_F0, IO_C, IO_K = IO.offsets(*IO.names)


def workspace_layout(ctrl: Controller, side: str) -> Layout:
    """The flat workspace of one side's packed half: io, the run's parameters, the controller's
    parameters, the half's state, its receiver, the payload held, the packet offered, the payload sent."""
    rx_block = ctrl.backward if side == "master" else ctrl.forward
    tx_block = ctrl.forward if side == "master" else ctrl.backward
    return Layout(("io", IO), ("params", Block("params", Field("p", "", "core/layout.PARAMS", shape=(N_PARAMS,)))),
                  ("pc", ctrl.params), ("state", ctrl.master_state if side == "master" else ctrl.slave_state),
                  ("rx", RECEIVER), ("pay", rx_block), ("offered", rx_block), ("tx", tx_block))


def _unlogged(ctrl: Controller, side: str, signals: dict) -> np.ndarray:
    """Standard signal columns of `side` that the controller does not log: NaN in every row."""
    return np.array([TRACE.offset(c) for c in SIGNAL_COLUMNS
                     if TRACE.field(c).owner == side and c not in signals], dtype=np.int64)


_CACHE: dict[str, Period] = {}


def make_period(ctrl: Controller) -> Period:
    """The period functions of controller `ctrl` (built once per controller and process)."""
    if ctrl.name in _CACHE:
        return _CACHE[ctrl.name]
    columns = ctrl.columns
    m_cols, m_slots = (np.array(a, dtype=np.int64) for a in state_signal_map(ctrl.master_signals, ctrl.master_state, columns))
    s_cols, s_slots = (np.array(a, dtype=np.int64) for a in state_signal_map(ctrl.slave_signals, ctrl.slave_state, columns))
    m_nan = _unlogged(ctrl, "master", ctrl.master_signals)
    s_nan = _unlogged(ctrl, "slave", ctrl.slave_signals)
    n_fw = ctrl.forward.width
    n_bw = ctrl.backward.width
    master_step = ctrl.master_step
    slave_step = ctrl.slave_step

    @jitable
    @specialise(ctrl.name)
    def master_half(t, p, pc, dev, st, rx, pay, seq, send_t, offered, x, v, tx, row):
        """The master side's period at time t [s] on the measured (x, v). Returns (f0, c, k).

        seq/send_t/offered: the newest packet that has arrived (seq < 0: none); pay: the payload
        held (in/out); tx: the payload to send (out); row: the trace row (signals written).
        """
        if seq >= 0 and accept(rx, seq, send_t, t, p[P_TDOT_TAU], p[P_TDOT_MAX]):
            for j in range(n_bw):
                pay[j] = offered[j]
        f0, c, k = master_step(p[P_DT], pc, dev, st, pay, rx[RX_TDOT], x, v, tx)
        if p[P_SAMPLED] > 0.0:
            f0, c, k = sample_command(f0, c, k, x, v)
        return f0, c, k

    @jitable
    @specialise(ctrl.name)
    def slave_half(t, p, pc, dev, st, rx, pay, seq, send_t, offered, x, v, e0, ec, ek, tx, row):
        """The slave side's period; (e0, ec, ek): what the plant tells it about its contact."""
        if seq >= 0 and accept(rx, seq, send_t, t, p[P_TDOT_TAU], p[P_TDOT_MAX]):
            for j in range(n_fw):
                pay[j] = offered[j]
        f0, c, k = slave_step(p[P_DT], pc, dev, st, pay, rx[RX_TDOT], x, v, e0, ec, ek, tx)
        if p[P_SAMPLED] > 0.0:
            f0, c, k = sample_command(f0, c, k, x, v)
        return f0, c, k

    @jitable_inline
    @specialise(ctrl.name)
    def step(n, p, pc, dev_m, dev_s, x_m, v_m, x_s, v_s, ms, ss, rx_m, rx_s, se_m, se_s, pay_m, pay_s, tx_f,
             tx_b, ring_f, ring_b, held_fwd, held_bwd, delay_fwd, delay_bwd, f_script, x_ref, v_ref, row):
        """Period n of the simulated teleoperator from the true state (x_m, v_m, x_s, v_s) at t_n.

        held_*: newest packet arrived by step n (channel/schedule.py); the ring buffers store the
        payloads in flight (row k % ring length holds packet k). Returns (diverged, x_m', v_m', x_s',
        v_s'): the state at t_{n+1}, and True if it is non-finite or out of the divergence bounds.
        (The state travels in registers, not in a small array that two threads of the batch engine
        could share a cache line of.)
        """
        dt = p[P_DT]
        t = n * dt
        ring_n = ring_f.shape[0]
        # 2. sensing, and what the slave plant tells its controller about the contact
        xm_meas, vm_meas = device_read(p, P_MASTER, se_m, x_m, v_m, dt)
        xs_meas, vs_meas = device_read(p, P_SLAVE, se_s, x_s, v_s, dt)
        e0, ec, ek = slave_contact(p, x_s, v_s)
        # 1 + 3. delivery and the halves; the packets sent go into the channel store
        kb = held_bwd[n]
        f0m, cm, km = master_half(t, p, pc, dev_m, ms, rx_m, pay_m, kb, kb * dt, ring_b[kb % ring_n],
                                  xm_meas, vm_meas, tx_f, row)
        kf = held_fwd[n]
        f0s, cs, ks = slave_half(t, p, pc, dev_s, ss, rx_s, pay_s, kf, kf * dt, ring_f[kf % ring_n],
                                 xs_meas, vs_meas, e0, ec, ek, tx_b, row)
        # 6. the halves' signals
        log_half(t, rx_m, ms, row, C_T2, C_TDOT2, m_cols, m_slots, m_nan)
        log_half(t, rx_s, ss, row, C_T1, C_TDOT1, s_cols, s_slots, s_nan)
        slot = n % ring_n
        for j in range(tx_f.shape[0]):
            ring_f[slot, j] = tx_f[j]
        for j in range(tx_b.shape[0]):
            ring_b[slot, j] = tx_b[j]
        # 4-5. operator and plants over the period
        xm1, vm1, fa_m, f_h = master_advance(p, x_m, v_m, f_script[n], x_ref[n], v_ref[n], f0m, cm, km)
        xs1, vs1, fa_s, f_e = slave_advance(p, x_s, v_s, f0s, cs, ks)
        # 6. plant and channel columns
        row[C_T] = t
        row[C_XM] = x_m
        row[C_VM] = v_m
        row[C_XS] = x_s
        row[C_VS] = v_s
        row[C_FH] = f_h
        row[C_FE] = f_e
        row[C_FFB] = -fa_m
        row[C_FS] = fa_s
        row[C_XREF] = x_ref[n] if p[P_OP_HAND] > 0.0 else NAN
        row[C_DELAY_FWD] = delay_fwd[n]
        row[C_DELAY_BWD] = delay_bwd[n]
        bad = not (math.isfinite(xm1) and math.isfinite(vm1) and math.isfinite(xs1) and math.isfinite(vs1))
        xb = p[P_X_BOUND]
        vb = p[P_V_BOUND]
        bad = bad or abs(xm1) > xb or abs(xs1) > xb or abs(vm1) > vb or abs(vs1) > vb
        return bad, xm1, vm1, xs1, vs1

    def packed(side):
        lay = workspace_layout(ctrl, side)
        a_p, a_pc, a_st, a_rx, a_pay, a_off, a_tx = (lay.start(k) for k in ("params", "pc", "state", "rx", "pay", "offered", "tx"))
        end = lay.width
        d = (P_MASTER if side == "master" else P_SLAVE) + a_p
        w_dev = DEVICE.width
        return a_p, a_pc, a_st, a_rx, a_pay, a_off, a_tx, end, d, w_dev

    mp = packed("master")
    sp = packed("slave")
    ma_p, ma_pc, ma_st, ma_rx, ma_pay, ma_off, ma_tx, ma_end, ma_d, w_dev = mp
    sa_p, sa_pc, sa_st, sa_rx, sa_pay, sa_off, sa_tx, sa_end, sa_d, _ = sp

    @jitable
    @specialise(ctrl.name)
    def master_packed(ws, row):
        """master_half on workspace ws (workspace_layout(ctrl, "master")); the command goes to io."""
        f0, c, k = master_half(ws[IO_T], ws[ma_p:ma_pc], ws[ma_pc:ma_st], ws[ma_d:ma_d + w_dev], ws[ma_st:ma_rx],
                               ws[ma_rx:ma_pay], ws[ma_pay:ma_off], int(ws[IO_SEQ]), ws[IO_SEND_T],
                               ws[ma_off:ma_tx], ws[IO_X], ws[IO_V], ws[ma_tx:ma_end], row)
        log_half(ws[IO_T], ws[ma_rx:ma_pay], ws[ma_st:ma_rx], row, C_T2, C_TDOT2, m_cols, m_slots, m_nan)
        ws[IO_F0] = f0
        ws[IO_C] = c
        ws[IO_K] = k

    @jitable
    @specialise(ctrl.name)
    def slave_packed(ws, row):
        """slave_half on workspace ws (workspace_layout(ctrl, "slave")); the command goes to io."""
        f0, c, k = slave_half(ws[IO_T], ws[sa_p:sa_pc], ws[sa_pc:sa_st], ws[sa_d:sa_d + w_dev], ws[sa_st:sa_rx],
                              ws[sa_rx:sa_pay], ws[sa_pay:sa_off], int(ws[IO_SEQ]), ws[IO_SEND_T],
                              ws[sa_off:sa_tx], ws[IO_X], ws[IO_V], ws[IO_E0], ws[IO_EC], ws[IO_EK],
                              ws[sa_tx:sa_end], row)
        log_half(ws[IO_T], ws[sa_rx:sa_pay], ws[sa_st:sa_rx], row, C_T1, C_TDOT1, s_cols, s_slots, s_nan)
        ws[IO_F0] = f0
        ws[IO_C] = c
        ws[IO_K] = k

    period = Period(ctrl, master_half, slave_half, step, master_packed, slave_packed)
    _CACHE[ctrl.name] = period
    return period
