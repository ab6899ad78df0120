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
  "channel-energy", the energy in transit E_m - E_s (wave); for "none" (direct: nothing observed)
  the vector holds -1 and the dict/JSON null (metrics_from_vector: "does not apply", like NaN).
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
- channel_energy_min_J: min over n of E_ch(n) = sum_{i<n} (P_ch_m[i] - P_ch_s[i]) dt, the energy the
  operator side has put into the communication channel as a two-port (E_ch(0) = 0, so <= 0):
  negative means the channel, as its ports see it, released energy it was never given. NaN for a
  controller that does not declare its channel port powers (virtual-wall).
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
    "channel_energy_min_J",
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
    ("channel_energy_min_J", "min channel energy [J]", 1.0),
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
def metric_vector(tr, diverged, check, dt, contact_threshold, guard_s, energy_eps, power_eps,
                  chatter_threshold, hf_cutoff_hz):
    """All metrics of trace array `tr` (rows x columns, core/layout.TRACE first) as a float vector
    (METRIC_NAMES order). check: the controller's passivity check (controllers/base.PASSIVITY_CODES).

    One in-order pass over the rows (after the contact prefix count): the trace is row-major, so
    a pass per column would fetch every row's cache lines again, and the batch engine runs this
    once per run. Every sum runs in row order, so compiled and interpreted metrics are
    bit-identical (np.mean would sum pairwise).
    """
    out = np.full(N_METRICS, math.nan)
    n = tr.shape[0]
    if n == 0:
        out[M_DIVERGED] = 1.0 if diverged else 0.0
        return out
    g = int(round(guard_s / dt))
    # contact[i] = number of contact rows before row i (prefix count): free motion is a window
    # [i - g, i + g] without contact; the one array the metrics allocate.
    contact = np.empty(n + 1, dtype=np.int64)
    contact[0] = 0
    for i in range(n):
        contact[i + 1] = contact[i] + (1 if abs(tr[i, L.C_FE]) > contact_threshold else 0)
    s2 = 0.0
    emax = 0.0
    s_ft = 0.0
    cnt = 0
    peak = -1.0
    peak_rate_free = -1.0
    peak_rate = 0.0
    em_min = math.inf
    es_min = math.inf
    viol = 0
    chatter = 0
    tv = 0.0
    n_tv = 0
    a = 1.0 / (1.0 + 2.0 * math.pi * hf_cutoff_hz * dt)
    y = 0.0
    s_hf = 0.0
    n_hf = 0
    e_op = 0.0
    e_min = 0.0
    e_act = 0.0
    e_ch = 0.0
    e_ch_min = 0.0
    onsets = 0
    was_contact = False
    free_next = contact[min(n, g + 1)] - contact[0] == 0  # row 0
    for i in range(n):
        row = tr[i]
        x_m = row[L.C_XM]
        x_s = row[L.C_XS]
        f_fb = row[L.C_FFB]
        f_e = row[L.C_FE]
        e = x_m - x_s
        s2 += e * e
        if abs(e) > emax:
            emax = abs(e)
        t2 = row[L.C_T2]
        if t2 == t2:
            j = i - int(round(t2 / dt))
            if 0 <= j < n:  # a negative age (a clock offset's uncertainty, --ages offset) stays in the trace
                fa = tr[j, L.C_FE]
                if abs(fa) > contact_threshold:
                    d = f_fb - fa
                    s_ft += d * d
                    cnt += 1
        free = free_next
        if i + 1 < n:
            free_next = contact[min(n, i + g + 2)] - contact[max(0, i + 1 - g)] == 0
        else:
            free_next = False
        if i + 1 < n:
            f_fb1 = tr[i + 1, L.C_FFB]
            rate = abs(f_fb1 - f_fb) / dt
            if rate > peak_rate:
                peak_rate = rate
            if free and rate > peak_rate_free:
                peak_rate_free = rate
        if free and abs(f_fb) > peak:
            peak = abs(f_fb)
        em = row[L.C_EM]
        es = row[L.C_ES]
        if em == em and em < em_min:
            em_min = em
        if es == es and es < es_min:
            es_min = es
        if check == CHECK_ENERGY:
            if em < -energy_eps or es < -energy_eps:
                viol += 1
        elif check == CHECK_CHANNEL_ENERGY:
            if em - es < -energy_eps:
                viol += 1
        elif check != CHECK_NONE:
            if row[L.C_PM] < -power_eps or row[L.C_PS] < -power_eps:
                viol += 1
        if i > 0:
            y = a * (y + f_fb - tr[i - 1, L.C_FFB])
        if free:
            s_hf += y * y
            n_hf += 1
            if free_next:
                d = tr[i + 1, L.C_FFB] - f_fb
                tv += abs(d)
                n_tv += 1
                if i + 2 < n and contact[min(n, i + g + 3)] - contact[max(0, i + 2 - g)] == 0:
                    d1 = tr[i + 2, L.C_FFB] - tr[i + 1, L.C_FFB]
                    if abs(d) > chatter_threshold and abs(d1) > chatter_threshold and d * d1 < 0.0:
                        chatter += 1
        if i + 1 < n:
            dxm = tr[i + 1, L.C_XM] - x_m
            e_op += row[L.C_FH] * dxm
            if e_op < e_min:
                e_min = e_op
            e_act += -f_fb * dxm + row[L.C_FS] * (tr[i + 1, L.C_XS] - x_s)
        e_ch += (row[L.C_P_CH_M] - row[L.C_P_CH_S]) * dt
        if e_ch < e_ch_min:
            e_ch_min = e_ch
        in_contact = abs(f_e) > contact_threshold
        if in_contact and not was_contact:
            onsets += 1
        was_contact = in_contact
    out[0] = math.sqrt(s2 / n)
    out[1] = abs(tr[n - 1, L.C_XM] - tr[n - 1, L.C_XS])
    out[2] = emax
    if cnt > 0:
        out[3] = math.sqrt(s_ft / cnt)
    if peak >= 0.0:
        out[4] = peak
    out[5] = peak_rate
    if peak_rate_free >= 0.0:
        out[6] = peak_rate_free
    out[7] = em_min if em_min < math.inf else math.nan
    out[8] = es_min if es_min < math.inf else math.nan
    out[M_PASSIVITY] = -1 if check == CHECK_NONE else viol
    out[10] = tr[n - 1, L.C_EBACT]
    out[M_DIVERGED] = 1.0 if diverged else 0.0
    out[12] = tr[n - 1, L.C_T] + dt if diverged else math.nan
    out[M_CHATTER] = chatter
    out[M_CHATTER + 1] = tv / (n_tv * dt) if n_tv > 0 else math.nan
    out[M_CHATTER + 2] = math.sqrt(s_hf / n_hf) if n_hf > 0 else math.nan
    out[M_CHATTER + 3] = e_min if e_op == e_op else math.nan
    out[M_CHATTER + 4] = e_act
    out[M_CHATTER + 5] = onsets
    out[M_CHATTER + 6] = e_ch_min if e_ch == e_ch else math.nan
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


