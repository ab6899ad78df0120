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
from ..core.jit import index, jitable, jitable_alloc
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
# The trace columns the 1-DOF metric pass reads (metric_columns, metric_rows, metric_finish). A batch
# run whose trace is not kept writes only these into its rows (engine/period.py, rows="metrics"):
# ~20 stores a period fewer. tests/test_batch.py checks this list against the three functions'
# source and the narrow kernel's metrics against the full one's.
METRIC_COLUMNS = ("t", "x_m", "x_s", "f_h", "f_e", "f_fb", "f_s", "T2", "P_m", "P_s", "E_m", "E_s", "E_Bact",
                  "P_ch_m", "P_ch_s")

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


# The incremental metric pass. metric_vector (one trace, whole) and the batch kernel (a run's trace
# block by block while it is simulated, engine/batch.py) call the same three functions, so the
# values are the same doubles: `metric_columns` extends the contact prefix count and the f_e column
# over newly written rows, `metric_rows` folds rows into the accumulator state, `metric_finish`
# turns the state into the vector. A row's metrics need the contact count up to g + 2 rows ahead
# (the free-motion window), f_fb/x_m/x_s of the next two rows, f_fb of the row before and f_e at
# the send row of the force packet in use (any age: the whole f_e column is kept); so a row is
# folded only once those rows exist, and everything else (every sum, in row order) is carried.
# The peak rates are carried as the largest |f_fb| change between rows and divided by dt at the
# end: dividing by dt > 0 is monotone, so max(|d|)/dt is the same double as max(|d|/dt), without
# a division per row.
(MS_S2, MS_EMAX, MS_SFT, MS_CNT, MS_PEAK, MS_PEAK_RATE_FREE, MS_PEAK_RATE, MS_EM_MIN, MS_ES_MIN, MS_VIOL,
 MS_CHATTER, MS_TV, MS_NTV, MS_Y, MS_SHF, MS_NHF, MS_EOP, MS_EOP_MIN, MS_EACT, MS_ECH, MS_ECH_MIN, MS_ONSETS,
 MS_WAS_CONTACT, MS_FREE_NEXT, MS_DONE) = range(25)
N_MSTATE = 25


@jitable_alloc
def metric_state():
    """The accumulators of metric_rows before any row (counts are whole numbers held as doubles)."""
    st = np.zeros(N_MSTATE)
    st[MS_PEAK] = -1.0
    st[MS_PEAK_RATE_FREE] = -1.0
    st[MS_EM_MIN] = math.inf
    st[MS_ES_MIN] = math.inf
    return st


@jitable_alloc
def metric_guard_rows(guard_s, dt):
    """g: free motion at row i is no contact in rows [i - g, i + g]."""
    return int(round(guard_s / dt))


@jitable
def metric_columns(tr, off, lo, hi, contact, fe, contact_threshold):
    """contact[i + 1] = contact rows before row i + 1 (prefix count, contact[0] = 0) and fe[i] = f_e
    of row i, for rows lo <= i < hi (row i is tr[i - off]); rows below lo already done."""
    if lo == 0:
        contact[0] = 0
    # the count carried in a register: read back from contact[i], it waited on the store of the
    # previous row every row (the compiler cannot prove contact does not alias tr or fe)
    c = contact[lo]
    for i in range(lo, hi):
        f_e = tr[index(i - off), L.C_FE]
        fe[index(i)] = f_e
        c += 1 if abs(f_e) > contact_threshold else 0
        contact[index(i + 1)] = c


