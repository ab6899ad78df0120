"""A run's time series plus the resolved scenario that produced it.

Columns (SI; NaN where a controller lacks the quantity) are core/layout.TRACE_COLUMNS, then any
the controller declares itself; see docs/trace.md. Saved as Parquet with the scenario (TOML), controller and run facts embedded in the
schema metadata; exported to CSV and MATLAB .mat. Every file carries the columns' units and
descriptions (trace/units.py): Parquet field metadata, a CSV sidecar `<stem>.units.csv`, `.mat`
structs `units` and `descriptions`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..controllers import Controller, get_controller
from ..core import layout as L
from ..core.io import atomic_write
from ..scenario.config import Scenario
from ..scenario.loader import from_toml, to_toml
from . import frames
from .arrow import numeric_array
from .units import column_info, matlab_name, units_csv_text, units_sidecar

if TYPE_CHECKING:  # type names only (optional packages)
    import pandas
    import xarray

_META_KEY = b"passivelink"


@dataclass
class Trace:
    """A run's time series (`array`, one row per control period, one column per name in `columns`)
    with the validated scenario and the controller that produced it."""

    array: np.ndarray  # rows x len(columns)
    scenario: Scenario
    controller: str
    diverged: bool = False
    source: str = "simulation"  # or "live"
    columns: tuple[str, ...] = L.TRACE_COLUMNS
    info: dict = field(default_factory=dict)  # extra run facts (e.g. live timing)

    @property
    def controller_info(self) -> Controller:
        """The registered controller that produced this trace."""
        return get_controller(self.controller)

    def __getitem__(self, name: str) -> np.ndarray:
        """One column by name (a view into `array`)."""
        try:
            return self.array[:, self.columns.index(name)]
        except ValueError:
            raise KeyError(f"trace has no column {name!r}") from None

    def standard_array(self) -> np.ndarray:
        """The columns of core/layout.TRACE_COLUMNS in their standard order (NaN where missing),
        so metrics index a live trace with extra columns exactly like a simulated one."""
        if self.columns == L.TRACE_COLUMNS:
            return self.array
        out = np.full((self.array.shape[0], L.N_COLUMNS), np.nan)
        for i, c in enumerate(L.TRACE_COLUMNS):
            if c in self.columns:
                out[:, i] = self.array[:, self.columns.index(c)]
        return out

    @property
    def t(self) -> np.ndarray:
        """Time of each row, n dt [s]."""
        return self["t"]

    def column_info(self) -> dict[str, tuple[str, str]]:
        """{column: (unit, description)} of every column, from the declarations (trace/units.py)."""
        return column_info(self.columns, self.controller)

    @property
    def units(self) -> dict[str, str]:
        """{column: unit}: SI symbols, "-" dimensionless, "" a flag, counter or undeclared column."""
        return {c: u for c, (u, _) in self.column_info().items()}

    def to_pandas(self) -> pandas.DataFrame:
        """A pandas DataFrame indexed by t [s], units in `df.attrs["units"]` (needs pandas)."""
        return frames.to_pandas(self)

    def to_xarray(self) -> xarray.Dataset:
        """An xarray Dataset on dimension t, `units`/`long_name` on every variable (needs xarray)."""
        return frames.to_xarray(self)

    def meta(self) -> dict:
        """The run facts embedded in a Parquet file (scenario as TOML, controller, source, info)."""
        return {"format": 1, "controller": self.controller, "diverged": self.diverged,
                "source": self.source, "scenario_toml": to_toml(self.scenario), "info": self.info}

    # --- Parquet -------------------------------------------------------------------------------
    def to_parquet(self, path: str | Path) -> Path:
        """Write the trace as Parquet (scenario and run facts in the schema metadata, units in the
        field metadata), atomically; returns the path."""
        # lazy: pyarrow (~0.1-0.3 s) is paid when a trace is written or read, not by every import
        # of this module (each simulation, each live node's start-up)
        import pyarrow as pa
        import pyarrow.parquet as pq

        info = self.column_info()
        # each column's unit and description as Parquet field metadata (read by pyarrow, pandas, polars...);
        # arrays built from their buffers (trace/arrow.py: pa.array would import pandas, more than the
        # rest of `run`'s writing). float64, no nulls: NaN stays NaN.
        schema = pa.schema([pa.field(c, pa.float64(), metadata={b"unit": info[c][0].encode(),
                                                                  b"description": info[c][1].encode()})
                            for c in self.columns])
        table = pa.table({c: numeric_array(pa, self.array[:, i].astype(np.float64)) for i, c in enumerate(self.columns)},
                         schema=schema)
        table = table.replace_schema_metadata({_META_KEY: json.dumps(self.meta()).encode()})
        return atomic_write(Path(path), lambda p: pq.write_table(table, p))

    def to_csv(self, path: str | Path) -> Path:
        """Write the trace as CSV (a header row of column names, `%.10g`) and its units sidecar
        `<stem>.units.csv` (column, unit, description), atomically; returns the CSV's path."""
        header = ",".join(self.columns)
        text = units_csv_text(self.column_info())
        atomic_write(units_sidecar(path), lambda p: Path(p).write_text(text))
        return atomic_write(Path(path), lambda p: np.savetxt(p, self.array, delimiter=",", header=header,
                                                        comments="", fmt="%.10g"))

    def to_mat(self, path: str | Path) -> Path:
        """Write the trace as a MATLAB .mat file: one variable per column, `controller`,
        `scenario_toml`, and the structs `units` and `descriptions` (column -> text); returns the path."""
        from scipy.io import savemat  # lazy: scipy.io (~0.2 s) only for .mat export

        data = {c: self.array[:, i] for i, c in enumerate(self.columns)}
        data["controller"] = self.controller
        data["scenario_toml"] = self.meta()["scenario_toml"]
        info = self.column_info()
        named = [c for c in self.columns if matlab_name(c)]  # a struct field must be a MATLAB name
        data["units"] = {c: info[c][0] for c in named}
        data["descriptions"] = {c: info[c][1] for c in named}
        return atomic_write(Path(path), lambda p: savemat(p, data, do_compression=True))


class TraceError(ValueError):
    """A file that is not a readable passivelink trace; the message names it and says why."""


def read_trace(path: str | Path) -> Trace:
    """Read a Parquet trace written by passivelink (simulated or live)."""
    import pyarrow.parquet as pq  # lazy: see Trace.to_parquet

    try:
        table = pq.read_table(path)
    except (OSError, Exception) as exc:  # pyarrow raises ArrowInvalid for non-Parquet files
        raise TraceError(f"trace {str(path)!r}: cannot read as Parquet ({type(exc).__name__})") from None
    md = table.schema.metadata or {}
    if _META_KEY not in md:
        raise TraceError(f"trace {str(path)!r}: not a passivelink trace (no embedded scenario)")
    meta = json.loads(md[_META_KEY])
    cols = tuple(table.column_names)
    arr = np.column_stack([table.column(c).to_numpy() for c in cols]) if cols else np.zeros((0, 0))
    return Trace(array=arr, scenario=from_toml(meta["scenario_toml"]), controller=meta["controller"],
                 diverged=meta["diverged"], source=meta.get("source", "simulation"), columns=cols,
                 info=meta.get("info", {}))
