"""Cross-check of the MuJoCo slave against the analytic wall (docs/plants.md).

The `wall-contact` scenario is run twice per controller: with its analytic Kelvin-Voigt wall
(blocks/environment.py, the compiled engine) and with the shipped MJCF model `slide-wall`, whose
wall's solref/solimp are matched to it (plants/mujoco.kelvin_voigt_solref), on the MuJoCo slave
(plants/mujoco.py, engine/objects.py). Same controller code, same master, same channel; what
differs is the slave's physics engine (MuJoCo's semi-implicit Euler and soft contact vs backward
Euler with an implicit wall) and its force sensor (a MuJoCo force sensor vs the analytic wall force).

Criteria (issue "Real plants"): every contact onset agrees within 2 ms (onsets as the metrics count
them: |f_e| above metrics.contact_threshold_N after a row below it, analysis/metrics.py), and the
rms difference of f_e is below 5 % of its peak. A contact of one run without a partner in the
other is listed with its peak force; `holds` requires none, `holds_above_grazing` only none whose
peak exceeds GRAZING of the run's peak.
"""

from __future__ import annotations

import numpy as np

from ..controllers import CONTROLLERS
from ..engine.simulate import simulate
from ..scenario import config as cfg
from ..scenario.loader import load_scenario

ONSET_TOLERANCE_S = 0.002
RMS_TOLERANCE = 0.05  # of the analytic run's peak |f_e|
# The settings of the check, the same on both plants: rendering, control rate, physics sub-steps.
# (Sampled rendering at 1 kHz diverges on wall-contact for every controller on the analytic plant.)
SETTINGS = {
    "ideal-servo, 1 kHz, 10 physics sub-steps (0.1 ms)":
        ("control.rendering=ideal-servo", "simulation.physics_substeps=10"),
    "sampled, 5 kHz, 2 physics sub-steps (0.1 ms)":
        ("control.rendering=sampled", "simulation.dt_s=0.0002", "simulation.physics_substeps=2"),
}


def mujoco_twin(sc: cfg.Scenario, model: str = "slide-wall") -> cfg.Scenario:
    """The scenario with its analytic walls replaced by the MuJoCo model `model`."""
    env = cfg.Environment(kind="mujoco", mujoco=cfg.MujocoModel(model=model))
    return sc.model_copy(update={"environment": env, "name": f"{sc.name} (MuJoCo {model})"})


def contacts(f_e: np.ndarray, threshold: float) -> list[tuple[int, float]]:
    """(onset row, peak |f_e| [N]) of every contact: onsets are the rows where |f_e| exceeds
    threshold and did not in the row before, as analysis/metrics.py counts them."""
    above = np.abs(f_e) > threshold
    starts = np.flatnonzero(above & ~np.concatenate(([False], above[:-1])))
    ends = np.flatnonzero(above & ~np.concatenate((above[1:], [False]))) + 1
    return [(int(a), float(np.max(np.abs(f_e[a:b])))) for a, b in zip(starts, ends)]


def match_onsets(a: list[tuple[int, float]], b: list[tuple[int, float]], tol_rows: int):
    """Pairs of onsets (rows) of a and b within tol_rows of each other (each used once, in time
    order), and the contacts of a and of b left without a partner."""
    pairs, left_a, j = [], [], 0
    used = set()
    for row, peak in a:
        k = next((i for i in range(j, len(b)) if i not in used and abs(b[i][0] - row) <= tol_rows), None)
        if k is None:
            left_a.append((row, peak))
        else:
            pairs.append((row, b[k][0]))
            used.add(k)
            j = k + 1
    left_b = [c for i, c in enumerate(b) if i not in used]
    return pairs, left_a, left_b


# A contact whose peak force is below this fraction of the run's peak is "grazing": reported,
# and left out of the second verdict (a one-row touch at the 1 mN threshold is a threshold event).
GRAZING = 0.01