def applicable(name: str, values):
    """`values` of metric `name` as floats with NaN where the metric does not apply: NaN already, or
    passivity_violations < 0 (metric_vector's -1 for a controller without a passivity check)."""
    x = np.asarray(values, dtype=np.float64)
    if name == "passivity_violations":
        x = np.where(x < 0, math.nan, x)
    return x


def metrics_from_vector(vec) -> dict:
    """The JSON-ready dict of a metric vector: null (None) where a metric does not apply."""
    d = {}
    for name, v in zip(METRIC_NAMES, vec):
        v = float(v)
        if name == "diverged":
            d[name] = bool(v)
        elif name in COUNT_METRICS:
            d[name] = int(v) if v == v and not (name == "passivity_violations" and v < 0) else None
        else:
            d[name] = v if math.isfinite(v) else None
    return d


def trace_metric_vector(trace) -> np.ndarray:
    """The metric vector (METRIC_NAMES order) of a Trace: what the batch kernel computes per run."""
    sc = trace.scenario
    m = sc.metrics
    return metric_vector(np.ascontiguousarray(trace.standard_array()), trace.diverged, trace.controller_info.passivity_code, sc.simulation.dt_s,
                         m.contact_threshold_N, m.free_motion_guard_s, m.energy_eps_J, m.power_eps_W,
                         m.chatter_threshold_N, m.hf_cutoff_hz)


