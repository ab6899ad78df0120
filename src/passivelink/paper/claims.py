"""The five claims of the paper, each measured by running the presets.

Every function runs what it reports (no stored numbers); tests/test_claims.py asserts on the same
functions and docs/results.md is written from them by `passivelink reproduce`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from ..analysis.metrics import metrics
from ..controllers import controller_names
from ..engine.simulate import simulate
from ..scenario.loader import load_scenario

ALL = tuple(controller_names(teleoperation_only=True))  # every registered teleoperation controller
# A run counts as unstable when it diverges or its master-slave error leaves the workspace.
WORKSPACE_ERROR_M = 0.05


def _run(sc, controller):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tr = simulate(sc, controller)
    return tr, metrics(tr)


@dataclass
class Claim:
    number: int
    title: str
    statement: str
    holds: bool
    numbers: dict = field(default_factory=dict)
    note: str = ""


def spikes(scenario="paper-simulation", overrides=()) -> Claim:
    """Claim 1: power-pc spikes in free motion; proposed's peak force and force rate >= 5x lower."""
    sc = load_scenario(scenario, list(overrides))
    _, a = _run(sc, "power-pc")
    tr_b, b = _run(sc, "proposed")
    pf = (a["peak_free_motion_feedback_N"], b["peak_free_motion_feedback_N"])
    pr = (a["peak_free_motion_feedback_rate_N_per_s"], b["peak_free_motion_feedback_rate_N_per_s"])
    ratio_f = pf[0] / pf[1]
    ratio_r = pr[0] / pr[1]
    return Claim(
        1, "Spikes in free motion",
        "power-pc shows feedback-force spikes in free motion; proposed removes them: the peak "
        "free-motion felt force and the peak force rate are each at least 5x lower.",
        holds=bool(ratio_f >= 5 and ratio_r >= 5),
        numbers={"peak_free_force_power_pc_N": pf[0], "peak_free_force_proposed_N": pf[1],
                 "force_ratio": ratio_f, "peak_free_rate_power_pc_N_per_s": pr[0],
                 "peak_free_rate_proposed_N_per_s": pr[1], "rate_ratio": ratio_r,
                 "peak_free_rate_proposed_received_force_N_per_s": _free_rate_of_received_force(tr_b),
                 # what "spikes" are, measured: chatter (a felt-force step and back), the mean
                 # |df_fb/dt| and the high-pass rms of the felt force, all over free motion
                 **{f"{k}_{c}": m[k] for c, m in (("power_pc", a), ("proposed", b))
                    for k in ("free_motion_chatter_steps", "free_motion_feedback_total_variation_N_per_s",
                              "free_motion_feedback_hf_rms_N")}},
    )


def _free_rate_of_received_force(tr) -> float:
    """Peak free-motion rate of the felt force without the adaptive-damping term B_act v_m'.

    f_fb = f_m + B_act v_m(t+dt) for proposed; this isolates the received slave force f_m, to tell
    whether the force rate comes from the damping law or from the channel.
    """
    sc = tr.scenario
    dt = sc.simulation.dt_s
    f_m = tr["f_fb"][:-1] - tr["B_act"][:-1] * tr["v_m"][1:]
    contact = np.abs(tr["f_e"][:-1]) > sc.metrics.contact_threshold_N
    g = int(round(sc.metrics.free_motion_guard_s / dt))
    cs = np.concatenate([[0], np.cumsum(contact)])
    n = len(f_m)
    idx = np.arange(n)
    free = (cs[np.minimum(n, idx + g + 1)] - cs[np.maximum(0, idx - g)]) == 0
    rate = np.abs(np.diff(f_m)) / dt
    return float(np.max(rate[free[:-1]])) if free[:-1].any() else float("nan")


def hold_phases(x_ref, t, min_s=1.0):
    """(start, end) indices of phases where the operator's reference is still for >= min_s."""
    still = np.abs(np.diff(x_ref, prepend=x_ref[0])) < 1e-12
    out, i, n = [], 0, len(t)
    while i < n:
        if still[i]:
            j = i
            while j < n and still[j]:
                j += 1
            if t[j - 1] - t[i] >= min_s:
                out.append((i, j))
            i = j
        else:
            i += 1
    return out


