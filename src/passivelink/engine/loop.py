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
from ..core.jit import jitable, jitable_alloc, specialise
from ..core.layout import DEVICE, P_MASTER, P_SLAVE, RX_SEQ, RX_WIDTH, SE_WIDTH
from .period import make_period

_LOOPS: dict[str, object] = {}


@jitable_alloc
def new_receiver():
    """Receiver state with nothing accepted yet."""
    rx = np.zeros(RX_WIDTH)
    rx[RX_SEQ] = -1.0
    return rx


def make_run_loop(ctrl: Controller):
    """run_loop(p, pc, x_ref, v_ref, f_script, held_fwd, held_bwd, delay_fwd, delay_bwd, ring_n, out)
    of controller `ctrl` -> (rows_valid, diverged); fills out (n_steps x len(ctrl.columns))."""
    if ctrl.name in _LOOPS:
        return _LOOPS[ctrl.name]
    step = make_period(ctrl).step
    w_ms = ctrl.master_state.width
    w_ss = ctrl.slave_state.width
    w_fw = ctrl.forward.width
    w_bw = ctrl.backward.width
    w_dev = DEVICE.width

    @jitable
    @specialise(ctrl.name)
    def run_steps(p, pc, dev_m, dev_s, ms, ss, rx_m, rx_s, se_m, se_s, pay_m, pay_s, tx_f, tx_b,
                  ring_f, ring_b, held_fwd, held_bwd, delay_fwd, delay_bwd, f_script, x_ref, v_ref, out):
        # Without reference counting (core/jit.jitable), `step` inlined by LLVM (core/jit.py raises
        # its threshold): called, `step` took ~25 arrays per period and, from the allocating
        # run_loop, its row and ring views cost atomic counter updates (6.9 vs 8.6 M steps/s).
        n_steps = out.shape[0]
        x_m = v_m = x_s = v_s = 0.0
        for n in range(n_steps):
            bad, x_m, v_m, x_s, v_s = step(n, p, pc, dev_m, dev_s, x_m, v_m, x_s, v_s, ms, ss, rx_m, rx_s, se_m,
                                           se_s, pay_m, pay_s, tx_f, tx_b, ring_f, ring_b, held_fwd, held_bwd,
                                           delay_fwd, delay_bwd, f_script, x_ref, v_ref, out[n])
            if bad:
                return n + 1, True
        return n_steps, False

    @jitable_alloc
    @specialise(ctrl.name)
    def run_loop(p, pc, x_ref, v_ref, f_script, held_fwd, held_bwd, delay_fwd, delay_bwd, ring_n, out):
        dev_m = p[P_MASTER:P_MASTER + w_dev]
        dev_s = p[P_SLAVE:P_SLAVE + w_dev]
        ms = np.zeros(w_ms)
        ss = np.zeros(w_ss)
        rx_m = new_receiver()
        rx_s = new_receiver()
        se_m = np.zeros(SE_WIDTH)
        se_s = np.zeros(SE_WIDTH)
        ring_f = np.zeros((ring_n, w_fw))
        ring_b = np.zeros((ring_n, w_bw))
        pay_m = np.zeros(w_bw)
        pay_s = np.zeros(w_fw)
        tx_f = np.zeros(w_fw)
        tx_b = np.zeros(w_bw)
        return run_steps(p, pc, dev_m, dev_s, ms, ss, rx_m, rx_s, se_m, se_s, pay_m, pay_s, tx_f, tx_b,
                         ring_f, ring_b, held_fwd, held_bwd, delay_fwd, delay_bwd, f_script, x_ref, v_ref, out)

    _LOOPS[ctrl.name] = run_loop
    return run_loop