def metrics(trace) -> dict:
    """Metrics dict of a Trace (see passivelink.trace); of an n-DOF trace: ndof_metrics below."""
    if trace.scenario.simulation.dof > 1:
        return ndof_metrics(trace)
    return metrics_from_vector(trace_metric_vector(trace))


# --- n-DOF traces ---------------------------------------------------------------------------------
# Metrics of an n-DOF trace (simulation.dof > 1): vector norms, plus the 1-DOF metrics per axis.
#
# The keys are those of analysis/metrics.py (docs/metrics.md), computed on vectors:
# - position errors: |x_m - x_s| (Euclidean norm);
# - contact: |f_e| > metrics.contact_threshold_N; free motion, contact_onsets as in 1-DOF on that norm;
# - peak_free_motion_feedback_N: max |f_fb| (norm) over free motion; the feedback rates: max
#   |f_fb(t + dt) - f_fb(t)| / dt;
# - energies: the port's energy is the sum over axes (per-axis mode) or the port's own scalar
#   (vector mode); operator_energy_min_J, actuator_net_energy_J, channel_energy_min_J with dot
#   products (f . dx);
# - passivity_violations: rows where the controller's passivity check fails on any axis or port;
# - force_tracking_rmse_N: RMS of |f_fb(t) - f_e(t - T2(t))| over aligned contact rows.
# The chatter, total-variation and high-pass metrics are defined on one axis: they are reported per
# axis only (`per_axis`, the 1-DOF metric_vector on each axis's columns), and null at the top.
# `contact_force_direction_error_deg` (n-DOF only): the mean angle between the felt force f_fb (signed
# like f_e) and the normal of the wall in contact, over the contact rows: 0 for a transparent
# rendering of a frictionless wall, whose force is along its normal.




PER_AXIS_ONLY = ("free_motion_chatter_steps", "free_motion_feedback_total_variation_N_per_s",
                 "free_motion_feedback_hf_rms_N")


def vector(trace, name: str) -> np.ndarray:
    """Column `name` of an n-DOF trace as rows x n (a per-port column: rows x 1)."""
    cols = trace.columns
    if f"{name}.0" in cols:
        nd = trace.scenario.simulation.dof
        return np.stack([trace.array[:, cols.index(f"{name}.{i}")] for i in range(nd)], axis=1)
    return trace.array[:, [cols.index(name)]]


def axis_array(trace, i: int) -> np.ndarray:
    """The standard 1-DOF array (core/layout.TRACE_COLUMNS) of axis i of an n-DOF trace: each
    per-axis column's component i, each per-port column as it is."""
    cols = trace.columns
    out = np.full((trace.array.shape[0], L.N_COLUMNS), np.nan)
    for j, c in enumerate(L.TRACE_COLUMNS):
        name = f"{c}.{i}" if f"{c}.{i}" in cols else c
        if name in cols:
            out[:, j] = trace.array[:, cols.index(name)]
    return out


def _free_rows(contact: np.ndarray, dt: float, guard_s: float) -> np.ndarray:
    g = int(round(guard_s / dt))
    near = np.convolve(contact.astype(np.int64), np.ones(2 * g + 1, dtype=np.int64), mode="same") > 0
    return ~near


