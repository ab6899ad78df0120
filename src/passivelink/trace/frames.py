"""A trace as a pandas DataFrame or an xarray Dataset, with its units (lazy optional imports).

pandas and xarray are optional (`pip install 'passivelink[notebook]'`); importing this module needs
neither, converting needs the one asked for and says how to install it when it is absent.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # type names only; never imported at run time
    import pandas
    import xarray

# `trace` below is a trace/trace.Trace (not imported: trace.py imports this module)
Trace = Any


def _optional(module: str) -> Any:
    try:
        return importlib.import_module(module)
    except ImportError:
        raise ImportError(f"{module} is not installed; install the notebook extra: "
                          f"pip install 'passivelink[notebook]' (or pip install {module})") from None


def run_attrs(trace: Trace) -> dict[str, Any]:
    """What made the trace, as flat attributes (strings, numbers, booleans)."""
    return {"scenario": trace.scenario.name, "controller": trace.controller, "diverged": trace.diverged,
            "source": trace.source, "dt_s": trace.scenario.simulation.dt_s}


def to_pandas(trace: Trace) -> pandas.DataFrame:
    """One row per control period, indexed by time `t` [s], one float64 column per other trace
    column. `df.attrs` holds `units` ({column: unit}), `descriptions` and the run facts of run_attrs."""
    pd = _optional("pandas")
    info = trace.column_info()
    names = [c for c in trace.columns if c != "t"]
    data = {c: trace[c] for c in names}
    df = pd.DataFrame(data, index=pd.Index(trace["t"], name="t"), columns=names)
    df.attrs.update(run_attrs(trace))
    df.attrs["units"] = {c: u for c, (u, _) in info.items()}
    df.attrs["descriptions"] = {c: d for c, (_, d) in info.items()}
    return df


def to_xarray(trace: Trace) -> xarray.Dataset:
    """An xarray Dataset on the dimension `t` [s]: one variable per trace column, each with the
    attributes `units` and `long_name` (its description); the Dataset's attributes are the run facts
    (run_attrs) and `scenario_toml`, the full scenario."""
    xr = _optional("xarray")
    info = trace.column_info()
    t_unit, t_doc = info.get("t", ("s", "time"))
    coords = {"t": ("t", trace["t"], {"units": t_unit, "long_name": t_doc})}
    variables = {c: ("t", trace[c], {"units": info[c][0], "long_name": info[c][1]})
                 for c in trace.columns if c != "t"}
    attrs = {**{k: (int(v) if isinstance(v, bool) else v) for k, v in run_attrs(trace).items()},
             "scenario_toml": trace.meta()["scenario_toml"]}
    return xr.Dataset(variables, coords=coords, attrs=attrs)
