"""The Python API for notebooks and scripts: `import passivelink as pl`.

    sc = pl.scenario("wall-contact").with_(channel__forward__delay__value_s=0.2)
    run = pl.simulate(sc, "proposed")
    run.metrics()["rms_position_error_m"]
    run.to_pandas()                     # or run.to_xarray(); the `notebook` extra
    run.plot(ax=ax)                     # onto your axes; no matplotlib backend is chosen
    pl.compare(sc, ["tdpa", "proposed"])   # one row per controller

Everything here is a thin layer over the engine, the metrics and the trace (docs/design.md);
`passivelink/__init__.py` re-exports it lazily, so `import passivelink` loads none of it.
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Sequence

from ..analysis.metrics import metrics as _metrics
from ..controllers import controller_names
from ..engine.simulate import ENGINES
from ..engine.simulate import simulate as _simulate
from ..scenario.config import Scenario
from ..scenario.loader import ScenarioError, builtin_names, scenario
from ..trace.trace import Trace, TraceError
from ..trace.trace import read_trace as _read_trace

if TYPE_CHECKING:  # type names only
    import matplotlib.axes
    import pandas

__all__ = ["Run", "Scenario", "ScenarioError", "Trace", "TraceError", "compare", "controllers", "plot_trace",
           "read_trace", "scenario", "scenarios", "simulate"]


class Run(Trace):
    """A Trace with the notebook conveniences: `metrics()` and `plot(ax=...)` (plus Trace's
    `to_pandas()`, `to_xarray()`, `units`, `to_parquet()`, ...). What `simulate` and `read_trace`
    return."""

    @classmethod
    def of(cls, trace: Trace) -> Run:
        """The same run (shared arrays, no copy) as a Run."""
        if isinstance(trace, cls):
            return trace
        return cls(**{f.name: getattr(trace, f.name) for f in fields(Trace)})

    def metrics(self) -> dict[str, Any]:
        """The run's metrics (docs/metrics.md): SI values, None where a metric does not apply."""
        return _metrics(self)

    def plot(self, signals: Sequence[str] = ("x_m", "x_s"), ax: matplotlib.axes.Axes | None = None,
             **line_kwargs: Any) -> matplotlib.axes.Axes:
        """Plot columns against time on `ax` (default: a new figure's axes); see plot_trace."""
        return plot_trace(self, signals, ax=ax, **line_kwargs)


def plot_trace(trace: Trace, signals: Sequence[str] = ("x_m", "x_s"), ax: matplotlib.axes.Axes | None = None,
               **line_kwargs: Any) -> matplotlib.axes.Axes:
    """Draw trace columns against t [s] on `ax` and return it; labels carry the columns' units.

    Imports matplotlib.pyplot only to make a new figure when `ax` is None, and never sets a backend:
    in Jupyter the inline backend stays. `line_kwargs` go to every `ax.plot` call.
    """
    if ax is None:
        import matplotlib.pyplot as plt  # lazy: matplotlib only when a figure is drawn

        _, ax = plt.subplots()
    units = trace.units
    for name in signals:
        ax.plot(trace.t, trace[name], label=f"{name} [{units[name] or '-'}]", **line_kwargs)
    shared = {units[n] for n in signals}
    ax.set_xlabel("time [s]")
    if len(shared) == 1:
        ax.set_ylabel(f"[{shared.pop() or '-'}]")
    ax.set_title(f"{trace.scenario.name}: {trace.controller}" + (" (diverged)" if trace.diverged else ""))
    ax.legend()
    return ax


def scenarios() -> list[str]:
    """The built-in scenario names (`pl.scenario(name)` loads one)."""
    return builtin_names()


def controllers() -> list[str]:
    """The registered teleoperation controller names, in listing order."""
    return controller_names(teleoperation_only=True)


def _as_scenario(sc: Scenario | str | Path) -> Scenario:
    return sc if isinstance(sc, Scenario) else scenario(sc)


def simulate(sc: Scenario | str | Path, controller: str | None = None, engine: str = "compiled") -> Run:
    """Run a scenario (a Scenario, a built-in name or a TOML path) with a controller (default: the
    scenario's) on the compiled engine or the interpreted reference; returns a Run."""
    if engine not in ENGINES:
        raise ValueError(f"engine {engine!r} is unknown; allowed: {', '.join(ENGINES)}")
    return Run.of(_simulate(_as_scenario(sc), controller, engine=engine))


def read_trace(path: str | Path) -> Run:
    """Read a Parquet trace written by passivelink (simulated or live) as a Run."""
    return Run.of(_read_trace(path))


def compare(sc: Scenario | str | Path, controllers: Iterable[str] | str | None = None,
            engine: str = "compiled") -> pandas.DataFrame | list[dict[str, Any]]:
    """Run several controllers on one scenario; a tidy table, one row per controller.

    Columns: `scenario`, `controller`, then every metric of docs/metrics.md in its order (SI, the
    unit in the name; None/NaN where it does not apply). A pandas DataFrame when pandas is installed
    (the `notebook` extra), else the same rows as a list of dicts (`pandas.DataFrame(rows)` gives
    the table). `controllers`: names, a comma-separated string, or None for every controller.
    """
    sc = _as_scenario(sc)
    if controllers is None:
        names = controller_names(teleoperation_only=True)
    elif isinstance(controllers, str):
        names = [c.strip() for c in controllers.split(",") if c.strip()]
    else:
        names = list(controllers)
    rows = [{"scenario": sc.name, "controller": name, **simulate(sc, name, engine).metrics()} for name in names]
    try:
        import pandas as pd  # lazy: optional (the notebook extra), ~0.3 s
    except ImportError:
        return rows
    return pd.DataFrame(rows)