def settle_time(err, t, start, end, tol):
    """Seconds from `start` until |err| drops below tol and stays there until `end` (inf if never)."""
    above = np.flatnonzero(np.abs(err[start:end]) >= tol)
    if above.size == 0:
        return 0.0
    last = start + above[-1] + 1
    return float(t[last] - t[start]) if last < end else float("inf")


def synchronisation(scenario="drift-60s", overrides=(), tol_m=5e-4, within_s=3.0) -> Claim:
    """Claim 2: with proposed, |x_m - x_s| < 0.5 mm within 3 s of holding still; no growing drift,
    while tdpa drifts clearly more."""
    sc = load_scenario(scenario, list(overrides))
    tr_p, _ = _run(sc, "proposed")
    tr_t, _ = _run(sc, "tdpa")
    t = tr_p.t
    # holds of (about) the settling window or longer; the first sample (start at rest) is not a hold
    phases = [p for p in hold_phases(tr_p["x_ref"], t, min_s=0.9 * within_s) if p[0] > 0]
    e_p = tr_p["x_m"] - tr_p["x_s"]
    e_t = tr_t["x_m"] - tr_t["x_s"]
    settle = [settle_time(e_p, t, s, e, tol_m) for s, e in phases]
    end_p = np.array([abs(e_p[e - 1]) for s, e in phases])
    end_t = np.array([abs(e_t[e - 1]) for s, e in phases])
    half = len(phases) // 2
    growth_p = float(end_p[half:].mean() - end_p[:half].mean())
    growth_t = float(end_t[half:].mean() - end_t[:half].mean())
    holds = bool(max(settle) <= within_s and growth_p <= 1e-4 and end_t.max() >= 5 * end_p.max())
    return Claim(
        2, "Synchronisation",
        "With proposed, when the operator holds still, |x_m - x_s| falls below 0.5 mm within 3 s; "
        "over the 60 s drift scenario there is no growing drift, while tdpa drifts clearly more.",
        holds=holds,
        numbers={"holds": len(phases), "max_settle_time_s": max(settle),
                 "proposed_hold_end_error_max_m": float(end_p.max()),
                 "proposed_drift_growth_m": growth_p,
                 "tdpa_hold_end_error_max_m": float(end_t.max()), "tdpa_drift_growth_m": growth_t,
                 "tdpa_final_error_m": float(abs(e_t[-1])), "proposed_final_error_m": float(abs(e_p[-1]))},
    )


def force_tracking(scenarios=("paper-simulation", "paper-experiment"), overrides=(), limit=0.10) -> Claim:
    """Claim 3: during contact the felt force follows the delay-aligned environment force with an
    RMS error of at most 10 % of the peak contact force."""
    nums = {}
    ok = True
    for name in scenarios:
        sc = load_scenario(name, list(overrides))
        tr, m = _run(sc, "proposed")
        peak = float(np.max(np.abs(tr["f_e"])))
        rel = m["force_tracking_rmse_N"] / peak
        nums[f"{name}_rmse_N"] = m["force_tracking_rmse_N"]
        nums[f"{name}_peak_contact_N"] = peak
        nums[f"{name}_relative"] = rel
        ok &= rel <= limit
    return Claim(3, "Force tracking",
                 "During contact, the operator-felt force follows the environment force (aligned for "
                 "delay) with an RMS error of at most 10 % of the peak contact force.",
                 holds=bool(ok), numbers=nums)


def is_stable(m) -> bool:
    return (not m["diverged"]) and m["max_position_error_m"] < WORKSPACE_ERROR_M


