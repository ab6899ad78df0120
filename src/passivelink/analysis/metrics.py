"""Metrics: pure functions of a trace (simulated or live alike).

`metric_vector` is jitable so the batch engine computes metrics without keeping traces; `metrics`
wraps it into the JSON-ready dict (keys documented in docs/metrics.md).

Definitions (e = x_m - x_s, all over the valid rows of the trace):
- rms/max/final_position_error_m: RMS, max |e|, |e| at the last row. Not delay-aligned: this is
  the synchronisation error the operator sees.
- force_tracking_rmse_N: RMS of f_fb(t) - f_e(t - T2(t)) over the rows where the aligned
  environment force exceeds the contact threshold (T2 = age of the force packet in use).
- peak_free_motion_feedback_N: max |f_fb| over free motion: rows with no contact within
  +- free_motion_guard_s. NaN if there is no free motion.
- peak_feedback_rate_N_per_s: max |f_fb(t+dt) - f_fb(t)|/dt over the run;
  peak_free_motion_feedback_rate_N_per_s: the same over free motion.
- min_energy_master_J / min_energy_slave_J: min of E_m / E_s (observer energies after the PC;
  NaN for architectures without observers).
- passivity_violations: rows where the quantity the controller declares as its passivity check
  (controllers/base.PASSIVITY_CHECKS) is below -eps: "energy", the observed energies E_m, E_s
  (tdpa); "power", the post-PC powers P_m, P_s (the r-passivity family: power-based PCs);
  "channel-energy", the energy in transit E_m - E_s (wave); -1 for "none" (direct: nothing observed).
- diverged, diverged_at_s.
With d_i = f_fb[i+1] - f_fb[i] the felt-force step of row i, and "free" the free-motion rows:
- free_motion_chatter_steps: rows i where rows i, i+1, i+2 are free, |d_i| > metrics.chatter_threshold_N,
  |d_{i+1}| > that threshold and d_{i+1} has the opposite sign (a step one way and back the next).
- free_motion_feedback_total_variation_N_per_s: sum of |d_i| over free rows (i, i+1 free) divided
  by their duration (count dt): the mean |df_fb/dt| over free motion. NaN without free motion.
- free_motion_feedback_hf_rms_N: RMS over the free rows of the one-pole high-pass of f_fb,
  y_0 = 0, y_i = a (y_{i-1} + f_fb[i] - f_fb[i-1]), a = 1/(1 + 2 pi metrics.hf_cutoff_hz dt).
- operator_energy_min_J: min over n of E_op(n) = sum_{i<n} f_h[i] (x_m[i+1] - x_m[i]), the energy
  the operator has put into the master port (E_op(0) = 0, so <= 0): a negative value is energy
  returned to the operator -- a passivity violation at the operator's port.
- actuator_net_energy_J: sum_i -f_fb[i] (x_m[i+1] - x_m[i]) + f_s[i] (x_s[i+1] - x_s[i]), the net
  work both actuators did on their devices over the run.
- contact_onsets: rows where |f_e| exceeds metrics.contact_threshold_N and did not in the row before
  (the first row counts if it is in contact).
"""

from __future__ import annotations

import math

import numpy as np

from ..controllers.base import PASSIVITY_CODES
from ..core.jit import jitable_alloc
from ..core import layout as L

METRIC_NAMES = (
    "rms_position_error_m",
    "final_position_error_m",
    "max_position_error_m",
    "force_tracking_rmse_N",
    "peak_free_motion_feedback_N",
    "peak_feedback_rate_N_per_s",
    "peak_free_motion_feedback_rate_N_per_s",
    "min_energy_master_J",
    "min_energy_slave_J",
    "passivity_violations",
    "damping_energy_J",
    "diverged",
    "diverged_at_s",
    "free_motion_chatter_steps",
    "free_motion_feedback_total_variation_N_per_s",
    "free_motion_feedback_hf_rms_N",
    "operator_energy_min_J",
    "actuator_net_energy_J",
    "contact_onsets",
)
N_METRICS = len(METRIC_NAMES)