@jitable
def metric_rows(st, tr, off, hi, n, final, contact, fe, check, dt, contact_threshold, guard_s, energy_eps,
                power_eps, chatter_threshold, hf_cutoff_hz):
    """Fold rows st[MS_DONE] <= i < hi into state st (row i is tr[i - off]; rows i - 1 .. i + 2 must be
    in tr, contact and fe filled up to row min(n, i + g + 2)). final: n is the trace's row count; else
    n is a lower bound (the rows written so far) and hi <= n - g - 2, and a row whose force packet
    was sent at a row not yet written stops the pass there (resumed by a later call)."""
    g = metric_guard_rows(guard_s, dt)
    a = 1.0 / (1.0 + 2.0 * math.pi * hf_cutoff_hz * dt)
    inv_dt = 1.0 / dt  # ages are whole periods up to rounding: t2 * (1/dt) rounds to the same count
    s2 = st[MS_S2]
    emax = st[MS_EMAX]
    s_ft = st[MS_SFT]
    cnt = int(st[MS_CNT])
    peak = st[MS_PEAK]
    peak_rate_free = st[MS_PEAK_RATE_FREE]
    peak_rate = st[MS_PEAK_RATE]
    em_min = st[MS_EM_MIN]
    es_min = st[MS_ES_MIN]
    viol = int(st[MS_VIOL])
    chatter = int(st[MS_CHATTER])
    tv = st[MS_TV]
    n_tv = int(st[MS_NTV])
    y = st[MS_Y]
    s_hf = st[MS_SHF]
    n_hf = int(st[MS_NHF])
    e_op = st[MS_EOP]
    e_min = st[MS_EOP_MIN]
    e_act = st[MS_EACT]
    e_ch = st[MS_ECH]
    e_ch_min = st[MS_ECH_MIN]
    onsets = int(st[MS_ONSETS])
    was_contact = st[MS_WAS_CONTACT] != 0.0
    free_next = st[MS_FREE_NEXT] != 0.0
    i = int(st[MS_DONE])
    while i < hi:
        row = tr[index(i - off)]  # index(): rows, contact and fe are read at indices >= 0
        t2 = row[L.C_T2]
        j = i - int(round(t2 * inv_dt)) if t2 == t2 else -1
        if not final and j >= n:
            break  # the packet's send row is not written yet (a negative age)
        if i == 0:
            free_next = contact[min(n, g + 1)] - contact[0] == 0
        x_m = row[L.C_XM]
        x_s = row[L.C_XS]
        f_fb = row[L.C_FFB]
        f_e = row[L.C_FE]
        e = x_m - x_s
        s2 += e * e
        if abs(e) > emax:
            emax = abs(e)
        if t2 == t2:
            if 0 <= j < n:  # a negative age (a clock offset's uncertainty, --ages offset) stays in the trace
                fa = fe[index(j)]
                if abs(fa) > contact_threshold:
                    d = f_fb - fa
                    s_ft += d * d
                    cnt += 1
        free = free_next
        if i + 1 < n:
            free_next = contact[index(min(n, i + g + 2))] - contact[index(max(0, i + 1 - g))] == 0
        else:
            free_next = False
        if i + 1 < n:
            f_fb1 = tr[index(i + 1 - off), L.C_FFB]
            step_change = abs(f_fb1 - f_fb)
            if step_change > peak_rate:
                peak_rate = step_change
            if free and step_change > peak_rate_free:
                peak_rate_free = step_change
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
            y = a * (y + f_fb - tr[index(i - 1 - off), L.C_FFB])
        if free:
            s_hf += y * y
            n_hf += 1
            if free_next:
                d = tr[index(i + 1 - off), L.C_FFB] - f_fb
                tv += abs(d)
                n_tv += 1
                if i + 2 < n and contact[index(min(n, i + g + 3))] - contact[index(max(0, i + 2 - g))] == 0:
                    d1 = tr[index(i + 2 - off), L.C_FFB] - tr[index(i + 1 - off), L.C_FFB]
                    if abs(d) > chatter_threshold and abs(d1) > chatter_threshold and d * d1 < 0.0:
                        chatter += 1
        if i + 1 < n:
            dxm = tr[index(i + 1 - off), L.C_XM] - x_m
            e_op += row[L.C_FH] * dxm
            if e_op < e_min:
                e_min = e_op
            e_act += -f_fb * dxm + row[L.C_FS] * (tr[index(i + 1 - off), L.C_XS] - x_s)
        e_ch += (row[L.C_P_CH_M] - row[L.C_P_CH_S]) * dt
        if e_ch < e_ch_min:
            e_ch_min = e_ch
        in_contact = abs(f_e) > contact_threshold
        if in_contact and not was_contact:
            onsets += 1
        was_contact = in_contact
        i += 1
    st[MS_S2] = s2
    st[MS_EMAX] = emax
    st[MS_SFT] = s_ft
    st[MS_CNT] = cnt
    st[MS_PEAK] = peak
    st[MS_PEAK_RATE_FREE] = peak_rate_free
    st[MS_PEAK_RATE] = peak_rate
    st[MS_EM_MIN] = em_min
    st[MS_ES_MIN] = es_min
    st[MS_VIOL] = viol
    st[MS_CHATTER] = chatter
    st[MS_TV] = tv
    st[MS_NTV] = n_tv
    st[MS_Y] = y
    st[MS_SHF] = s_hf
    st[MS_NHF] = n_hf
    st[MS_EOP] = e_op
    st[MS_EOP_MIN] = e_min
    st[MS_EACT] = e_act
    st[MS_ECH] = e_ch
    st[MS_ECH_MIN] = e_ch_min
    st[MS_ONSETS] = onsets
    st[MS_WAS_CONTACT] = 1.0 if was_contact else 0.0
    st[MS_FREE_NEXT] = 1.0 if free_next else 0.0
    st[MS_DONE] = i


