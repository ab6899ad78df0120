"""Sweep results: one row per finished run, per-controller summary, files in the output folder.

Table columns: run (run number), controller, seed, one column per grid axis (named by its key(s)),
steps (valid trace rows), then every metric of the plan's metric_names (SI units, as in
metrics.json; NaN/null where a metric does not apply): analysis.metrics.METRIC_NAMES, or for an
n-DOF sweep NDOF_METRIC_NAMES (docs/sweeps.md, "n-DOF sweeps"). Rows are sorted by run number.
"""

from __future__ import annotations

import os
import tempfile
from functools import partial
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
from rich.markup import escape
from rich.table import Table

from ..analysis.metrics import applicable, format_metric
from ..core.io import FILE_MODE, json_safe, read_parquet, write_json
from ..trace.arrow import numeric_array, string_array
from .runner import SweepPlan, SweepResult

# Metrics summarised per controller, and how they are shown in the terminal table (label, scale).
SUMMARY_SHOWN = (
    ("rms_position_error_m", "rms e [mm]", 1e3),
    ("final_position_error_m", "drift [mm]", 1e3),
    ("peak_free_motion_feedback_N", "free f_fb [N]", 1.0),
    ("force_tracking_rmse_N", "f rmse [N]", 1.0),
)


def _axis_kind(values) -> str:
    """'float', 'bool' or 'str': numbers stay numbers; a mix with strings becomes strings (Parquet
    needs one type). Decided over the axis's values, so every chunk of a streamed table agrees."""
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return "float"
    if all(isinstance(v, bool) for v in values):
        return "bool"
    return "str"


def _axis_column(values: list, kind: str):
    if kind == "float":
        return np.array([float(v) for v in values], dtype=np.float64)
    if kind == "bool":
        return np.array(values, dtype=bool)
    return [str(v) for v in values]


def results_schema(plan: SweepPlan):
    """The Arrow schema of the results table (every chunk of a streamed table has it)."""
    types = {"float": pa.float64(), "bool": pa.bool_(), "str": pa.utf8()}
    fields = [("run", pa.int64()), ("controller", pa.utf8()), ("seed", pa.int64())]
    fields += [(ax.name, types[_axis_kind(ax.values)]) for ax in plan.axes]
    fields.append(("steps", pa.int64()))
    for name in plan.metric_names:
        fields.append((name, pa.bool_() if name == "diverged"
                       else pa.int64() if name == "passivity_violations" else pa.float64()))
    return pa.schema(fields)


def result_columns(plan: SweepPlan, runs: np.ndarray, metrics: np.ndarray,
                   steps: np.ndarray) -> dict[str, list | np.ndarray]:
    """Columns of the results table for the run numbers `runs` (ascending) with their metric rows
    and valid trace rows."""
    runs = np.asarray(runs, dtype=np.int64)
    order = [plan.runs[int(i)] for i in runs]
    cols: dict[str, list | np.ndarray] = {
        "run": runs,
        "controller": [c for _, c, _ in order],
        "seed": np.array([s for _, _, s in order], dtype=np.int64),
    }
    for a, ax in enumerate(plan.axes):
        cols[ax.name] = _axis_column([plan.points[p][0][a] for p, _, _ in order], _axis_kind(ax.values))
    cols["steps"] = np.asarray(steps).astype(np.int64)
    for j, name in enumerate(plan.metric_names):
        col = metrics[:, j]
        if name == "diverged":
            cols[name] = col > 0.5
        else:
            cols[name] = applicable(name, col)  # NaN (null in the files) where it does not apply
    return cols


def chunk_table(plan: SweepPlan, runs: np.ndarray, metrics: np.ndarray, steps: np.ndarray):
    """The rows of `runs` as an Arrow table of results_schema(plan)."""
    # Arrays from their buffers (trace/arrow.py): pa.array would import pandas (~55 MB, 0.25 s)
    arrays = []
    for k, v in result_columns(plan, runs, metrics, steps).items():
        if k == "passivity_violations":
            v = np.asarray(v)
            arrays.append(numeric_array(pa, np.nan_to_num(v, nan=-2).astype(np.int64), null=np.isnan(v)))
        elif isinstance(v, np.ndarray) and v.dtype == np.float64:
            arrays.append(numeric_array(pa, v, null=np.isnan(v)))  # NaN -> null: "does not apply"
        elif isinstance(v, np.ndarray):
            arrays.append(numeric_array(pa, v))
        else:
            arrays.append(string_array(pa, v))
    return pa.Table.from_arrays(arrays, schema=results_schema(plan))


def to_arrow(res: SweepResult):
    """The whole results table of an in-memory result (finished runs, by run number)."""
    if res.streamed:
        raise ValueError("to_arrow: the rows of this sweep were streamed to a file")
    idx = res.done_runs()
    return chunk_table(res.plan, idx, res.metrics[idx], res.rows[idx])