def ndof_metrics(trace) -> dict:
    """The metrics dict of an n-DOF trace (module docstring), with `per_axis`: one 1-DOF metrics
    dict per axis."""
    sc = trace.scenario
    m = sc.metrics
    dt = sc.simulation.dt_s
    nd = sc.simulation.dof
    ctrl = trace.controller_info
    per_axis = [metrics_from_vector(metric_vector(np.ascontiguousarray(axis_array(trace, i)), trace.diverged,
                                                  ctrl.passivity_code, dt, m.contact_threshold_N,
                                                  m.free_motion_guard_s, m.energy_eps_J, m.power_eps_W,
                                                  m.chatter_threshold_N, m.hf_cutoff_hz)) for i in range(nd)]
    out: dict = {k: None for k in METRIC_NAMES}
    n = trace.array.shape[0]
    out["diverged"] = bool(trace.diverged)
    out["diverged_at_s"] = float(trace["t"][-1] + dt) if trace.diverged and n else None
    if n == 0:
        return {**out, "per_axis": per_axis}
    x_m, x_s, f_fb, f_e = (vector(trace, c) for c in ("x_m", "x_s", "f_fb", "f_e"))
    f_h, f_s = vector(trace, "f_h"), vector(trace, "f_s")
    err = np.linalg.norm(x_m - x_s, axis=1)
    out["rms_position_error_m"] = float(np.sqrt(np.mean(err ** 2)))
    out["final_position_error_m"] = float(err[-1])
    out["max_position_error_m"] = float(err.max())
    fe_norm = np.linalg.norm(f_e, axis=1)
    contact = fe_norm > m.contact_threshold_N
    free = _free_rows(contact, dt, m.free_motion_guard_s)
    ffb_norm = np.linalg.norm(f_fb, axis=1)
    if free.any():
        out["peak_free_motion_feedback_N"] = float(ffb_norm[free].max())
    if n > 1:
        rate = np.linalg.norm(np.diff(f_fb, axis=0), axis=1) / dt
        out["peak_feedback_rate_N_per_s"] = float(rate.max())
        free_pair = free[:-1] & free[1:]
        if free_pair.any():
            out["peak_free_motion_feedback_rate_N_per_s"] = float(rate[free_pair].max())
    out["contact_onsets"] = int(contact[0]) + int(np.count_nonzero(contact[1:] & ~contact[:-1]))
    # force tracking: f_fb(t) against f_e at the send time of the force packet in use
    age = trace["T2"]
    ok = np.isfinite(age)
    k = np.clip(np.round((trace["t"] - np.where(ok, age, 0.0)) / dt).astype(np.int64), 0, n - 1)
    aligned = ok & contact[k]
    if aligned.any():
        d = np.linalg.norm(f_fb[aligned] - f_e[k[aligned]], axis=1)
        out["force_tracking_rmse_N"] = float(np.sqrt(np.mean(d ** 2)))
    for key, col in (("min_energy_master_J", "E_m"), ("min_energy_slave_J", "E_s")):
        e = vector(trace, col).sum(axis=1)
        if np.isfinite(e).any():
            out[key] = float(np.nanmin(e))
    e_bact = vector(trace, "E_Bact").sum(axis=1)
    out["damping_energy_J"] = float(e_bact[-1]) if math.isfinite(e_bact[-1]) else None
    viol = [a["passivity_violations"] for a in per_axis]
    if ctrl.passivity != "none":
        out["passivity_violations"] = _violations(trace, ctrl.passivity, m)
    elif any(v is not None for v in viol):
        out["passivity_violations"] = None
    if n > 1:
        dxm, dxs = np.diff(x_m, axis=0), np.diff(x_s, axis=0)
        e_op = np.concatenate([[0.0], np.cumsum(np.einsum("ij,ij->i", f_h[:-1], dxm))])
        out["operator_energy_min_J"] = float(e_op.min()) if np.isfinite(e_op).all() else None
        e_act = float(np.sum(np.einsum("ij,ij->i", -f_fb[:-1], dxm) + np.einsum("ij,ij->i", f_s[:-1], dxs)))
        out["actuator_net_energy_J"] = e_act if math.isfinite(e_act) else None
    p_ch = vector(trace, "P_ch_m").sum(axis=1) - vector(trace, "P_ch_s").sum(axis=1)
    if np.isfinite(p_ch).all():
        out["channel_energy_min_J"] = float(min(0.0, np.min(np.cumsum(p_ch[:-1]) * dt))) if n > 1 else 0.0
    out["contact_force_direction_error_deg"] = _direction_error(trace, f_fb, contact)
    out["pc_dissipated_energy_J"] = pc_dissipated_energy(trace)
    out["per_axis"] = per_axis
    return out


