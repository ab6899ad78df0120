"""Sweep results: one row per finished run, per-controller summary, files in the output folder.

Table columns: run (run number), controller, seed, one column per grid axis (named by its key(s)),
steps (valid trace rows), then every metric of analysis.metrics.METRIC_NAMES (SI units, as in
metrics.json; NaN/null where a metric does not apply). Rows are sorted by run number.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
from rich.markup import escape
from rich.table import Table

from ..analysis.metrics import METRIC_NAMES, applicable, format_metric
from ..core.io import atomic_write, json_safe, write_json, write_parquet
from ..trace.arrow import column_array, numeric_array
from .runner import SweepResult

# Metrics summarised per controller, and how they are shown in the terminal table (label, scale).
SUMMARY_SHOWN = (
    ("rms_position_error_m", "rms e [mm]", 1e3),
    ("final_position_error_m", "drift [mm]", 1e3),
    ("peak_free_motion_feedback_N", "free f_fb [N]", 1.0),
    ("force_tracking_rmse_N", "f rmse [N]", 1.0),
)


def _axis_column(values: list):
    """Numbers stay numbers; a mix with strings becomes strings (Parquet needs one type)."""
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return [float(v) for v in values]
    if all(isinstance(v, bool) for v in values):
        return values
    return [str(v) for v in values]


def result_columns(res: SweepResult) -> dict[str, list | np.ndarray]:
    """Columns of the results table (finished runs only, by run number)."""
    plan = res.plan
    idx = np.nonzero(res.done)[0]
    cols: dict[str, list | np.ndarray] = {
        "run": idx.astype(np.int64),
        "controller": [plan.runs[i][1] for i in idx],
        "seed": np.array([plan.runs[i][2] for i in idx], dtype=np.int64),
    }
    for a, ax in enumerate(plan.axes):
        cols[ax.name] = _axis_column([plan.points[plan.runs[i][0]][0][a] for i in idx])
    cols["steps"] = res.rows[idx].astype(np.int64)
    m = res.metrics[idx]
    for j, name in enumerate(METRIC_NAMES):
        col = m[:, j]
        if name == "diverged":
            cols[name] = col > 0.5
        else:
            cols[name] = applicable(name, col)  # NaN (null in the files) where it does not apply
    return cols


def to_arrow(res: SweepResult):
    # Arrays from their buffers (trace/arrow.py): pa.array would import pandas (~55 MB, 0.25 s)
    cols = result_columns(res)
    arrays = {}
    for k, v in cols.items():
        if k == "passivity_violations":
            v = np.asarray(v)
            arrays[k] = numeric_array(pa, np.nan_to_num(v, nan=-2).astype(np.int64), null=np.isnan(v))
        elif isinstance(v, np.ndarray) and v.dtype == np.float64:
            arrays[k] = numeric_array(pa, v, null=np.isnan(v))  # NaN -> null: "does not apply"
        else:
            arrays[k] = column_array(pa, v)
    return pa.table(arrays)


def _stats(x: np.ndarray) -> dict:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"n": 0, "mean": None, "median": None, "p95": None, "min": None, "max": None}
    return {"n": int(x.size), "mean": float(np.mean(x)), "median": float(np.median(x)),
            "p95": float(np.percentile(x, 95)), "min": float(np.min(x)), "max": float(np.max(x))}


def summary(res: SweepResult) -> dict:
    """Per-controller aggregates over the finished runs (JSON-ready)."""
    plan = res.plan
    out: dict = {
        "scenario": plan.scenario,
        "grid": {ax.name: list(ax.values) for ax in plan.axes},
        "seeds": plan.seeds,
        "runs_planned": plan.n_runs,
        "runs_finished": res.n_done,
        "interrupted": res.interrupted,
        "wall_s": res.wall_s,
        "scenario_steps": res.steps,
        "controllers": {},
    }
    ctrl = np.array([c for _, c, _ in plan.runs])
    for c in plan.controllers:
        sel = res.done & (ctrl == c)
        m = res.metrics[sel]
        div = m[:, METRIC_NAMES.index("diverged")] > 0.5
        entry = {"runs": int(sel.sum()),
                 "diverged_fraction": float(div.mean()) if div.size else None}
        for j, name in enumerate(METRIC_NAMES):
            if name != "diverged":
                entry[name] = _stats(applicable(name, m[:, j]))  # skips runs where it does not apply
        out["controllers"][c] = entry
    return out


def write_results(res: SweepResult, out: Path, head: dict | None = None) -> list[Path]:
    """results.parquet, results.csv, summary.json in `out` (written atomically).

    `head`: keys that lead summary.json (the CLI's schema_version and provenance)."""
    out.mkdir(parents=True, exist_ok=True)
    table = to_arrow(res)
    return [
        write_parquet(out / "results.parquet", table),  # with page checksums
        atomic_write(out / "results.csv", lambda p: pacsv.write_csv(table, p)),
        write_json(out / "summary.json", json_safe({**(head or {}), **summary(res)})),
    ]


def summary_table(res: SweepResult):
    """Rich table: one row per controller."""
    s = summary(res)
    title = (f"{s['scenario']}: {s['runs_finished']}/{s['runs_planned']} runs "
             "(medians over runs; drift = final |x_m - x_s|, free f_fb = peak free-motion feedback)")
    # labels and names are plain text: Rich would read "[mm]" as markup and drop it
    table = Table(title=escape(title))
    table.add_column("controller", overflow="fold")
    table.add_column("runs", justify="right", overflow="fold")
    table.add_column("diverged", justify="right", overflow="fold")
    for _, label, _ in SUMMARY_SHOWN:
        table.add_column(escape(label), justify="right", overflow="fold")
    table.add_column(escape("p95 free f_fb [N]"), justify="right", overflow="fold")
    for c, e in s["controllers"].items():
        frac = e["diverged_fraction"]
        cells = [str(e["runs"]), "-" if frac is None else f"{100 * frac:.1f} %"]
        for key, _, scale in SUMMARY_SHOWN:
            v = e[key]["median"]
            cells.append(format_metric(None if v is None else v * scale))
        cells.append(format_metric(e["peak_free_motion_feedback_N"]["p95"]))
        table.add_row(escape(c), *cells)
    return table