# Rows per Parquet row group of a streamed table. The writer keeps the metadata of every row group
# it has written until close() puts it in the footer, and a reader parses all of it (measured: 1,000
# row groups of this table held ~26 MB while writing, ~21 MB more while closing; a 100,000-run
# sweep written one row group per chunk, 1,000 chunks, peaked 56 MB above a 1,000-run one). Rows of
# consecutive chunks are therefore gathered into row groups of at least ROW_GROUP_ROWS (~3 MB of
# metric rows at ~40 columns): a dozen row groups per 100,000 runs, whatever the chunk size.
ROW_GROUP_ROWS = 8192


class ResultsWriter:
    """results.parquet and results.csv written as the sweep finishes its chunks, so a sweep's memory
    does not grow with its runs (run_sweep's `sink`).

    Rows go out in run-number order: a chunk that finishes before the ones ahead of it (Dask, a
    process pool) waits in memory until they have come; on close the waiting ones follow in
    order (an interrupted sweep leaves gaps, as the finished runs of the in-memory table do). The
    rows of consecutive chunks are gathered into Parquet row groups of ROW_GROUP_ROWS (`row_group_rows`;
    the last one shorter), a CRC-32 checksum in every data page header (as core/io.write_parquet).
    Both files are written under temporary names in `out` and renamed to their names by close();
    abort() (or an exception in a `with` block) removes them.
    """

    PARQUET = "results.parquet"
    CSV = "results.csv"

    def __init__(self, plan: SweepPlan, out: str | Path, row_group_rows: int = ROW_GROUP_ROWS):
        import pyarrow.parquet as pq  # lazy: see core/io.write_parquet

        self.plan = plan
        self.row_group_rows = max(1, int(row_group_rows))
        # rows in run order not yet written: (runs, metrics, rows) pieces, pending_rows in all
        self._pending: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._pending_rows = 0
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.schema = results_schema(plan)
        self._tmp = {name: self._temp(name) for name in (self.PARQUET, self.CSV)}
        # Dictionary encoding only for the text columns (controller, text grid axes): on the metric
        # columns, where nearly every value differs, it saves nothing and its tables grew with the
        # rows of a row group (measured: +10 MB resident at 8,192 rows, 36 columns; +4 MB without)
        text = [f.name for f in self.schema if f.type == pa.utf8()]
        self._pq = pq.ParquetWriter(self._tmp[self.PARQUET], self.schema, write_page_checksum=True,
                                    use_dictionary=text or False)
        self._csv = pacsv.CSVWriter(self._tmp[self.CSV], self.schema)
        self._next = 0  # the next run number to write, if it is done
        self._waiting: dict[int, tuple[int, np.ndarray, np.ndarray]] = {}  # start -> (stop, metrics, rows)
        self.rows_written = 0
        self.closed = False

    def _temp(self, name: str) -> Path:
        fd, tmp = tempfile.mkstemp(dir=self.out, prefix=f".{name}.", suffix=".partial")
        os.close(fd)
        return Path(tmp)

    def add(self, start: int, stop: int, metrics: np.ndarray, rows: np.ndarray) -> None:
        """Rows of runs [start, stop) (metric rows, valid trace rows)."""
        self._waiting[start] = (stop, np.array(metrics), np.array(rows))
        while self._next in self._waiting:
            self._write(self._next, *self._waiting.pop(self._next))

    def _write(self, start: int, stop: int, metrics: np.ndarray, rows: np.ndarray) -> None:
        self._pending.append((np.arange(start, stop, dtype=np.int64), metrics, rows))
        self._pending_rows += stop - start
        self._next = stop
        if self._pending_rows >= self.row_group_rows:
            self._flush()

    def _flush(self) -> None:
        """The pending rows as one row group."""
        if not self._pending:
            return
        parts, self._pending, self._pending_rows = self._pending, [], 0
        self.write_rows(*(np.concatenate(p) for p in zip(*parts)))

    def write_rows(self, runs: np.ndarray, metrics: np.ndarray, rows: np.ndarray) -> None:
        """Rows of the run numbers `runs` (ascending, after any written before) as one row group."""
        self._flush()  # rows added before come first
        table = chunk_table(self.plan, runs, metrics, rows)
        self._pq.write_table(table)
        self._csv.write_table(table)
        self.rows_written += len(runs)
        del table
        pa.default_memory_pool().release_unused()  # see read_metric_column

    def close(self, res: SweepResult | None = None) -> list[Path]:
        """Write the waiting chunks, finish both files and rename them into place; with `res`, its
        metrics can be read back from the Parquet file (SweepResult.metric)."""
        for start in sorted(self._waiting):
            self._write(start, *self._waiting.pop(start))
        self._flush()
        if self.rows_written == 0:
            self._pq.write_table(self.schema.empty_table())  # a valid file with the columns, no rows
            self._csv.write_table(self.schema.empty_table())
        self._pq.close()
        self._csv.close()
        paths = []
        for name, tmp in self._tmp.items():
            os.chmod(tmp, FILE_MODE)
            os.replace(tmp, self.out / name)
            paths.append(self.out / name)
        self.closed = True
        if res is not None:
            res.column_source = partial(read_metric_column, self.out / self.PARQUET)
        return paths

    def abort(self) -> None:
        if self.closed:
            return
        for w in (self._pq, self._csv):
            try:
                w.close()
            except Exception:  # already failing: removing the partial files is what matters
                pass
        for tmp in self._tmp.values():
            tmp.unlink(missing_ok=True)
        self.closed = True

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            self.abort()
        return False


