"""proposed's adaptive damping, ζ (eq 30) × K_pr (eq 25): contact bounces against free-motion force.

A smaller ζ damps the master harder for the same observer deficit (B_act = -P_m^o/ζ): it steadies
the contact but raises the force felt in free motion, the quantity Claim 1 compares with power-pc.
`zeta_kpr_map` runs proposed on `paper-simulation` over a grid and reports, per point, the contact
onsets (the operator makes 3 contacts; more is bouncing) and the free-motion force ratio
power-pc/proposed at the same K_pr (Claim 1 asks >= 5); `pareto` picks the points no other point
beats on both, so a user can choose ζ knowingly (results.md, "Choosing ζ").
"""

from __future__ import annotations

import warnings

from ..analysis.metrics import metrics
from ..engine.simulate import simulate
from ..scenario.loader import load_scenario

ZETAS = (1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2)
KPRS = (16.0, 24.0, 32.0, 48.0)


def zeta_kpr_map(zetas=ZETAS, kprs=KPRS, preset: str = "paper-simulation") -> list[dict]:
    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for kpr in kprs:
            ref = metrics(simulate(load_scenario(preset, [f"gains.k_pr_Ns_per_m={kpr!r}"]), "power-pc"))
            for z in zetas:
                sc = load_scenario(preset, [f"gains.k_pr_Ns_per_m={kpr!r}", f"gains.zeta_m2_per_s2={z!r}"])
                m = metrics(simulate(sc, "proposed"))
                rows.append({"zeta_m2_per_s2": z, "k_pr_Ns_per_m": kpr, "contact_onsets": m["contact_onsets"],
                             "peak_free_feedback_N": m["peak_free_motion_feedback_N"],
                             "force_ratio": ref["peak_free_motion_feedback_N"] / m["peak_free_motion_feedback_N"],
                             "rms_position_error_m": m["rms_position_error_m"], "diverged": m["diverged"]})
    return rows


def pareto(rows) -> list[dict]:
    """Rows not dominated: no other row has fewer (or equal) onsets and a higher (or equal) force
    ratio with at least one strictly better. Diverged runs are excluded."""
    ok = [r for r in rows if not r["diverged"]]

    def beats(a, b):
        return (a["contact_onsets"] <= b["contact_onsets"] and a["force_ratio"] >= b["force_ratio"]
                and (a["contact_onsets"] < b["contact_onsets"] or a["force_ratio"] > b["force_ratio"]))

    front = [r for r in ok if not any(beats(o, r) for o in ok)]
    return sorted(front, key=lambda r: r["contact_onsets"])
