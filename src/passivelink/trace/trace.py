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
from ..core.io import atomic_write, footer_digest, read_parquet
from ..scenario.config import Scenario
from ..scenario.loader import ScenarioError, from_toml, to_toml
from . import frames
from .parquet_file import DIGEST_KEY, META_KEY, write_trace_parquet
from .units import column_info, matlab_name, units_csv_text, units_sidecar

if TYPE_CHECKING:  # type names only (optional packages)
    import pandas
    import xarray

_META_KEY = META_KEY
_DIGEST_KEY = DIGEST_KEY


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
    def parquet_parts(self) -> tuple[dict[str, tuple[str, str]], bytes]:
        """What to_parquet writes beside the numbers: {column: (unit, description)} and the run
        facts as JSON bytes (no pyarrow needed; trace/parquet_file.write_trace_parquet writes them)."""
        return self.column_info(), json.dumps(self.meta()).encode()

    def to_parquet(self, path: str | Path) -> Path:
        """Write the trace as Parquet (scenario and run facts in the schema metadata, units in the
        field metadata), atomically; returns the path."""
        info, meta = self.parquet_parts()
        return write_trace_parquet(path, self.array, self.columns, info, meta)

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


def checked_file(schema, num_rows: int, where: str) -> tuple[dict, Scenario, tuple[str, ...]]:
    """(run facts, scenario, column names) of a trace file's Arrow schema, after checking them: the
    embedded metadata against its sha256 (core/io.footer_digest), JSON with controller, diverged and
    scenario_toml of the right types, a registered controller, unique numeric columns with a time
    column 't', a valid embedded scenario. TraceError (one line) otherwise. read_trace and the
    streamed merge's node files (live/merge.NodeFile) both check a file this way."""
    import pyarrow as pa  # lazy: see Trace.to_parquet

    try:  # names and metadata are bytes in the file: a flipped bit can make them invalid UTF-8
        md = schema.metadata or {}
        cols = tuple(schema.names)
        digest = footer_digest(md[_META_KEY], schema, num_rows) if _META_KEY in md else None
    except UnicodeDecodeError:
        raise TraceError(f"{where}: corrupt (a column name is not UTF-8)") from None
    if _META_KEY not in md:
        raise TraceError(f"{where}: not a passivelink trace (no embedded scenario)")
    if _DIGEST_KEY in md and md[_DIGEST_KEY] != digest.encode():
        raise TraceError(f"{where}: corrupt (its metadata, column names or row count do not match their sha256)")
    try:
        meta = json.loads(md[_META_KEY])
    except ValueError:  # UnicodeDecodeError is a ValueError too
        raise TraceError(f"{where}: corrupt passivelink metadata (not JSON)") from None
    kinds = {"controller": str, "diverged": bool, "scenario_toml": str, "source": str, "info": dict}
    if not isinstance(meta, dict) or any(not isinstance(meta.get(k, kinds[k]()), kinds[k]) for k in kinds) \
            or "controller" not in meta or "scenario_toml" not in meta or "diverged" not in meta:
        raise TraceError(f"{where}: corrupt passivelink metadata (needs controller, diverged, scenario_toml "
                         f"of the right types)")
    try:
        get_controller(meta["controller"])
    except Exception as exc:  # UnknownController
        raise TraceError(f"{where}: {_short(exc, 200)}") from None
    if len(set(cols)) != len(cols) or "t" not in cols:
        raise TraceError(f"{where}: not a passivelink trace (needs unique column names and a time column 't')")
    for c in cols:
        tp = schema.field(c).type
        if not (pa.types.is_floating(tp) or pa.types.is_integer(tp)):
            raise TraceError(f"{where}: column {c!r} is {tp}, not numeric")
    try:
        scenario = from_toml(meta["scenario_toml"])
    except ScenarioError as exc:
        raise TraceError(f"{where}: the embedded scenario is invalid ({exc})") from None
    except Exception as exc:  # tomllib.TOMLDecodeError, RecursionError
        raise TraceError(f"{where}: the embedded scenario is not TOML ({_short(exc)})") from None
    return meta, scenario, cols


def read_trace(path: str | Path) -> Trace:
    """Read a Parquet trace written by passivelink (simulated or live).

    Anything else -- not Parquet, corrupt (a page checksum fails), another program's Parquet, our
    layout with a field changed -- is a one-line TraceError naming the file and what is wrong.
    """
    where = f"trace {str(path)!r}"
    try:
        table = read_parquet(path)
    except OSError as exc:
        reason = exc.strerror if exc.strerror and not str(exc).startswith(("Couldn't", "Invalid")) else None
        raise TraceError(f"{where}: cannot read as Parquet ({reason or _short(exc)})") from None
    except Exception as exc:  # pyarrow raises ArrowInvalid & co. for a corrupt or non-Parquet file
        raise TraceError(f"{where}: cannot read as Parquet ({type(exc).__name__}: {_short(exc)})") from None
    meta, scenario, cols = checked_file(table.schema, table.num_rows, where)
    arr = np.column_stack([table.column(c).to_numpy(zero_copy_only=False).astype(np.float64) for c in cols])
    return Trace(array=arr, scenario=scenario, controller=meta["controller"],
                 diverged=meta["diverged"], source=meta.get("source", "simulation"), columns=cols,
                 info=meta.get("info", {}))


def _short(exc: BaseException, limit: int = 120) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= limit else text[:limit - 1] + "…"