# How tables show metrics: (key, label with the unit shown, scale from SI; None = count/flag).
METRIC_LABELS = (
    ("rms_position_error_m", "rms x_m-x_s [mm]", 1e3),
    ("final_position_error_m", "final x_m-x_s [mm]", 1e3),
    ("max_position_error_m", "max x_m-x_s [mm]", 1e3),
    ("force_tracking_rmse_N", "force rmse [N]", 1.0),
    ("peak_free_motion_feedback_N", "peak free f_fb [N]", 1.0),
    ("peak_feedback_rate_N_per_s", "peak df_fb/dt [N/s]", 1.0),
    ("peak_free_motion_feedback_rate_N_per_s", "peak free df_fb/dt [N/s]", 1.0),
    ("min_energy_master_J", "min E_m [J]", 1.0),
    ("min_energy_slave_J", "min E_s [J]", 1.0),
    ("passivity_violations", "violations [steps]", None),
    ("free_motion_chatter_steps", "free chatter [steps]", None),
    ("free_motion_feedback_total_variation_N_per_s", "free mean df_fb rate [N/s]", 1.0),
    ("free_motion_feedback_hf_rms_N", "free hf rms f_fb [N]", 1.0),
    ("operator_energy_min_J", "min operator energy [J]", 1.0),
    ("actuator_net_energy_J", "actuator net energy [J]", 1.0),
    ("contact_onsets", "contact onsets", None),
    ("diverged", "diverged", None),
    ("diverged_at_s", "diverged at [s]", 1.0),
)
CHECK_NONE = PASSIVITY_CODES["none"]
CHECK_ENERGY = PASSIVITY_CODES["energy"]
CHECK_CHANNEL_ENERGY = PASSIVITY_CODES["channel-energy"]
M_PASSIVITY = METRIC_NAMES.index("passivity_violations")
M_DIVERGED = METRIC_NAMES.index("diverged")
M_CHATTER = METRIC_NAMES.index("free_motion_chatter_steps")
COUNT_METRICS = ("passivity_violations", "free_motion_chatter_steps", "contact_onsets")


@jitable_alloc
def _nanmin(x):
    m = math.inf
    found = False
    for v in x:
        if v == v and v < m:
            m = v
            found = True
    return m if found else math.nan