def compare_runs(analytic, mujoco, dt: float, threshold: float) -> dict:
    """The cross-check numbers of one controller."""
    fa, fm = analytic["f_e"], mujoco["f_e"]
    n = min(len(fa), len(fm))
    ca, cm = contacts(fa[:n], threshold), contacts(fm[:n], threshold)
    pairs, left_a, left_m = match_onsets(ca, cm, int(round(ONSET_TOLERANCE_S / dt)))
    worst = max((abs(x - y) * dt for x, y in pairs), default=0.0)
    peak = float(np.max(np.abs(fa[:n]))) if n else 0.0
    rms = float(np.sqrt(np.mean((fa[:n] - fm[:n]) ** 2))) if n else float("nan")
    rel = rms / peak if peak > 0 else float("nan")
    unmatched = left_a + left_m
    ok_rms = rel < RMS_TOLERANCE and not (analytic.diverged or mujoco.diverged)
    return {
        "onsets_analytic": len(ca), "onsets_mujoco": len(cm), "onsets_matched": len(pairs),
        "max_onset_difference_s": float(worst),
        "unmatched": [{"run": "analytic" if c in left_a else "mujoco", "t_s": c[0] * dt, "peak_f_e_N": c[1]}
                      for c in unmatched],
        "peak_f_e_N": peak, "rms_f_e_difference_N": rms, "rms_over_peak": rel,
        "diverged": bool(analytic.diverged or mujoco.diverged),
        "diverged_analytic": bool(analytic.diverged), "diverged_mujoco": bool(mujoco.diverged),
        "holds": bool(ok_rms and not unmatched),
        "holds_above_grazing": bool(ok_rms and all(c[1] < GRAZING * peak for c in unmatched)),
    }


def crosscheck_all(controllers: list[str] | None = None) -> dict[str, dict[str, dict]]:
    """{settings label: crosscheck(...)} for every entry of SETTINGS."""
    return {label: crosscheck(controllers, settings=s) for label, s in SETTINGS.items()}


def crosscheck(controllers: list[str] | None = None, duration_s: float | None = None,
               settings: tuple[str, ...] = SETTINGS["ideal-servo, 1 kHz, 10 physics sub-steps (0.1 ms)"]) -> dict[str, dict]:
    """Run the cross-check; {controller: compare_runs(...)} for the teleoperation controllers."""
    names = controllers or [c.name for c in CONTROLLERS.values() if not c.local]
    overrides = list(settings) + ([f"simulation.duration_s={duration_s!r}"] if duration_s else [])
    sc = load_scenario("wall-contact", overrides)
    twin = mujoco_twin(sc)
    out = {}
    for name in names:
        a = simulate(sc, name, engine="compiled")
        m = simulate(twin, name, engine="compiled")
        out[name] = compare_runs(a, m, sc.simulation.dt_s, sc.metrics.contact_threshold_N)
    return out


def doc_section(all_results: dict[str, dict[str, dict]]) -> str:
    """The generated section of docs/plants.md: one table per settings."""
    return "".join(f"**{label}**\n\n{table(res)}\n" for label, res in all_results.items())


def table(results: dict[str, dict]) -> str:
    """One Markdown table of docs/plants.md."""
    lines = ["| controller | contacts analytic / MuJoCo / matched | max onset difference [ms] | unmatched contacts | "
             "peak f_e [N] | rms f_e difference | holds | holds, grazing contacts aside |",
             "|---|---|---|---|---|---|---|---|"]
    for name, r in results.items():
        if r["diverged"]:
            lines.append(f"| {name} | diverged: analytic {'yes' if r['diverged_analytic'] else 'no'}, MuJoCo "
                         f"{'yes' if r['diverged_mujoco'] else 'no'} | | | | | no | no |")
            continue
        left = ", ".join(f"{u['run']} at {u['t_s']:.3f} s (peak {u['peak_f_e_N'] * 1e3:.1f} mN)" for u in r["unmatched"]) or "none"
        lines.append(f"| {name} | {r['onsets_analytic']} / {r['onsets_mujoco']} / {r['onsets_matched']} | "
                     f"{r['max_onset_difference_s'] * 1e3:.1f} | {left} | {r['peak_f_e_N']:.3f} | "
                     f"{r['rms_f_e_difference_N'] * 1e3:.2f} mN ({r['rms_over_peak'] * 100:.2f} % of peak) | "
                     f"{'yes' if r['holds'] else 'no'} | {'yes' if r['holds_above_grazing'] else 'no'} |")
    return "\n".join(lines) + "\n"