@jitable
def metric_finish(st, tr, off, n, diverged, check, dt, out):
    """Write into out the metric vector (METRIC_NAMES order) of a trace of n rows whose every row
    has been folded into st (row i is tr[i - off]; only row n - 1 is read)."""
    for k in range(N_METRICS):
        out[k] = math.nan
    out[M_DIVERGED] = 1.0 if diverged else 0.0
    if n == 0:
        return
    cnt = int(st[MS_CNT])
    n_tv = int(st[MS_NTV])
    n_hf = int(st[MS_NHF])
    last = tr[n - 1 - off]
    out[0] = math.sqrt(st[MS_S2] / n)
    out[1] = abs(last[L.C_XM] - last[L.C_XS])
    out[2] = st[MS_EMAX]
    if cnt > 0:
        out[3] = math.sqrt(st[MS_SFT] / cnt)
    if st[MS_PEAK] >= 0.0:
        out[4] = st[MS_PEAK]
    out[5] = st[MS_PEAK_RATE] / dt
    if st[MS_PEAK_RATE_FREE] >= 0.0:
        out[6] = st[MS_PEAK_RATE_FREE] / dt
    out[7] = st[MS_EM_MIN] if st[MS_EM_MIN] < math.inf else math.nan
    out[8] = st[MS_ES_MIN] if st[MS_ES_MIN] < math.inf else math.nan
    out[M_PASSIVITY] = -1 if check == CHECK_NONE else int(st[MS_VIOL])
    out[10] = last[L.C_EBACT]
    out[12] = last[L.C_T] + dt if diverged else math.nan
    out[M_CHATTER] = int(st[MS_CHATTER])
    out[M_CHATTER + 1] = st[MS_TV] / (n_tv * dt) if n_tv > 0 else math.nan
    out[M_CHATTER + 2] = math.sqrt(st[MS_SHF] / n_hf) if n_hf > 0 else math.nan
    out[M_CHATTER + 3] = st[MS_EOP_MIN] if st[MS_EOP] == st[MS_EOP] else math.nan
    out[M_CHATTER + 4] = st[MS_EACT]
    out[M_CHATTER + 5] = int(st[MS_ONSETS])
    out[M_CHATTER + 6] = st[MS_ECH_MIN] if st[MS_ECH] == st[MS_ECH] else math.nan


