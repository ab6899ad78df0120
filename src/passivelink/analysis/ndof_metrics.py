"""Metrics of an n-DOF trace (simulation.dof > 1): vector norms, plus the 1-DOF metrics per axis.

The keys are those of analysis/metrics.py (docs/metrics.md), computed on vectors:
- position errors: |x_m - x_s| (Euclidean norm);
- contact: |f_e| > metrics.contact_threshold_N; free motion, contact_onsets as in 1-DOF on that norm;
- peak_free_motion_feedback_N: max |f_fb| (norm) over free motion; the feedback rates: max
  |f_fb(t + dt) - f_fb(t)| / dt;
- energies: the port's energy is the sum over axes (per-axis mode) or the port's own scalar
  (vector mode); operator_energy_min_J, actuator_net_energy_J, channel_energy_min_J with dot
  products (f . dx);
- passivity_violations: rows where the controller's passivity check fails on any axis or port;
- force_tracking_rmse_N: RMS of |f_fb(t) - f_e(t - T2(t))| over aligned contact rows.
The chatter, total-variation and high-pass metrics are defined on one axis: they are reported per
axis only (`per_axis`, the 1-DOF metric_vector on each axis's columns), and null at the top.
`contact_force_direction_error_deg` (n-DOF only): the mean angle between the felt force f_fb (signed
like f_e) and the normal of the wall in contact, over the contact rows: 0 for a transparent
rendering of a frictionless wall, whose force is along its normal.
"""

from __future__ import annotations

import math

import numpy as np

from ..core import layout as L
from .metrics import METRIC_NAMES, metric_vector, metrics_from_vector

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
