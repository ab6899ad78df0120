"""Cross-check of the 3-DOF Cartesian MuJoCo slave against the analytic oblique wall (docs/plants.md).

`oblique-wall-200ms` (3 axes, the wall's normal 30 deg off x in the x-y plane, 2000 N/m, 2 N s/m,
5 kHz sampled control, 2 physics sub-steps) is run twice per controller and passivity mode: with
its analytic wall (blocks/environment.py, the compiled engine) and with the shipped MJCF model
`cartesian3-oblique` on the Cartesian MuJoCo slave (plants/mujoco_cartesian.py, engine/objects.py),
whose plane's solref/solimp are matched to it (plants/mujoco.kelvin_voigt_solref). Same controller
code, master and channel; what differs is the slave's physics (MuJoCo's semi-implicit Euler and soft
contact vs backward Euler with the wall implicit in the coupled 3 x 3 step) and its force sensor.

Per run: contacts on |f_e| (the metrics' contact threshold; onsets matched within 2 ms as in the
1-DOF check, paper/plant_check.py), the rms difference of |f_e| over the run as a fraction of the
analytic run's peak |f_e|, the largest angle between f_e and the wall normal over the contact rows
of each run, and the felt-force direction error of the metrics (analysis/metrics.py) on both plants.
"""

from __future__ import annotations

import math

import numpy as np

from ..engine.simulate import simulate
from ..scenario import config as cfg
from ..scenario.loader import load_scenario
from ..trace.trace import Trace
from .plant_check import GRAZING, ONSET_TOLERANCE_S, RMS_TOLERANCE, contacts, match_onsets

SCENARIO = "oblique-wall-200ms"
MODEL = "cartesian3-oblique"
DIRECTION_TOLERANCE_DEG = 1.0
# (controller, passivity mode); None: the controller has no observer/PC, the mode does not apply.
# The doc's table (and its slow test, ~1 min of CPU) holds these; crosscheck(ALL_RUNS) adds wave,
# r-passivity and power-pc.
RUNS = (("direct", None), ("tdpa", "per-axis"), ("tdpa", "vector"), ("proposed", "per-axis"), ("proposed", "vector"))
ALL_RUNS = (("direct", None), ("wave", None), ("r-passivity", None), ("tdpa", "per-axis"), ("tdpa", "vector"),
            ("power-pc", "per-axis"), ("power-pc", "vector"), ("proposed", "per-axis"), ("proposed", "vector"))


def mujoco_twin(sc: cfg.Scenario, model: str = MODEL) -> cfg.Scenario:
    """The n-DOF scenario with its analytic walls replaced by the MuJoCo model `model`'s first axes."""
    nd = sc.simulation.dof
    env = cfg.Environment(kind="mujoco", mujoco=cfg.MujocoModel(model=model, joints=["x", "y", "z"][:nd]))
    return sc.model_copy(update={"environment": env, "name": f"{sc.name} (MuJoCo {model})"})


def direction_error_deg(f_e: np.ndarray, normal: np.ndarray, threshold: float) -> float:
    """The largest angle [deg] between f_e (rows x axes) and the unit normal over the rows with
    |f_e| > threshold (0 if there are none): atan2(|f_e across n|, f_e . n), accurate near 0 (arccos
    of the cosine would resolve no better than ~1e-6 deg)."""
    rows = np.linalg.norm(f_e, axis=1) > threshold
    if not rows.any():
        return 0.0
    f = f_e[rows]
    along = f @ normal
    across = np.linalg.norm(f - along[:, None] * normal[None, :], axis=1)
    return float(np.degrees(np.arctan2(across, along)).max())


def force_vectors(trace, nd: int) -> np.ndarray:
    return np.stack([trace[f"f_e.{i}"] for i in range(nd)], axis=1)