@jitable_alloc
def metric_vector(tr, diverged, check, dt, contact_threshold, guard_s, energy_eps, power_eps,
                  chatter_threshold, hf_cutoff_hz):
    """All metrics of trace array `tr` (rows x columns, core/layout.TRACE first) as a float vector
    (METRIC_NAMES order). check: the controller's passivity check (controllers/base.PASSIVITY_CODES).

    The incremental pass above over the whole trace at once (the batch kernel runs it block by
    block as a run is simulated: the same functions). One in-order pass over the rows (after the
    contact prefix count): the trace is row-major, so a pass per column would fetch every row's
    cache lines again. Every sum runs in row order, so compiled and interpreted metrics are
    bit-identical (np.mean would sum pairwise), and so are whole and block-wise passes.
    """
    out = np.empty(N_METRICS)
    n = tr.shape[0]
    contact = np.empty(n + 1, dtype=np.int64)
    fe = np.empty(n)
    metric_columns(tr, 0, 0, n, contact, fe, contact_threshold)
    st = metric_state()
    metric_rows(st, tr, 0, n, n, True, contact, fe, check, dt, contact_threshold, guard_s, energy_eps, power_eps,
                chatter_threshold, hf_cutoff_hz)
    metric_finish(st, tr, 0, n, diverged, check, dt, out)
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
# `ndof_metric_vector` is jitable, like analysis/metrics.metric_vector, and is the one definition of
# the n-DOF scalar metrics: the batch engine calls it compiled in its kernel (engine/batch.py), and
# `ndof_metrics` (the dict of `metrics(trace)` for an n-DOF trace) calls the same function (compiled
# by `compiled_ndof_metric_vector`, cached on disk) and adds `per_axis`.
#
# The keys are those of analysis/metrics.py (docs/metrics.md), computed on vectors:
# - position errors: |x_m - x_s| (Euclidean norm);
# - contact: |f_e| > metrics.contact_threshold_N; free motion (no contact within
#   +- free_motion_guard_s), contact_onsets as in 1-DOF on that norm;
# - peak_free_motion_feedback_N: max |f_fb| (norm) over free motion; the feedback rates: max
#   |f_fb(t + dt) - f_fb(t)| / dt over the run and over pairs of free rows;
# - energies: the port's energy is the sum over axes (per-axis mode) or the port's own scalar
#   (vector mode); operator_energy_min_J, actuator_net_energy_J, channel_energy_min_J with dot
#   products (f . dx);
# - passivity_violations: rows where the controller's passivity check fails on any axis or port;
# - force_tracking_rmse_N: RMS of |f_fb(t) - f_e(t - T2(t))| over aligned contact rows (the send
#   row clipped to the trace);
# - contact_force_direction_error_deg (n-DOF only): the mean angle between the felt force f_fb (signed
#   like f_e) and the normal of the wall in contact (the last wall the slave penetrates), over the
#   contact rows with f_fb != 0: 0 for a transparent rendering of a frictionless wall, whose force is
#   along its normal;
# - pc_dissipated_energy_J (n-DOF only): the energy the passivity controllers dissipated, both ports,
#   all axes (`ndof_metric_vector`'s docstring).
# The chatter, total-variation and high-pass metrics are defined on one axis: they are reported per
# axis only (`per_axis`, the 1-DOF metric_vector on each axis's columns), and NaN (null) at the top.

NDOF_EXTRA_METRICS = ("contact_force_direction_error_deg", "pc_dissipated_energy_J")
# The n-DOF metric vector: the 1-DOF names (same order, same index), then the n-DOF-only ones.
NDOF_METRIC_NAMES = METRIC_NAMES + NDOF_EXTRA_METRICS
N_NDOF_METRICS = len(NDOF_METRIC_NAMES)
NDOF_METRIC_LABELS = (
    ("contact_force_direction_error_deg", "felt-force direction error [deg]", 1.0),
    ("pc_dissipated_energy_J", "PC dissipated energy [J]", 1.0),
)
PER_AXIS_ONLY = ("free_motion_chatter_steps", "free_motion_feedback_total_variation_N_per_s",
                 "free_motion_feedback_hf_rms_N")

# The trace quantities the n-DOF metrics read; `column_map` gives each one's (first column, count):
# count nd for a per-axis column (x_m.0 ... consecutive), 1 for a per-port one.
QUANTITIES = ("t", "x_m", "x_s", "f_h", "f_e", "f_fb", "f_s", "T2", "E_m", "E_s", "P_m", "P_s", "E_Bact",
              "P_ch_m", "P_ch_s", "P_m_obs", "P_s_obs")
(Q_T, Q_XM, Q_XS, Q_FH, Q_FE, Q_FFB, Q_FS, Q_T2, Q_EM, Q_ES, Q_PM, Q_PS, Q_EBACT, Q_PCH_M, Q_PCH_S, Q_PM_OBS,
 Q_PS_OBS) = range(len(QUANTITIES))

CHECK_POWER = PASSIVITY_CODES["power"]


def column_map(columns: tuple[str, ...]) -> np.ndarray:
    """(len(QUANTITIES), 2) int64: first column and count of each quantity in a trace's columns."""
    out = np.zeros((len(QUANTITIES), 2), dtype=np.int64)
    for q, name in enumerate(QUANTITIES):
        if f"{name}.0" in columns:
            k = 0
            while f"{name}.{k}" in columns:
                if columns.index(f"{name}.{k}") != columns.index(f"{name}.0") + k:
                    raise ValueError(f"trace column {name}.{k} does not follow {name}.{k - 1}")
                k += 1
            out[q] = (columns.index(f"{name}.0"), k)
        elif name in columns:
            out[q] = (columns.index(name), 1)
        else:
            raise ValueError(f"trace has no column {name!r} (nor {name}.0)")
    return out