@jitable_alloc
def metric_vector(tr, diverged, check, dt, contact_threshold, guard_s, energy_eps, power_eps,
                  chatter_threshold, hf_cutoff_hz):
    """All metrics of trace array `tr` (rows x columns, core/layout.TRACE first) as a float vector
    (METRIC_NAMES order). check: the controller's passivity check (controllers/base.PASSIVITY_CODES)."""
    out = np.full(N_METRICS, math.nan)
    n = tr.shape[0]
    if n == 0:
        out[M_DIVERGED] = 1.0 if diverged else 0.0
        return out
    # The columns used, gathered in one pass over the rows: the trace is row-major, so every pass
    # over one column would touch every row's cache lines again (the batch engine runs this per run).
    x_m = np.empty(n)
    x_s = np.empty(n)
    f_fb = np.empty(n)
    f_e = np.empty(n)
    t2 = np.empty(n)
    f_h = np.empty(n)
    f_s = np.empty(n)
    e_m = np.empty(n)
    e_s = np.empty(n)
    p_m = np.empty(n)
    p_s = np.empty(n)
    for i in range(n):
        x_m[i] = tr[i, L.C_XM]
        x_s[i] = tr[i, L.C_XS]
        f_fb[i] = tr[i, L.C_FFB]
        f_e[i] = tr[i, L.C_FE]
        t2[i] = tr[i, L.C_T2]
        f_h[i] = tr[i, L.C_FH]
        f_s[i] = tr[i, L.C_FS]
        e_m[i] = tr[i, L.C_EM]
        e_s[i] = tr[i, L.C_ES]
        p_m[i] = tr[i, L.C_PM]
        p_s[i] = tr[i, L.C_PS]
    # one in-order pass (np.mean sums pairwise, compiled code in order: the same loop for both)
    s2 = 0.0
    emax = 0.0
    for i in range(n):
        e = x_m[i] - x_s[i]
        s2 += e * e
        if abs(e) > emax:
            emax = abs(e)
    out[0] = math.sqrt(s2 / n)
    out[1] = abs(x_m[n - 1] - x_s[n - 1])
    out[2] = emax
    # force tracking against the delay-aligned environment force
    s = 0.0
    cnt = 0
    for i in range(n):
        if t2[i] == t2[i]:
            j = i - int(round(t2[i] / dt))
            if j >= 0:
                fa = f_e[j]
                if abs(fa) > contact_threshold:
                    d = f_fb[i] - fa
                    s += d * d
                    cnt += 1
    if cnt > 0:
        out[3] = math.sqrt(s / cnt)
    # free motion: no contact within +- guard
    g = int(round(guard_s / dt))
    contact = np.zeros(n + 1)
    for i in range(n):
        contact[i + 1] = contact[i] + (1.0 if abs(f_e[i]) > contact_threshold else 0.0)
    peak = -1.0
    peak_rate_free = -1.0
    peak_rate = 0.0
    freem = np.zeros(n + 1)  # 1 where free; freem[n] = 0 (no row after the last)
    for i in range(n):
        lo = max(0, i - g)
        hi = min(n, i + g + 1)
        free = contact[hi] - contact[lo] == 0.0
        if free:
            freem[i] = 1.0
        if i + 1 < n:
            rate = abs(f_fb[i + 1] - f_fb[i]) / dt
            if rate > peak_rate:
                peak_rate = rate
            if free and rate > peak_rate_free:
                peak_rate_free = rate
        if free and abs(f_fb[i]) > peak:
            peak = abs(f_fb[i])
    if peak >= 0.0:
        out[4] = peak
    out[5] = peak_rate
    if peak_rate_free >= 0.0:
        out[6] = peak_rate_free
    out[7] = _nanmin(e_m)
    out[8] = _nanmin(e_s)
    viol = 0
    if check == CHECK_NONE:
        viol = -1
    elif check == CHECK_ENERGY:
        for i in range(n):
            if e_m[i] < -energy_eps or e_s[i] < -energy_eps:
                viol += 1
    elif check == CHECK_CHANNEL_ENERGY:
        for i in range(n):
            if e_m[i] - e_s[i] < -energy_eps:
                viol += 1
    else:
        for i in range(n):
            if p_m[i] < -power_eps or p_s[i] < -power_eps:
                viol += 1
    out[M_PASSIVITY] = viol
    eb = tr[n - 1, L.C_EBACT]
    out[10] = eb
    out[M_DIVERGED] = 1.0 if diverged else 0.0
    out[12] = tr[n - 1, L.C_T] + dt if diverged else math.nan
    # felt force over free motion: chatter, total variation, high-frequency content
    chatter = 0
    tv = 0.0
    n_tv = 0
    a = 1.0 / (1.0 + 2.0 * math.pi * hf_cutoff_hz * dt)
    y = 0.0
    s_hf = 0.0
    n_hf = 0
    for i in range(n):
        if i > 0:
            y = a * (y + f_fb[i] - f_fb[i - 1])
        if freem[i] == 0.0:
            continue
        s_hf += y * y
        n_hf += 1
        if freem[i + 1] > 0.0:  # the step d_i = f_fb[i+1] - f_fb[i] lies in free motion
            d = f_fb[i + 1] - f_fb[i]
            tv += abs(d)
            n_tv += 1
            if i + 2 < n and freem[i + 2] > 0.0:
                d1 = f_fb[i + 2] - f_fb[i + 1]
                if abs(d) > chatter_threshold and abs(d1) > chatter_threshold and d * d1 < 0.0:
                    chatter += 1
    out[M_CHATTER] = chatter
    out[M_CHATTER + 1] = tv / (n_tv * dt) if n_tv > 0 else math.nan
    out[M_CHATTER + 2] = math.sqrt(s_hf / n_hf) if n_hf > 0 else math.nan
    # energies at the ports
    e_op = 0.0
    e_min = 0.0
    e_act = 0.0
    for i in range(n - 1):
        dxm = x_m[i + 1] - x_m[i]
        e_op += f_h[i] * dxm
        if e_op < e_min:
            e_min = e_op
        e_act += -f_fb[i] * dxm + f_s[i] * (x_s[i + 1] - x_s[i])
    out[M_CHATTER + 3] = e_min if e_op == e_op else math.nan
    out[M_CHATTER + 4] = e_act
    onsets = 0
    for i in range(n):
        if abs(f_e[i]) > contact_threshold and (i == 0 or not abs(f_e[i - 1]) > contact_threshold):
            onsets += 1
    out[M_CHATTER + 5] = onsets
    return out


def format_metric(v, scale=None, digits=4, dash="-") -> str:
    """A metric value for a table: None/NaN/inf as a dash, booleans as yes/no, floats scaled."""
    if v is None:
        return dash
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return dash
        v = v * (scale or 1.0)
        return f"{v:.{digits}g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.{digits - 1}e}"
    return str(v)


def metrics_from_vector(vec) -> dict:
    d = {}
    for name, v in zip(METRIC_NAMES, vec):
        v = float(v)
        if name == "diverged":
            d[name] = bool(v)
        elif name in COUNT_METRICS:
            d[name] = int(v) if v == v else None
        else:
            d[name] = v if math.isfinite(v) else None
    return d


def metrics(trace) -> dict:
    """Metrics dict of a Trace (see passivelink.trace)."""
    sc = trace.scenario
    m = sc.metrics
    vec = metric_vector(np.ascontiguousarray(trace.standard_array()), trace.diverged, trace.controller_info.passivity_code, sc.simulation.dt_s,
                        m.contact_threshold_N, m.free_motion_guard_s, m.energy_eps_J, m.power_eps_W,
                        m.chatter_threshold_N, m.hf_cutoff_hz)
    return metrics_from_vector(vec)
