"""What a user would otherwise write: the teleoperator as a python-control discrete-time system.

A `control.nlsys` (NonlinearIOSystem) with dt = the control period whose update function performs
one step of engine/loop.py by calling passivelink's own block functions in the same order
(delivery, sensing, master half, slave half, operator, integration). If the loop's order of
operations changes, this file must follow: `check_against_reference` (and the benchmark's
`python_control_matches_reference`) says whether it still does. Devices, controller,
receiver and sensor states are the system state; the packets in flight live in a ring buffer in
the closure, because python-control has no delay-line block and ~4,000 extra states per step would
only make it slower. `check_against_reference` confirms the positions equal the reference trace,
so the benchmark compares like with like.
"""

from __future__ import annotations

import numpy as np

from passivelink.arch import layout as L
from passivelink.arch.halves import master_step, slave_step_env
from passivelink.blocks.environment import wall_terms
from passivelink.blocks.operator import hand_step
from passivelink.blocks.sensors import sense
from passivelink.channel.receiver import accept
from passivelink.engine.loop import slave_contact_step
from passivelink.engine.prepare import RunInputs

# state layout: 4 device states, then the flat states of the halves, receivers, sensors, payloads
_O_MS = 4
_O_SS = _O_MS + L.MS_WIDTH
_O_RXM = _O_SS + L.SS_WIDTH
_O_RXS = _O_RXM + L.RX_WIDTH
_O_SEM = _O_RXS + L.RX_WIDTH
_O_SES = _O_SEM + L.SE_WIDTH
_O_PM = _O_SES + L.SE_WIDTH
_O_PS = _O_PM + L.PAYLOAD_WIDTH
N_STATES = _O_PS + L.PAYLOAD_WIDTH


def build_system(inp: RunInputs):
    """(nlsys, inputs array, initial state) for one prepared run."""
    import control as ct

    p = inp.params
    dt = float(p[L.P_DT])
    ring_f = np.zeros((inp.ring_n, L.PAYLOAD_WIDTH))
    ring_b = np.zeros((inp.ring_n, L.PAYLOAD_WIDTH))
    tx_f = np.zeros(L.PAYLOAD_WIDTH)
    tx_b = np.zeros(L.PAYLOAD_WIDTH)
    hand = p[L.P_OP_HAND]
    k_h, b_h = p[L.P_OP_K] * hand, p[L.P_OP_B] * hand
    tau, tbound = p[L.P_TDOT_TAU], p[L.P_TDOT_MAX]
    arch = inp.arch

    def update(t, x, u, params):
        x = np.array(x, dtype=float)
        n = int(round(u[5]))
        ms, ss = x[_O_MS:_O_SS], x[_O_SS:_O_RXM]
        rx_m, rx_s = x[_O_RXM:_O_RXS], x[_O_RXS:_O_SEM]
        se_m, se_s = x[_O_SEM:_O_SES], x[_O_SES:_O_PM]
        pay_m, pay_s = x[_O_PM:_O_PS], x[_O_PS:]
        tn = n * dt
        k = int(u[4])
        if k >= 0 and accept(rx_m, k, k * dt, tn, tau, tbound):
            pay_m[:] = ring_b[k % inp.ring_n]
        k = int(u[3])
        if k >= 0 and accept(rx_s, k, k * dt, tn, tau, tbound):
            pay_s[:] = ring_f[k % inp.ring_n]
        x_m, v_m, x_s, v_s = x[0], x[1], x[2], x[3]
        xm_q, vm_q = sense(se_m, x_m, v_m, p[L.P_M_ENC_RES], p[L.P_M_VEL_ALPHA], dt)
        xs_q, vs_q = sense(se_s, x_s, v_s, p[L.P_S_ENC_RES], p[L.P_S_VEL_ALPHA], dt)
        e0, ec, ek, _ = wall_terms(p, x_s, v_s)
        f0m, cm, km = master_step(arch, p, ms, pay_m, rx_m[L.RX_TDOT], xm_q, vm_q, tx_f)
        f0s, cs, ks = slave_step_env(arch, p, ss, pay_s, rx_s[L.RX_TDOT], xs_q, vs_q, e0, ec, ek, tx_b)
        ring_f[n % inp.ring_n] = tx_f
        ring_b[n % inp.ring_n] = tx_b
        x[0], x[1], _, _ = hand_step(x_m, v_m, p[L.P_M_MASS], p[L.P_M_VISC], k_h, b_h, u[2], u[0], u[1],
                                     f0m, cm, km, p[L.P_M_FMAX], dt)
        x[2], x[3], _, _ = slave_contact_step(p, x_s, v_s, f0s, cs, ks, dt)
        return x

    def output(t, x, u, params):
        return np.array([x[0], x[2]])

    sys = ct.nlsys(update, output, inputs=6, outputs=2, states=N_STATES, dt=dt, name="teleoperator")
    n = inp.n_steps
    u = np.vstack([inp.x_ref, inp.v_ref, inp.f_script, inp.held_fwd.astype(float),
                   inp.held_bwd.astype(float), np.arange(n, dtype=float)])
    x0 = np.zeros(N_STATES)
    x0[_O_RXM + L.RX_SEQ] = -1.0
    x0[_O_RXS + L.RX_SEQ] = -1.0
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