@jitable_alloc
def _sum_row(row, cols, q):
    """Sum over the axes (or the one port value) of quantity q in a trace row, in axis order."""
    c0 = cols[q, 0]
    s = row[c0]
    for k in range(1, cols[q, 1]):
        s += row[c0 + k]
    return s


@jitable_alloc
def _norm_row(row, cols, q):
    """|quantity q| of a row: sqrt of the squares summed in axis order (numpy.linalg.norm's order)."""
    c0 = cols[q, 0]
    s = row[c0] * row[c0]
    for k in range(1, cols[q, 1]):
        s += row[c0 + k] * row[c0 + k]
    return math.sqrt(s)


@jitable_alloc
def ndof_metric_vector(tr, cols, diverged, check, dt, walls, contact_threshold, guard_s, energy_eps, power_eps):
    """The scalar n-DOF metrics of trace array `tr` (rows x columns; `cols` = column_map(columns))
    as a float vector in NDOF_METRIC_NAMES order (the module docstring defines them). check: the
    controller's passivity check (controllers/base.PASSIVITY_CODES); walls: the environment's walls
    as rows (point, normal) of MAX_DOF values (`wall_geometry`).

    pc_dissipated_energy_J: the integral over the run of what each PC adds to its port's balance,
    summed over axes -- the master's P_m - P_m_obs (alpha |v|^2, B_act |v|^2) and the slave's
    P_s - P_s_obs (r-passivity family, -beta |f|^2) or P_s_obs - P_s (TDPA, whose P_s is the power
    out of the channel: f . (v_sd - v_cmd)), rows with a NaN left out; NaN for a controller without
    observer PCs (check neither "energy" nor "power", or no finite P_m_obs).

    One in-order pass over the rows after the contact prefix count (the one allocation, as in
    metric_vector); every sum runs in row order, so compiled and interpreted are bit-identical.
    """
    out = np.full(N_NDOF_METRICS, math.nan)
    n = tr.shape[0]
    out[M_DIVERGED] = 1.0 if diverged else 0.0
    if n == 0:
        return out
    nd = cols[Q_XM, 1]
    thr = contact_threshold
    g = int(round(guard_s / dt))
    contact = np.empty(n + 1, dtype=np.int64)  # contact[i]: contact rows before row i
    contact[0] = 0
    for i in range(n):
        contact[i + 1] = contact[i] + (1 if _norm_row(tr[i], cols, Q_FE) > thr else 0)
    c_xm, c_xs, c_fh, c_fe = cols[Q_XM, 0], cols[Q_XS, 0], cols[Q_FH, 0], cols[Q_FE, 0]
    c_ffb, c_fs, c_t2 = cols[Q_FFB, 0], cols[Q_FS, 0], cols[Q_T2, 0]
    n_walls = walls.shape[0]
    s2 = 0.0
    emax = -1.0
    e_last = 0.0
    peak = -1.0
    peak_rate = -1.0
    peak_rate_free = -1.0
    s_ft = 0.0
    n_ft = 0
    em_min = math.inf
    em_any = False
    es_min = math.inf
    es_any = False
    viol = 0
    e_op = 0.0
    e_op_min = 0.0
    e_act = 0.0
    e_ch = 0.0
    e_ch_min = 0.0
    ch_finite = True
    pc_obs = check == CHECK_ENERGY or check == CHECK_POWER
    pc_obs_seen = False
    e_pc = 0.0
    s_ang = 0.0
    n_ang = 0
    onsets = 0
    was_contact = False
    free_next = contact[min(n, g + 1)] == 0  # row 0
    for i in range(n):
        row = tr[i]
        in_contact = contact[i + 1] > contact[i]
        free = free_next
        if i + 1 < n:
            free_next = contact[min(n, i + g + 2)] - contact[max(0, i + 1 - g)] == 0
        else:
            free_next = False
        # position error |x_m - x_s|
        d = row[c_xm] - row[c_xs]
        s = d * d
        for k in range(1, nd):
            d = row[c_xm + k] - row[c_xs + k]
            s += d * d
        e = math.sqrt(s)
        s2 += e * e
        if e > emax:
            emax = e
        e_last = e
        f_norm = _norm_row(row, cols, Q_FFB)
        if free and f_norm > peak:
            peak = f_norm
        if i + 1 < n:
            nxt = tr[i + 1]
            d = nxt[c_ffb] - row[c_ffb]
            s = d * d
            for k in range(1, nd):
                d = nxt[c_ffb + k] - row[c_ffb + k]
                s += d * d
            rate = math.sqrt(s) / dt
            if rate > peak_rate:
                peak_rate = rate
            if free and free_next and rate > peak_rate_free:
                peak_rate_free = rate
            # operator and actuator energies over [t_i, t_i+1] (dot products, axis order)
            dxm = nxt[c_xm] - row[c_xm]
            p_op = row[c_fh] * dxm
            w_act = -row[c_ffb] * dxm
            w_s = row[c_fs] * (nxt[c_xs] - row[c_xs])
            for k in range(1, nd):
                dxm = nxt[c_xm + k] - row[c_xm + k]
                p_op += row[c_fh + k] * dxm
                w_act += -row[c_ffb + k] * dxm
                w_s += row[c_fs + k] * (nxt[c_xs + k] - row[c_xs + k])
            e_op += p_op
            if e_op < e_op_min:
                e_op_min = e_op
            e_act += w_act + w_s
        # force tracking against f_e at the send row of the force packet in use
        t2 = row[c_t2]
        if t2 == t2:
            j = int(round((row[cols[Q_T, 0]] - t2) / dt))
            j = min(max(j, 0), n - 1)
            if contact[j + 1] > contact[j]:
                ref = tr[j]
                d = row[c_ffb] - ref[c_fe]
                s = d * d
                for k in range(1, nd):
                    d = row[c_ffb + k] - ref[c_fe + k]
                    s += d * d
                s_ft += s
                n_ft += 1
        # port energies (summed over the axes of a per-axis controller)
        em = _sum_row(row, cols, Q_EM)
        es = _sum_row(row, cols, Q_ES)
        if em == em:
            if math.isfinite(em):
                em_any = True
            if em < em_min:
                em_min = em
        if es == es:
            if math.isfinite(es):
                es_any = True
            if es < es_min:
                es_min = es
        # passivity check: fails on any axis or port
        bad = False
        if check == CHECK_ENERGY:
            for q in (Q_EM, Q_ES):
                for k in range(cols[q, 1]):
                    if row[cols[q, 0] + k] < -energy_eps:
                        bad = True
        elif check == CHECK_POWER:
            for q in (Q_PM, Q_PS):
                for k in range(cols[q, 1]):
                    if row[cols[q, 0] + k] < -power_eps:
                        bad = True
        elif check == CHECK_CHANNEL_ENERGY:
            for k in range(cols[Q_EM, 1]):
                if row[cols[Q_EM, 0] + k] - row[cols[Q_ES, 0] + k] < -energy_eps:
                    bad = True
        if bad:
            viol += 1
        # channel energy E_ch(i + 1) = sum_{r <= i} (P_ch_m - P_ch_s) dt, for i < n - 1
        p_ch = _sum_row(row, cols, Q_PCH_M) - _sum_row(row, cols, Q_PCH_S)
        if not math.isfinite(p_ch):
            ch_finite = False
        if i + 1 < n:
            e_ch += p_ch
            if e_ch * dt < e_ch_min:
                e_ch_min = e_ch * dt
        # energy dissipated by the PCs
        if pc_obs:
            pm_obs = _sum_row(row, cols, Q_PM_OBS)
            if row[cols[Q_PM_OBS, 0]] == row[cols[Q_PM_OBS, 0]] and math.isfinite(row[cols[Q_PM_OBS, 0]]):
                pc_obs_seen = True
            slave = _sum_row(row, cols, Q_PS) - _sum_row(row, cols, Q_PS_OBS)
            if check == CHECK_ENERGY:
                slave = -slave
            w = (_sum_row(row, cols, Q_PM) - pm_obs) + slave
            if w == w:
                e_pc += w
        # felt-force direction against the normal of the wall in contact
        if in_contact and n_walls > 0 and f_norm != 0.0:
            wall = -1
            for w_i in range(n_walls):
                pen = walls[w_i, 1, 0] * (row[c_xs] - walls[w_i, 0, 0])
                for k in range(1, nd):
                    pen += walls[w_i, 1, k] * (row[c_xs + k] - walls[w_i, 0, k])
                if pen > 0.0:
                    wall = w_i
            if wall >= 0:
                c = row[c_ffb] * walls[wall, 1, 0]
                for k in range(1, nd):
                    c += row[c_ffb + k] * walls[wall, 1, k]
                c = min(max(c / f_norm, -1.0), 1.0)
                s_ang += math.degrees(math.acos(c))
                n_ang += 1
        if in_contact and not was_contact:
            onsets += 1
        was_contact = in_contact
    out[0] = math.sqrt(s2 / n)
    out[1] = e_last
    out[2] = emax
    if n_ft > 0:
        out[3] = math.sqrt(s_ft / n_ft)
    if peak >= 0.0:
        out[4] = peak
    if peak_rate >= 0.0:
        out[5] = peak_rate
    if peak_rate_free >= 0.0:
        out[6] = peak_rate_free
    if em_any:
        out[7] = em_min
    if es_any:
        out[8] = es_min
    out[M_PASSIVITY] = -1 if check == CHECK_NONE else viol
    out[10] = _sum_row(tr[n - 1], cols, Q_EBACT)
    out[12] = tr[n - 1, cols[Q_T, 0]] + dt if diverged else math.nan
    # 13-15: the one-axis metrics (chatter, total variation, high-pass): per axis only, NaN here
    if n > 1 and math.isfinite(e_op):
        out[16] = e_op_min
    if n > 1:
        out[17] = e_act
    out[18] = onsets
    if ch_finite:
        out[19] = e_ch_min if n > 1 else 0.0
    if n_ang > 0:
        out[N_METRICS] = s_ang / n_ang
    if pc_obs and pc_obs_seen:
        out[N_METRICS + 1] = e_pc * dt
    return out