def compare_runs(analytic, mujoco, normal: np.ndarray, dt: float, threshold: float) -> dict:
    """The cross-check numbers of one controller and mode."""
    from ..analysis.metrics import metrics

    nd = len(normal)
    fa, fm = force_vectors(analytic, nd), force_vectors(mujoco, nd)
    n = min(len(fa), len(fm))
    na, nm = np.linalg.norm(fa[:n], axis=1), np.linalg.norm(fm[:n], axis=1)
    ca, cm = contacts(na, threshold), contacts(nm, threshold)
    pairs, left_a, left_m = match_onsets(ca, cm, int(round(ONSET_TOLERANCE_S / dt)))
    peak = float(na.max()) if n else 0.0
    rms = float(np.sqrt(np.mean((na - nm) ** 2))) if n else math.nan
    rel = rms / peak if peak > 0 else math.nan
    unmatched = left_a + left_m
    diverged = bool(analytic.diverged or mujoco.diverged)
    ok_rms = rel < RMS_TOLERANCE and not diverged
    dir_a = direction_error_deg(fa[:n], normal, threshold)
    dir_m = direction_error_deg(fm[:n], normal, threshold)
    ok_dir = max(dir_a, dir_m) < DIRECTION_TOLERANCE_DEG
    felt_a = metrics(analytic).get("contact_force_direction_error_deg")
    # the metric finds the wall in contact in environment.walls; the MuJoCo scenario keeps its plane
    # in the MJCF, so its trace is judged with the analytic scenario's wall (the same plane)
    judged = Trace(array=mujoco.array, scenario=analytic.scenario, controller=mujoco.controller,
                   diverged=mujoco.diverged, columns=mujoco.columns)
    felt_m = metrics(judged).get("contact_force_direction_error_deg")
    return {
        "onsets_analytic": len(ca), "onsets_mujoco": len(cm), "onsets_matched": len(pairs),
        "max_onset_difference_s": float(max((abs(x - y) * dt for x, y in pairs), default=0.0)),
        "unmatched": [{"run": "analytic" if c in left_a else "mujoco", "t_s": c[0] * dt, "peak_f_e_N": c[1]}
                      for c in unmatched],
        "peak_f_e_N": peak, "rms_f_e_difference_N": rms, "rms_over_peak": rel,
        "direction_error_analytic_deg": dir_a, "direction_error_mujoco_deg": dir_m,
        "felt_direction_error_analytic_deg": felt_a, "felt_direction_error_mujoco_deg": felt_m,
        "diverged": diverged, "diverged_analytic": bool(analytic.diverged), "diverged_mujoco": bool(mujoco.diverged),
        "holds": bool(ok_rms and ok_dir and not unmatched),
        "holds_above_grazing": bool(ok_rms and ok_dir and all(c[1] < GRAZING * peak for c in unmatched)),
    }


def run_label(controller: str, mode: str | None) -> str:
    return controller if mode is None else f"{controller} ({mode})"


def crosscheck(runs=RUNS, duration_s: float | None = None) -> dict[str, dict]:
    """Run the cross-check; {run_label: compare_runs(...)}."""
    overrides = [f"simulation.duration_s={duration_s!r}"] if duration_s else []
    base = load_scenario(SCENARIO, overrides)
    _, normal = base.environment.walls[0].geometry(base.simulation.dof)
    out = {}
    for controller, mode in runs:
        sc = base.with_({"passivity.mode": mode}) if mode else base
        a = simulate(sc, controller, engine="compiled")
        m = simulate(mujoco_twin(sc), controller, engine="compiled")
        out[run_label(controller, mode)] = compare_runs(a, m, np.asarray(normal), sc.simulation.dt_s,
                                                        sc.metrics.contact_threshold_N)
    return out


def _deg(v) -> str:
    return "–" if v is None or not math.isfinite(v) else f"{v:.3g}"


def doc_section(results: dict[str, dict]) -> str:
    """The generated section of docs/plants.md: one Markdown table."""
    lines = ["| controller | contacts analytic / MuJoCo / matched | max onset difference [ms] | unmatched contacts | "
             "peak \\|f_e\\| [N] | rms \\|f_e\\| difference | f_e off the normal, analytic / MuJoCo [deg] | "
             "felt-force direction error, analytic / MuJoCo [deg] | holds | holds, grazing contacts aside |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in results.items():
        if r["diverged"]:
            lines.append(f"| {name} | diverged: analytic {'yes' if r['diverged_analytic'] else 'no'}, MuJoCo "
                         f"{'yes' if r['diverged_mujoco'] else 'no'} | | | | | | | no | no |")
            continue
        left = ", ".join(f"{u['run']} at {u['t_s']:.3f} s (peak {u['peak_f_e_N'] * 1e3:.1f} mN)"
                         for u in r["unmatched"]) or "none"
        lines.append(f"| {name} | {r['onsets_analytic']} / {r['onsets_mujoco']} / {r['onsets_matched']} | "
                     f"{r['max_onset_difference_s'] * 1e3:.1f} | {left} | {r['peak_f_e_N']:.3f} | "
                     f"{r['rms_f_e_difference_N'] * 1e3:.2f} mN ({r['rms_over_peak'] * 100:.2f} % of peak) | "
                     f"{r['direction_error_analytic_deg']:.1g} / {r['direction_error_mujoco_deg']:.1g} | "
                     f"{_deg(r['felt_direction_error_analytic_deg'])} / {_deg(r['felt_direction_error_mujoco_deg'])} | "
                     f"{'yes' if r['holds'] else 'no'} | {'yes' if r['holds_above_grazing'] else 'no'} |")
    return "\n".join(lines) + "\n"