def read_metric_column(path: Path, name: str) -> np.ndarray:
    """One metric column of a results.parquet as float64 (null -> NaN), page checksums verified;
    only that column is read (8 bytes per run), and converted from its buffers (float_values):
    pyarrow's to_numpy imports pandas to turn nulls into NaN, which added ~30 MB resident to the
    sweep's process for the rest of its life (measured after a 1,000-run sweep)."""
    col = read_parquet(path, columns=[name]).column(0)
    out = float_values(col)
    del col
    # Arrow's allocator keeps what it freed for reuse; one column after another would otherwise
    # leave ~16 MB resident after a 100,000-run summary (measured)
    pa.default_memory_pool().release_unused()
    return out


def _bits(buf, offset: int, n: int) -> np.ndarray:
    """n bits of an Arrow bitmap (validity or boolean values) from bit `offset`, as bools."""
    return np.unpackbits(np.frombuffer(buf, dtype=np.uint8), bitorder="little")[offset:offset + n].astype(bool)


def float_values(col) -> np.ndarray:
    """A float64, int64 or bool Arrow column (Array or ChunkedArray) as float64, null -> NaN (bool
    as 0/1): what `col.cast(float64).to_numpy()` gives, from the buffers, without pandas."""
    chunks = col.chunks if isinstance(col, pa.ChunkedArray) else [col]
    kinds = {pa.float64(): np.float64, pa.int64(): np.int64}
    out = np.empty(len(col), dtype=np.float64)
    pos = 0
    for chunk in chunks:
        n, off = len(chunk), chunk.offset
        if n == 0:
            continue
        validity, data = chunk.buffers()[:2]
        if chunk.type == pa.bool_():
            out[pos:pos + n] = _bits(data, off, n)
        elif chunk.type in kinds:
            out[pos:pos + n] = np.frombuffer(data, dtype=kinds[chunk.type], count=off + n)[off:]
        else:
            raise TypeError(f"float_values: an Arrow column of {chunk.type} (float64, int64 or bool)")
        if chunk.null_count:
            out[pos:pos + n][~_bits(validity, off, n)] = np.nan
        pos += n
    return out


def _stats(x: np.ndarray) -> dict:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"n": 0, "mean": None, "median": None, "p95": None, "min": None, "max": None}
    return {"n": int(x.size), "mean": float(np.mean(x)), "median": float(np.median(x)),
            "p95": float(np.percentile(x, 95)), "min": float(np.min(x)), "max": float(np.max(x))}


def summary(res: SweepResult) -> dict:
    """Per-controller aggregates over the finished runs (JSON-ready). A streamed result's metrics
    are read back from its file one column at a time."""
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
    if len(plan.controllers) > 1:
        ctrl = res.controller_index()
        sel = {c: ctrl == k for k, c in enumerate(plan.controllers)}
        entries = {c: {"runs": int(s.sum())} for c, s in sel.items()}
    else:  # every finished run: no index arrays, and col[s] is a view (24 B per run less at the peak)
        sel = {plan.controllers[0]: slice(None)}
        entries = {plan.controllers[0]: {"runs": res.n_done}}
    for name in plan.metric_names:
        col = res.metric(name)
        for c, s in sel.items():
            if name == "diverged":
                div = col[s] > 0.5
                entries[c]["diverged_fraction"] = float(div.mean()) if div.size else None
            else:
                entries[c][name] = _stats(col[s])  # skips runs where it does not apply
    for c in plan.controllers:
        e = entries[c]
        # key order as before: runs, diverged_fraction, then the metrics
        out["controllers"][c] = {"runs": e.pop("runs"), "diverged_fraction": e.pop("diverged_fraction"), **e}
    return out


def write_results(res: SweepResult, out: Path, head: dict | None = None, summ: dict | None = None) -> list[Path]:
    """results.parquet, results.csv, summary.json in `out` (each renamed into place whole).

    `head`: keys that lead summary.json (the CLI's schema_version and provenance). An in-memory
    result is written through ResultsWriter in one piece; a streamed one (its files already
    written by the ResultsWriter passed to run_sweep) only gets summary.json. `summ`: summary(res),
    if the caller has it already."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    if not res.streamed:
        with ResultsWriter(res.plan, out) as w:
            idx = res.done_runs()
            if idx.size:
                w.write_rows(idx, res.metrics[idx], res.rows[idx])
            paths = w.close()
    else:
        paths = [out / ResultsWriter.PARQUET, out / ResultsWriter.CSV]
    paths.append(write_json(out / "summary.json", json_safe({**(head or {}), **(summ or summary(res))})))
    return paths


def summary_table(res: SweepResult, s: dict | None = None):
    """Rich table: one row per controller (`s`: summary(res), if the caller has it already)."""
    s = s or summary(res)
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
