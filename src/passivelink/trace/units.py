"""Units and one-line descriptions of a trace's columns, from their declarations.

A column's unit and description are those of its declared Field: core/layout.TRACE for the standard
columns, the controller's `extra_signals` for its own, the controller's state blocks for a live
node's "st.<field>" columns. Unit notation (core/schema.Field): SI symbols, "-" dimensionless, ""
a flag, counter or index; a column nothing declares (a live node's bookkeeping or a device's own
log columns) gets "" and an empty description.

The data files carry them (docs/trace.md, "Units in the files"): Parquet field metadata `unit` and
`description`, a CSV sidecar `<stem>.units.csv`, a `.mat` file's `units` and `descriptions` structs.
"""

from __future__ import annotations

import csv
import io
import re
from pathlib import Path

from ..controllers import UnknownController, get_controller
from ..core import layout as L
from ..core.schema import Field

UNITS_SUFFIX = ".units.csv"
UNITS_HEADER = ("column", "unit", "description")
# a MATLAB struct field / variable name
_MATLAB_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,62}$")


def _declared(controller: str) -> dict[str, Field]:
    """Every column name a run of `controller` may log -> its Field (standard columns first)."""
    out: dict[str, Field] = {}
    for f in L.TRACE.fields:
        for n in f.flat_names():
            out[n] = f
    try:
        ctrl = get_controller(controller)
    except UnknownController:  # a trace of a controller this version does not know: standard columns only
        return out
    for f in ctrl.extra_signals:
        for n in f.flat_names():
            out.setdefault(n, f)
    for state in (ctrl.master_state, ctrl.slave_state):
        for f in state.fields:
            for n in f.flat_names():
                out.setdefault(f"st.{n}", f)
    return out


def column_info(columns: tuple[str, ...], controller: str) -> dict[str, tuple[str, str]]:
    """{column: (unit, description)} for every column, in order ("" and "" where undeclared)."""
    declared = _declared(controller)
    return {c: (declared[c].unit, declared[c].doc) if c in declared else ("", "") for c in columns}


def units_sidecar(csv_path: str | Path) -> Path:
    """The units file that goes with a CSV trace: trace.csv -> trace.units.csv."""
    p = Path(csv_path)
    return p.with_name(p.stem + UNITS_SUFFIX)


def units_csv_text(info: dict[str, tuple[str, str]]) -> str:
    """The sidecar's text: a header row `column,unit,description`, then one row per data column, in
    the data file's column order (CSV-quoted where needed)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(UNITS_HEADER)
    for c, (unit, doc) in info.items():
        w.writerow((c, unit, doc))
    return buf.getvalue()


def read_units_csv(path: str | Path) -> dict[str, tuple[str, str]]:
    """{column: (unit, description)} from a sidecar written by units_csv_text."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows or tuple(rows[0]) != UNITS_HEADER:
        raise ValueError(f"{str(path)!r}: not a units file (expected the header {','.join(UNITS_HEADER)})")
    return {r[0]: (r[1], r[2]) for r in rows[1:]}


def matlab_name(column: str) -> bool:
    """Whether a column name is a valid MATLAB variable / struct field name."""
    return bool(_MATLAB_NAME.match(column))
