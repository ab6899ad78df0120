"""The n-DOF comparison of docs/ndof.md: per-axis vs vector passivity on an oblique wall.

`oblique-wall-200ms` with the wall's normal at 30 and at 45 degrees to the x axis (in the x-y
plane), tdpa and proposed, each in passivity.mode "per-axis" and "vector": the table's metrics
(analysis/metrics.py (ndof_metrics)) and the rotation deviation of each mode (the same scenario rotated by a
fixed rotation: max |R x_m - x_m'| over the peak |x_m|). scripts/make_ndof_doc.py writes the
section of docs/ndof.md; tests/test_ndof.py checks that it is current.
"""

from __future__ import annotations

import math

import numpy as np

ANGLES_DEG = (30.0, 45.0)
CONTROLLERS = ("tdpa", "proposed")
MODES = ("per-axis", "vector")
DURATION_S = 10.0
ROTATION = (0.3, -0.7, 1.1)  # z-y-x angles [rad] of the rotation of the invariance check

COLUMNS = (
    ("peak_free_motion_feedback_N", "peak free-motion felt force [N]", 1.0, 3),
    ("contact_force_direction_error_deg", "felt-force direction error in contact [deg]", 1.0, 3),
    ("passivity_violations", "passivity violations [rows]", None, 0),
    ("pc_dissipated_energy_J", "energy dissipated by the PCs [mJ]", 1e3, 3),
    ("final_position_error_m", "final position error [mm]", 1e3, 3),
    ("rms_position_error_m", "rms position error [mm]", 1e3, 3),
    ("contact_onsets", "contact onsets", None, 0),
)


def scenario_at(angle_deg: float, mode: str):
    from ..scenario.loader import load_scenario

    a = math.radians(angle_deg)
    return load_scenario("oblique-wall-200ms", [f"simulation.duration_s={DURATION_S:g}"]).with_({
        "environment.walls.0.normal": [math.cos(a), math.sin(a), 0.0], "passivity.mode": mode})


def rotation_matrix(angles=ROTATION) -> np.ndarray:
    a, b, c = angles
    rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    rx = np.array([[1, 0, 0], [0, math.cos(c), -math.sin(c)], [0, math.sin(c), math.cos(c)]])
    return rz @ ry @ rx


def rotated(sc, R: np.ndarray):
    """Scenario sc (3-DOF) with its operator direction and walls rotated by R."""
    changes = {"operator.direction": list(R @ np.asarray(sc.operator.unit_direction(3)))}
    for i, w in enumerate(sc.environment.walls):
        point, normal = w.geometry(3)
        changes[f"environment.walls.{i}.normal"] = list(R @ np.asarray(normal))
        changes[f"environment.walls.{i}.point_m"] = list(R @ np.asarray(point))
    return sc.with_(changes)


def rotation_deviation(trace, rotated_trace, R) -> float:
    """max |R x_m - x_m'| / max |x_m| of a run and the run of its rotated scenario."""
    from ..analysis.metrics import vector

    xa, xb = vector(trace, "x_m"), vector(rotated_trace, "x_m")
    n = min(len(xa), len(xb))
    return float(np.max(np.abs(xa[:n] @ R.T - xb[:n])) / np.max(np.abs(xa)))


def run_study() -> dict:
    """{angle: {controller: {mode: metrics + rotation_deviation}}} (10 s runs, compiled engine)."""
    from ..analysis.metrics import metrics
    from ..engine.simulate import simulate

    R = rotation_matrix()
    out: dict = {}
    for angle in ANGLES_DEG:
        out[angle] = {}
        for c in CONTROLLERS:
            out[angle][c] = {}
            for mode in MODES:
                sc = scenario_at(angle, mode)
                tr = simulate(sc, c)
                m = metrics(tr)
                m["rotation_deviation"] = rotation_deviation(tr, simulate(rotated(sc, R), c), R)
                out[angle][c][mode] = m
    return out


def _fmt(v, scale, digits) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if scale is None:
        return str(int(v))
    return f"{v * scale:.{digits}g}"


def doc_section(results: dict) -> str:
    """The Markdown of the measured table (docs/ndof.md's generated section)."""
    head = "| wall normal | controller | mode | " + " | ".join(lab for _, lab, _, _ in COLUMNS) + \
        " | rotation deviation |\n"
    head += "|" + "---|" * (4 + len(COLUMNS)) + "\n"
    rows = []
    for angle, by_c in results.items():
        for c, by_mode in by_c.items():
            for mode, m in by_mode.items():
                cells = [_fmt(m.get(k), s, d) for k, _, s, d in COLUMNS]
                rows.append(f"| {angle:g} deg | {c} | {mode} | " + " | ".join(cells) +
                            f" | {m['rotation_deviation']:.2g} |\n")
    return head + "".join(rows)