_COMPILED = {}


def compiled_ndof_metric_vector():
    """ndof_metric_vector compiled (once per process, cached on disk): what the batch kernel inlines."""
    if "ndof" not in _COMPILED:
        from numba import njit

        from ..core.jitcache import configure_cache

        configure_cache()
        _COMPILED["ndof"] = njit(cache=True, nogil=True)(ndof_metric_vector)
    return _COMPILED["ndof"]


def wall_geometry(sc) -> np.ndarray:
    """(walls, 2, MAX_DOF): each wall's point [m] and unit normal (scenario.config.Wall.geometry),
    zero beyond the scenario's axes: the walls argument of ndof_metric_vector."""
    nd = sc.simulation.dof
    walls = sc.environment.walls
    out = np.zeros((len(walls), 2, L.MAX_DOF))
    for i, w in enumerate(walls):
        point, normal = w.geometry(nd)
        out[i, 0, :nd] = point
        out[i, 1, :nd] = normal
    return out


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


def ndof_metrics_from_vector(vec) -> dict:
    """The JSON-ready dict of an n-DOF metric vector (NDOF_METRIC_NAMES order): null where a
    metric does not apply."""
    d = metrics_from_vector(vec[:N_METRICS])
    for name, v in zip(NDOF_EXTRA_METRICS, vec[N_METRICS:]):
        v = float(v)
        d[name] = v if math.isfinite(v) else None
    return d


