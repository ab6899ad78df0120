"""The simulation loop of one controller: `step` of engine/period.py, n times.

`make_run_loop(controller)` returns the loop, a plain function: the reference engine runs it
interpreted (the oracle), the compiled and batch engines run it under Numba (engine/compiled.py).
A run stops when a state is non-finite or leaves the bounds (simulation.position_bound_m,
velocity_bound_m_per_s): the rows written so far stay valid and the caller records `diverged`
with its time.
"""

from __future__ import annotations

import numpy as np

from ..controllers.base import Controller
from ..core.jit import index, jitable, jitable_alloc, specialise
from ..core.layout import DEVICE, MAX_DOF, P_MASTER, P_SLAVE, RX_SEQ, RX_WIDTH, SE_WIDTH
from ..plants.builtin import PLANT_WORK
from .period import PERIOD_WORK, make_period, rows_tag

_LOOPS: dict[tuple[str, int, str, str], object] = {}
_PARTS: dict[tuple[str, int, str, str], tuple[object, object]] = {}


@jitable_alloc
def new_receiver():
    """Receiver state with nothing accepted yet."""
    rx = np.zeros(RX_WIDTH)
    rx[RX_SEQ] = -1.0
    return rx


def make_run_loop(ctrl: Controller, nd: int = 1, rows: str = "full"):
    """run_loop(p, pc, x_ref, v_ref, f_script, held_fwd, held_bwd, delay_fwd, delay_bwd, ring_n, out)
    of controller `ctrl` on devices of nd axes -> (rows_valid, diverged); fills out (n_steps x
    len(ctrl.columns_for(nd))). The operator's inputs hold nd values per period, period after period.
    rows: which columns of a row the periods write (engine/period.ROWS; "metrics" leaves the rest
    as they were)."""
    key = (ctrl.name, nd, ctrl.axes, rows)
    if key in _LOOPS:
        return _LOOPS[key]
    step = make_period(ctrl, nd, rows).step
    copies = ctrl.copies(nd)
    w_ms = ctrl.master_state.width * copies
    w_ss = ctrl.slave_state.width * copies
    w_fw = ctrl.forward.width * copies
    w_bw = ctrl.backward.width * copies
    w_devs = DEVICE.width * MAX_DOF
    tag = rows_tag(ctrl, nd, rows)

    @jitable
    @specialise(tag)
    def run_steps(n0, n1, off, p, pc, dev_m, dev_s, ms, ss, rx_m, rx_s, se_m, se_s, pay_m, pay_s, tx_f, tx_b,
                  ring_f, ring_b, held_fwd, held_bwd, delay_fwd, delay_bwd, f_script, x_ref, v_ref, out, state, pw,
                  plw):
        # Without reference counting (core/jit.jitable), `step` inlined by LLVM (core/jit.py raises
        # its threshold): called, `step` took ~25 arrays per period and, from the allocating
        # run_loop, its row and ring views cost atomic counter updates (6.9 vs 8.6 M steps/s).
        # Periods n0 <= n < n1, period n's row written to out[n - off] (a run can be simulated in
        # blocks, engine/batch.py). The state at t_n and at t_{n+1}: two sets of rows of `state`,
        # swapped every period, t_n's in rows 0-3 at even n.
        a = 4 * (n0 % 2)
        for n in range(n0, n1):
            b = 4 - a
            bad = step(n, p, pc, dev_m, dev_s, state[a], state[a + 1], state[a + 2], state[a + 3], state[b],
                       state[b + 1], state[b + 2], state[b + 3], ms, ss, rx_m, rx_s, se_m, se_s, pay_m, pay_s, tx_f,
                       tx_b, ring_f, ring_b, held_fwd, held_bwd, delay_fwd, delay_bwd, f_script, x_ref, v_ref,
                       out[index(n - off)], pw, plw)
            if bad:
                return n + 1, True
            a = b
        return n1, False

    @jitable_alloc
    @specialise(tag)
    def new_run(p, ring_n):
        """The state of a run before its first period: devices, controller, receivers, rings."""
        dev_m = p[P_MASTER:P_MASTER + w_devs]
        dev_s = p[P_SLAVE:P_SLAVE + w_devs]
        ms = np.zeros(w_ms)
        ss = np.zeros(w_ss)
        rx_m = new_receiver()
        rx_s = new_receiver()
        se_m = np.zeros(SE_WIDTH * nd)
        se_s = np.zeros(SE_WIDTH * nd)
        ring_f = np.zeros((ring_n, w_fw))
        ring_b = np.zeros((ring_n, w_bw))
        pay_m = np.zeros(w_bw)
        pay_s = np.zeros(w_fw)
        tx_f = np.zeros(w_fw)
        tx_b = np.zeros(w_bw)
        state = np.zeros((8, MAX_DOF))  # (x_m, v_m, x_s, v_s) at t_n and t_{n+1}
        pw = np.zeros((PERIOD_WORK, MAX_DOF))
        plw = np.zeros((PLANT_WORK, MAX_DOF, MAX_DOF))
        return (dev_m, dev_s, ms, ss, rx_m, rx_s, se_m, se_s, pay_m, pay_s, tx_f, tx_b, ring_f, ring_b, state, pw, plw)

    @jitable
    @specialise(tag)
    def run_block(n0, n1, off, run, p, pc, x_ref, v_ref, f_script, held_fwd, held_bwd, delay_fwd, delay_bwd, out):
        """Periods n0 <= n < n1 of run state `run` (new_run), period n's row in out[n - off]:
        (rows valid, diverged) as run_loop's, rows counted from period 0."""
        (dev_m, dev_s, ms, ss, rx_m, rx_s, se_m, se_s, pay_m, pay_s, tx_f, tx_b, ring_f, ring_b, state, pw,
         plw) = run
        return run_steps(n0, n1, off, p, pc, dev_m, dev_s, ms, ss, rx_m, rx_s, se_m, se_s, pay_m, pay_s, tx_f, tx_b,
                         ring_f, ring_b, held_fwd, held_bwd, delay_fwd, delay_bwd, f_script, x_ref, v_ref, out, state,
                         pw, plw)

    @jitable_alloc
    @specialise(tag)
    def run_loop(p, pc, x_ref, v_ref, f_script, held_fwd, held_bwd, delay_fwd, delay_bwd, ring_n, out):
        return run_block(0, out.shape[0], 0, new_run(p, ring_n), p, pc, x_ref, v_ref, f_script, held_fwd, held_bwd,
                         delay_fwd, delay_bwd, out)

    _PARTS[key] = (new_run, run_block)
    _LOOPS[key] = run_loop
    return run_loop


def run_loop_parts(ctrl: Controller, nd: int = 1, rows: str = "full"):
    """(new_run, run_block) of make_run_loop(ctrl, nd, rows): run_loop is new_run then one run_block
    over all periods; the batch kernel calls run_block on blocks of periods (engine/batch.py)."""
    make_run_loop(ctrl, nd, rows)
    return _PARTS[(ctrl.name, nd, ctrl.axes, rows)]