def stability(scenarios=("paper-simulation", "stiff-wall-200ms"), delays=(0.05, 0.1, 0.2, 0.3, 0.5, 0.75, 1.0),
              controllers=ALL, duration_s=30.0) -> Claim:
    """Claim 4: power-pc and proposed stay bounded with constant delays up to 1 s and with random
    50-300 ms delay plus 10 % loss; direct and r-passivity fail for large delays (where?)."""
    table = {}
    for name in scenarios:
        for d in delays:
            sc = load_scenario(name, [f"channel.forward.delay={{kind='constant', value_s={d}}}",
                                      f"channel.backward.delay={{kind='constant', value_s={d}}}",
                                      f"simulation.duration_s={duration_s}"])
            for c in controllers:
                table[(name, f"constant {d:g} s", c)] = is_stable(_run(sc, c)[1])
        rnd = [f"channel.{k}.delay={{kind='uniform', low_s=0.05, high_s=0.3}}" for k in ("forward", "backward")]
        rnd += [f"channel.{k}.loss={{kind='bernoulli', probability=0.1}}" for k in ("forward", "backward")]
        sc = load_scenario(name, rnd + [f"simulation.duration_s={duration_s}"])
        for c in controllers:
            table[(name, "random 50-300 ms + 10 % loss", c)] = is_stable(_run(sc, c)[1])
    protected_ok = all(v for (s, ch, c), v in table.items() if c in ("power-pc", "proposed"))
    first_fail = {}
    for c in ("direct", "r-passivity"):
        for name in scenarios:
            fails = [d for d in delays if not table.get((name, f"constant {d:g} s", c), True)]
            first_fail[f"{c}@{name}"] = min(fails) if fails else None
    unprotected_fail = all(any(first_fail[f"{c}@{n}"] is not None for n in scenarios)
                           for c in ("direct", "r-passivity") if c in controllers)
    return Claim(4, "Stability",
                 "power-pc and proposed stay bounded with constant delays up to 1 s and with random "
                 "delays of 50-300 ms plus 10 % loss; direct and r-passivity without PO/PC diverge for "
                 "large delays.",
                 holds=bool(protected_ok and unprotected_fail),
                 numbers={"table": table, "first_unstable_delay_s": first_fail})


def passivity(scenarios=("paper-simulation", "paper-experiment", "random-delay-loss"), eps_w=1e-9) -> Claim:
    """Claim 5 (on the presets; tests/test_claims.py adds a hypothesis search over random
    scenarios): after the slave PC acts, the slave observer power is >= -eps at every step."""
    nums = {}
    ok = True
    for name in scenarios:
        sc = load_scenario(name)
        for c in ("power-pc", "proposed"):
            tr, _ = _run(sc, c)
            mn = float(np.min(tr["P_s"]))
            finite = bool(np.all(np.isfinite(tr.array[:, [tr.columns.index(k) for k in PHYSICAL]])))
            nums[f"{name}/{c}_min_P_s_W"] = mn
            nums[f"{name}/{c}_all_finite"] = finite
            ok &= mn >= -eps_w and finite
    return Claim(5, "Passivity of the slave port",
                 "After the slave PC acts, the slave observer power is >= -eps at every step; no NaN anywhere.",
                 holds=bool(ok), numbers=nums)


def operator_passivity(scenarios=("paper-simulation", "paper-experiment"), viscosities=(10.0, 1.0, 0.1),
                       eps_j=1e-6) -> Claim:
    """Claim 6 (the paper's title: *passive* teleoperation, judged at the operator's hand): with
    proposed the operator never gets energy back, operator_energy_min_J >= -eps, on the presets
    and with both devices' viscosity lowered to 1 and 0.1 N s/m (Table I: 10)."""
    table = {}
    ok = True
    for visc in viscosities:
        for name in scenarios:
            sc = load_scenario(name, [f"master.viscosity_Ns_per_m={visc}", f"slave.viscosity_Ns_per_m={visc}"])
            for c in ALL:
                _, m = _run(sc, c)
                table[(visc, name, c)] = {"operator_energy_min_J": m["operator_energy_min_J"],
                                          "diverged": m["diverged"]}
                if c == "proposed":
                    ok &= m["operator_energy_min_J"] >= -eps_j and not m["diverged"]
    return Claim(6, "Passivity at the operator's port",
                 "With proposed the operator never gets back more energy than they put in "
                 "(min of the integral of f_h v_m >= -1 uJ), on the presets and with 10x and 100x less "
                 "device viscosity.", holds=bool(ok), numbers={"table": table, "eps_J": eps_j})


# Columns that must be finite in every r-passivity-family run (others are NaN by definition, see
# docs/trace.md: e.g. delay_fwd is NaN for a lost packet).
PHYSICAL = ("x_m", "v_m", "x_s", "v_s", "f_h", "f_e", "f_fb", "f_s", "Tdot1", "Tdot2", "P_m", "P_s",
            "E_m", "E_s", "beta", "r_m", "r_sd", "r_sm", "P_m_obs", "P_s_obs", "E_m_obs", "E_s_obs")