def trace_ndof_metric_vector(trace, compiled: bool = True) -> np.ndarray:
    """The n-DOF metric vector of a Trace: what the batch kernel computes per n-DOF run.
    compiled=False runs the same function interpreted (the tests compare the two)."""
    sc = trace.scenario
    m = sc.metrics
    fn = compiled_ndof_metric_vector() if compiled else ndof_metric_vector
    return fn(np.ascontiguousarray(trace.array), column_map(tuple(trace.columns)), bool(trace.diverged),
              trace.controller_info.passivity_code, sc.simulation.dt_s, wall_geometry(sc), m.contact_threshold_N,
              m.free_motion_guard_s, m.energy_eps_J, m.power_eps_W)


def ndof_metrics(trace) -> dict:
    """The metrics dict of an n-DOF trace (module docstring), with `per_axis`: one 1-DOF metrics
    dict per axis."""
    sc = trace.scenario
    m = sc.metrics
    dt = sc.simulation.dt_s
    ctrl = trace.controller_info
    per_axis = [metrics_from_vector(metric_vector(np.ascontiguousarray(axis_array(trace, i)), trace.diverged,
                                                  ctrl.passivity_code, dt, m.contact_threshold_N,
                                                  m.free_motion_guard_s, m.energy_eps_J, m.power_eps_W,
                                                  m.chatter_threshold_N, m.hf_cutoff_hz))
                for i in range(sc.simulation.dof)]
    return {**ndof_metrics_from_vector(trace_ndof_metric_vector(trace)), "per_axis": per_axis}