def pc_dissipated_energy(trace) -> float | None:
    """Energy [J] the passivity controllers dissipated over the run, both ports, all axes: the
    integral of what each PC adds to its port's balance -- the master's P_m - P_m_obs (alpha |v|^2,
    B_act |v|^2) and the slave's P_s - P_s_obs (r-passivity family, -beta |f|^2) or P_s_obs - P_s
    (TDPA, whose P_s is the power out of the channel: f . (v_sd - v_cmd)). None without PCs."""
    ctrl = trace.controller_info
    if ctrl.passivity not in ("energy", "power") or not np.isfinite(trace.array[:, trace.columns.index(
            "P_m_obs" if "P_m_obs" in trace.columns else "P_m_obs.0")]).any():
        return None
    dt = trace.scenario.simulation.dt_s
    master = vector(trace, "P_m").sum(axis=1) - vector(trace, "P_m_obs").sum(axis=1)
    slave = vector(trace, "P_s").sum(axis=1) - vector(trace, "P_s_obs").sum(axis=1)
    if ctrl.passivity == "energy":
        slave = -slave
    e = float(np.nansum(master + slave) * dt)
    return e if math.isfinite(e) else None


def _violations(trace, check: str, m) -> int:
    """Rows where the passivity check fails on any axis (per-axis mode) or port (vector mode)."""
    if check == "energy":
        q = np.concatenate([vector(trace, "E_m"), vector(trace, "E_s")], axis=1)
        bad = q < -m.energy_eps_J
    elif check == "power":
        q = np.concatenate([vector(trace, "P_m"), vector(trace, "P_s")], axis=1)
        bad = q < -m.power_eps_W
    else:  # channel-energy: the energy in transit, E_m - E_s, per axis
        q = vector(trace, "E_m") - vector(trace, "E_s")
        bad = q < -m.energy_eps_J
    return int(np.count_nonzero(bad.any(axis=1)))


def _direction_error(trace, f_fb: np.ndarray, contact: np.ndarray) -> float | None:
    """Mean angle [deg] between the felt force and the normal of the wall in contact (the last
    wall the slave penetrates) over the contact rows where |f_fb| > 0; None without walls/contact."""
    walls = trace.scenario.environment.walls
    if not walls or not contact.any():
        return None
    nd = trace.scenario.simulation.dof
    x_s = vector(trace, "x_s")
    angles = []
    geo = [w.geometry(nd) for w in walls]
    for r in np.flatnonzero(contact):
        normal = None
        for point, nrm in geo:
            if np.dot(nrm, x_s[r] - np.asarray(point)) > 0.0:
                normal = np.asarray(nrm)
        f = f_fb[r]
        nf = np.linalg.norm(f)
        if normal is None or nf == 0.0:
            continue
        # f_fb is signed like f_e (the force tracking compares them): ideally along the normal
        c = float(np.clip(np.dot(f, normal) / nf, -1.0, 1.0))
        angles.append(math.degrees(math.acos(c)))
    return float(np.mean(angles)) if angles else None

