"""What a user would otherwise write: the teleoperator as a python-control discrete-time system.

A `control.nlsys` (NonlinearIOSystem) with dt = the control period whose update function is one
call of passivelink's own period (`engine/period.py` step, interpreted) -- the same order of
operations as every engine, not a copy of it. Devices, controller, receiver and sensor states are
the system state; the packets in flight live in ring buffers in the closure, because
python-control has no delay-line block and ~4,000 extra states per step would only make it slower.
`check_against_reference` confirms the positions equal the reference trace bit for bit, so the
benchmark compares like with like.
"""

from __future__ import annotations

import numpy as np

from passivelink.engine.period import PERIOD_WORK
from passivelink.plants.builtin import plant_work
from passivelink.core import layout as L
from passivelink.engine.period import make_period
from passivelink.engine.prepare import RunInputs


def _offsets(ctrl):
    """System state layout: plant state, then the halves, receivers, sensors and held payloads."""
    widths = (("q", 4), ("ms", ctrl.master_state.width), ("ss", ctrl.slave_state.width),
              ("rx_m", L.RX_WIDTH), ("rx_s", L.RX_WIDTH), ("se_m", L.SE_WIDTH), ("se_s", L.SE_WIDTH),
              ("pay_m", ctrl.backward.width), ("pay_s", ctrl.forward.width))
    out, o = {}, 0
    for name, w in widths:
        out[name] = slice(o, o + w)
        o += w
    return out, o


def build_system(inp: RunInputs):
    """(nlsys, inputs array, initial state) for one prepared run."""
    import control as ct

    ctrl = inp.controller
    step = make_period(ctrl).step
    p, pc = inp.params, inp.controller_params
    dt = float(p[L.P_DT])
    dev_m = p[L.P_MASTER:L.P_MASTER + L.MAX_DOF * L.DEVICE.width]
    dev_s = p[L.P_SLAVE:L.P_SLAVE + L.MAX_DOF * L.DEVICE.width]
    new_state = np.zeros((4, 1))  # (x_m, v_m, x_s, v_s) at t_{n+1}
    pw = np.zeros((PERIOD_WORK, L.MAX_DOF))
    plw = plant_work()
    ring_f = np.zeros((inp.ring_n, ctrl.forward.width))
    ring_b = np.zeros((inp.ring_n, ctrl.backward.width))
    tx_f = np.zeros(ctrl.forward.width)
    tx_b = np.zeros(ctrl.backward.width)
    row = np.zeros(len(ctrl.columns))
    at, n_states = _offsets(ctrl)

    def update(t, x, u, params):
        x = np.array(x, dtype=float)
        n = int(round(u[0]))
        s = {name: x[sl] for name, sl in at.items()}
        q = s["q"]
        step(n, p, pc, dev_m, dev_s, q[0:1], q[1:2], q[2:3], q[3:4], *new_state, s["ms"], s["ss"],
             s["rx_m"], s["rx_s"], s["se_m"], s["se_s"], s["pay_m"], s["pay_s"], tx_f, tx_b, ring_f, ring_b,
             inp.held_fwd, inp.held_bwd, inp.delay_fwd, inp.delay_bwd, inp.f_script, inp.x_ref, inp.v_ref, row,
             pw, plw)
        q[:] = new_state[:, 0]
        return x

    def output(t, x, u, params):
        return np.array([x[0], x[2]])

    sys = ct.nlsys(update, output, inputs=1, outputs=2, states=n_states, dt=dt, name="teleoperator")
    u = np.arange(inp.n_steps, dtype=float)[None, :]
    x0 = np.zeros(n_states)
    x0[at["rx_m"].start + L.RX_SEQ] = -1.0
    x0[at["rx_s"].start + L.RX_SEQ] = -1.0
    return sys, u, x0


def simulate(inp: RunInputs):
    """Positions (x_m, x_s) at every step, by control.input_output_response."""
    import control as ct

    sys, u, x0 = build_system(inp)
    t = np.arange(inp.n_steps) * inp.params[L.P_DT]
    resp = ct.input_output_response(sys, t, u, x0)
    return np.asarray(resp.outputs)


def check_against_reference(inp: RunInputs, ref_trace: np.ndarray) -> bool:
    """True if python-control reproduces the reference positions bit for bit."""
    y = simulate(inp)
    n = min(y.shape[1], ref_trace.shape[0])
    return bool(np.array_equal(y[0, :n], ref_trace[:n, L.C_XM]) and np.array_equal(y[1, :n], ref_trace[:n, L.C_XS]))
