"""passivelink command-line interface.

Start-up: this module and the command modules it registers (live_cmd, sweep_cmd) are imported by
every invocation, `passivelink --help` included, so at module level they import only typer, rich
and cli/common. What loads pydantic (the scenario loader, ~0.2 s), Numba (controllers, engine,
analysis.metrics, trace: ~0.6 s), matplotlib (~0.5 s), pyarrow, scipy or Dask is imported inside
the command that needs it, marked `# lazy:` with what it would load.
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path
from typing import List, Optional

import typer
from rich.markup import escape
from rich.table import Table

from . import device_cmd, live_cmd, maps_cmd, sweep_cmd, warmup_cmd
from ..core.io import check_output_dir, stage_outputs
from .figure_opts import check_figure_options, format_option, style_option
from .common import (CONTROLLER_HELP, CONTROLLERS_PLACEHOLDER, SCHEMA_VERSION, SET_HELP, SET_METAVAR, CliError, RegistryHelpCommand,
                     console, document, metrics_table, provenance, raise_gc_threshold, run_cli, single_threaded_blas, split_names,
                     status_line, warn_lines, write_json)

app = typer.Typer(
    add_completion=True,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    # -h as well as --help, on every command (sub-commands inherit the context settings)
    context_settings={"help_option_names": ["-h", "--help"]},
    help="Delayed bilateral teleoperation with passivity-based control: simulate, compare, reproduce.",
)


def _version(value: bool):
    if value:
        from .. import __version__  # the root package holds only the version: imports nothing

        print(f"passivelink {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", is_eager=True, callback=_version,
                                 help="Print the package version and exit."),
):
    """Delayed bilateral teleoperation with passivity-based control: simulate, compare, reproduce."""

ENGINE_HELP = ("auto (default: the interpreter for a run too short to be worth loading or compiling Numba's loop, "
               "else compiled), compiled (Numba) or reference (the same loop interpreted; the oracle). "
               "All give the same trace.")
ENGINES = ("auto", "compiled", "reference")  # engine/simulate.ENGINES, without importing the engine


def _engine(name: str) -> str:
    if name not in ENGINES:
        raise CliError(f"--engine {name!r} is unknown; allowed: {', '.join(ENGINES)}")
    return name


def _load(scenario: str, overrides: list[str] | None):
    from ..scenario.loader import load_scenario  # lazy: pydantic

    return load_scenario(scenario, overrides or [])


def _started(sc, names: list[str], engine: str) -> None:
    """One status line on stderr before a simulation starts (a long run is not silent; stdout stays
    the table or the JSON): which engine runs and, chosen by auto, why."""
    status_line(f"simulating {sc.name} ({sc.simulation.duration_s:g} s) with {', '.join(names)} ({engine})")


def _simulate_checked(sc, controllers: list[str], engine: str):
    """Validate every input before anything is written, then run (on the engine auto picks once for
    all the controllers, engine/choice.py)."""
    from ..engine.prepare import prepare  # lazy: the scenario's arrays (NumPy; Numba only if compiled)
    from ..engine.simulate import simulate  # lazy: as prepare

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        # raises on unknown controller / unreadable CSV before any output; the runs use these inputs
        prepared = [prepare(sc, c) for c in controllers]
    warn_lines(caught)
    choice = None
    if engine == "auto":
        from ..engine.choice import choose_for  # lazy: reads the cache directory, imports no Numba

        choice = choose_for(sc, prepared)
        _started(sc, controllers, f"{choice.engine} engine: {choice.reason}")
    else:
        _started(sc, controllers, f"{engine} engine")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return [simulate(sc, c, engine=engine, inputs=inp, choice=choice) for c, inp in zip(controllers, prepared)]


def _with_engine(prov: dict, traces) -> dict:
    """Provenance plus the engine that ran the simulations (and why, if auto chose it)."""
    info = traces[0].info
    prov["engine"] = info["engine"]
    if "engine_choice" in info:
        prov["engine_choice"] = info["engine_choice"]
    return prov


EXPORTS = ("csv", "mat", "mcap")


def _export_to(tr, kind: str, path: Path) -> Path:
    """Write trace `tr` as `kind` (EXPORTS) to `path`."""
    if kind == "mcap":
        from ..trace.mcap_export import write_mcap  # lazy: mcap, mcap-ros2-support (optional extra)

        return write_mcap(tr, path)
    return (tr.to_csv if kind == "csv" else tr.to_mat)(path)


def _check_export_available(kinds: list[str]) -> None:
    """An export whose optional package is missing is a one-line error before anything runs."""
    if "mcap" in kinds:
        import importlib.util

        if importlib.util.find_spec("mcap_ros2") is None or importlib.util.find_spec("mcap") is None:
            from ..trace.mcap_export import NEEDS  # imports numpy only

            raise CliError(f"--to/--export mcap: {NEEDS}")


def _exports(text: str | None) -> list[str]:
    if not text:
        return []
    out = [x.strip() for x in text.split(",") if x.strip()]
    for x in out:
        if x not in EXPORTS:
            raise CliError(f"--export {x!r} is unknown; allowed: {', '.join(EXPORTS)}")
    _check_export_available(out)
    return out


def _wrote(out: Path, names: list[str], as_json: bool) -> None:
    """The 'wrote ...' line: on stdout after the table, on stderr with --json (stdout is the JSON)."""
    text = f"wrote {', '.join(str(out / n) for n in names)}"
    if as_json:
        status_line(text)
    else:
        console.print(text, highlight=False, markup=False, soft_wrap=True)


def _json_help(content: str, files: str) -> str:
    return (f"Print metrics.json's content (schema_version, provenance, {content}) to stdout instead of the "
            f"table. The files are written all the same: {files}; the 'wrote' line goes to stderr.")


@app.command(cls=RegistryHelpCommand)
def run(
    scenario: str = typer.Argument(..., help="Built-in scenario name or path to a TOML file."),
    controller: Optional[str] = typer.Option(None, "--controller", "-c", metavar="NAME", help=CONTROLLER_HELP),
    set_: Optional[List[str]] = typer.Option(None, "--set", metavar=SET_METAVAR, help=SET_HELP),
    out: Optional[Path] = typer.Option(None, "--out", metavar="DIR", help="Output folder (default out/<scenario>/<controller>)."),
    as_json: bool = typer.Option(False, "--json", help=_json_help(
        "metrics", "trace.parquet, metrics.json, figure.png (unless --no-figure), --export's")),
    engine: str = typer.Option("auto", "--engine", metavar="ENGINE", help=ENGINE_HELP),
    export: Optional[str] = typer.Option(None, "--export", metavar="FORMATS", help="Also write the trace as csv, mat and/or mcap (comma-separated)."),
    figure: bool = typer.Option(True, "--figure/--no-figure", help="Draw figure.png (matplotlib; on Linux in a second process while the run simulates; its cost: README, The first run compiles)."),
    fmt: str = format_option(),
    style: Optional[str] = style_option(),
):
    """Simulate one scenario: writes trace.parquet, metrics.json and figure.png (with or without --json)."""
    from ..analysis.metrics import metrics  # lazy: the metrics (NumPy)

    # a child process on the other core draws the figure, forked by main() before parsing (or now),
    # so that it imports matplotlib while this process loads and simulates (cli/output_process.py;
    # None: drawn here after the rest). Without a figure, nothing is forked: a child writing the
    # trace file instead cost more wall time than it saved (benchmarks/run.py, load ~2.4: 0.80-0.87 s
    # vs 0.69-0.75 s in one process)
    from .output_process import OutputProcess  # lazy: what forking needs (pickle, tempfile)

    worker = _EARLY.pop("worker", None)  # forked by main() already
    if worker is not None and not figure:
        worker.close()
        worker = None
    if worker is None and figure:
        worker = OutputProcess.start("figure")
    try:
        _run(worker, metrics, scenario, controller, set_, out, as_json, engine, export, figure, fmt, style)
    finally:
        if worker is not None:
            worker.close()


def _run(worker, metrics, scenario, controller, set_, out, as_json, engine, export, figure, fmt, style):
    """`run`'s work; `worker`: the figure's output process (or None)."""
    sc = _load(scenario, set_)
    name = controller or sc.controller
    engine = _engine(engine)
    exports = _exports(export)
    if figure:
        fmt, style = check_figure_options(fmt, style)
    out = out or Path("out") / sc.name / name
    check_output_dir(out)  # a folder that cannot be made fails before the run, not after
    (tr,) = _simulate_checked(sc, [name], engine)
    written = ["trace.parquet", "metrics.json"]
    figure_file = f"figure.{fmt}"
    with stage_outputs(out) as tmp:  # everything is made first, then renamed into `out`
        try:
            if worker is not None:  # drawn while the rest is made
                worker.hand(tr, tmp / figure_file, style)
            doc = document(_with_engine(provenance([sc]), [tr]), "metrics", metrics(tr))
            tr.to_parquet(tmp / "trace.parquet")
            write_json(tmp / "metrics.json", doc)
            if worker is not None:
                worker.finish()
            elif figure:
                from ..analysis.plots import run_figure  # lazy: matplotlib, skipped with --no-figure

                run_figure(tr, tmp / figure_file, style=style)
            if figure:
                written.append(figure_file)
            for kind in exports:
                _export_to(tr, kind, tmp / f"trace.{kind}")
                written += ["trace.csv", "trace.units.csv"] if kind == "csv" else [f"trace.{kind}"]
        finally:  # the child ends before the staging folder is removed
            if worker is not None:
                worker.close()
    if as_json:
        print(json.dumps(doc, indent=2))
    else:
        console.print(metrics_table({name: doc["metrics"]}, title=f"{sc.name}: {sc.simulation.duration_s:g} s"))
    _wrote(out, written, as_json)
    _DONE["run"] = True


def controller_list() -> list[str]:
    """Every registered teleoperation controller."""
    from ..controllers import controller_names  # lazy: the registry loads Numba

    return controller_names(teleoperation_only=True)


@app.command(cls=RegistryHelpCommand)
def compare(
    scenario: str = typer.Argument(..., help="Built-in scenario name or path to a TOML file."),
    controllers: str = typer.Option("", "--controllers", "-c", metavar="NAME,NAME...",
                                    help="Comma-separated controller names, from " + CONTROLLERS_PLACEHOLDER
                                    + " (default: every teleoperation controller)."),
    set_: Optional[List[str]] = typer.Option(None, "--set", metavar=SET_METAVAR, help=SET_HELP),
    trace: Optional[List[Path]] = typer.Option(None, "--trace", metavar="TRACE.parquet",
                                               help="Add a saved trace (e.g. a live run) to the comparison (repeatable)."),
    out: Optional[Path] = typer.Option(None, "--out", metavar="DIR", help="Output folder (default out/<scenario>/compare)."),
    as_json: bool = typer.Option(False, "--json", help=_json_help(
        "metrics keyed by controller", "metrics.json, compare.png, <controller>.parquet per simulated controller")),
    engine: str = typer.Option("auto", "--engine", metavar="ENGINE", help=ENGINE_HELP),
    fmt: str = format_option(),
    style: Optional[str] = style_option(),
):
    """Run several controllers on one scenario: table, overlay figure, metrics.json keyed by controller."""
    from ..analysis.metrics import metrics  # lazy: the metrics (NumPy)
    from ..analysis.plots import compare_figure  # lazy: matplotlib
    from ..trace.trace import read_trace  # lazy: Numba (the controller registry)

    sc = _load(scenario, set_)
    names = split_names(controllers) if controllers else controller_list()
    engine = _engine(engine)
    fmt, style = check_figure_options(fmt, style)
    extra = [read_trace(p) for p in trace or []]
    out = out or Path("out") / sc.name / "compare"
    check_output_dir(out)
    traces = _simulate_checked(sc, names, engine)
    labels = list(names)
    for p, tr in zip(trace or [], extra):
        labels.append(f"{tr.controller} ({tr.source}: {p.stem})")
        traces.append(tr)
    rows = {lab: metrics(tr) for lab, tr in zip(labels, traces)}
    prov = _with_engine(provenance([sc]), traces)
    if trace:
        prov["traces"] = [str(p) for p in trace]
    doc = document(prov, "metrics", rows)
    with stage_outputs(out) as tmp:
        for name, tr in zip(names, traces):  # only what this command simulated
            tr.to_parquet(tmp / f"{name}.parquet")
        write_json(tmp / "metrics.json", doc)
        compare_figure(traces, tmp / f"compare.{fmt}", title=f"{sc.name}: {', '.join(labels)}", labels=labels, style=style)
    if as_json:
        print(json.dumps(doc, indent=2))
    else:
        console.print(metrics_table(rows, title=f"{sc.name}: {sc.simulation.duration_s:g} s"))
    _wrote(out, ["metrics.json", f"compare.{fmt}", *(f"{n}.parquet" for n in names)], as_json)


# short_help: the list of commands would cut the docstring at its first ". " ("Fig. 5")
@app.command(short_help="Regenerate the paper's figures, results table and claim checks.")
def reproduce(
    out: Path = typer.Option(Path("out/reproduce"), "--out", metavar="DIR", help="Output folder (results.md, results.json, figures/)."),
    quick: bool = typer.Option(False, "--quick", help="Shorter stability sweep (3 delays, 15 s runs)."),
    fmt: str = format_option(),
    style: Optional[str] = style_option(),
):
    """Regenerate the paper's Fig. 5, 6, 8, 9 equivalents, the results table and the claim checks."""
    from ..paper.report import reproduce as run_reproduction  # lazy: Numba and matplotlib
    from ..scenario.loader import builtin_names, load_scenario  # lazy: pydantic

    fmt, style = check_figure_options(fmt, style)
    # the report runs built-in scenarios (with the overrides results.md states): all of them, by name
    prov = provenance([load_scenario(n) for n in builtin_names()])
    with stage_outputs(out) as tmp:
        path = run_reproduction(tmp, progress=lambda m: console.print(f"  {m}", highlight=False), quick=quick,
                                provenance=prov, schema_version=SCHEMA_VERSION, fig_format=fmt, style=style)
    console.print(f"wrote {out / path.name} and {out}/figures/", highlight=False)


@app.command()
def scenarios():
    """List the built-in scenarios."""
    from ..scenario.loader import builtin_names, load_scenario  # lazy: pydantic

    table = Table(title="built-in scenarios")
    table.add_column("name", overflow="fold")
    table.add_column(escape("duration [s]"), justify="right", overflow="fold")  # plain text, not Rich markup
    table.add_column("controller", overflow="fold")
    table.add_column("description")
    for name in builtin_names():
        sc = load_scenario(name)
        table.add_row(escape(name), f"{sc.simulation.duration_s:g}", escape(sc.controller), escape(sc.description))
    console.print(table)


@app.command()
def controllers():
    """List the registered controllers."""
    from ..controllers import CONTROLLERS  # lazy: the registry loads Numba

    table = Table(title="controllers")
    for col in ("name", "transmits", "paper", "what it is"):
        table.add_column(col)
    for a in CONTROLLERS.values():
        table.add_row(*(escape(x) for x in (a.name, a.transmits, a.paper, a.summary)))
    console.print(table)


@app.command()
def show(
    scenario: str = typer.Argument(..., help="Built-in scenario name or path to a TOML file."),
    set_: Optional[List[str]] = typer.Option(None, "--set", metavar=SET_METAVAR, help=SET_HELP),
):
    """Print the fully resolved scenario as TOML (a valid scenario file)."""
    from ..scenario.loader import to_toml  # lazy: pydantic

    print(to_toml(_load(scenario, set_)), end="")


@app.command()
def export(
    trace: Path = typer.Argument(..., help="A trace.parquet written by passivelink, or a run folder holding one."),
    to: str = typer.Option("csv", "--to", metavar="FORMATS", help="csv, mat or mcap (comma-separated for several)."),
    out: Optional[Path] = typer.Option(None, "--out", metavar="DIR", help="Output folder (default: next to the trace)."),
):
    """Export a saved trace to CSV (its units in <stem>.units.csv beside it), MATLAB .mat and/or MCAP
    (ROS 2 messages, one topic per signal group)."""
    from ..trace.trace import read_trace  # lazy: Numba (the controller registry)
    from ..trace.units import units_sidecar  # lazy: as read_trace

    kinds = _exports(to)
    if trace.is_dir():
        if not (trace / "trace.parquet").is_file():
            raise CliError(f"TRACE {str(trace)!r}: a folder without trace.parquet; give a trace file or a run folder")
        trace = trace / "trace.parquet"
    tr = read_trace(trace)
    out = out or trace.parent
    with stage_outputs(out) as tmp:  # made first, then renamed into `out`
        for k in kinds:
            _export_to(tr, k, tmp / f"{trace.stem}.{k}")
    for k in kinds:
        path = out / f"{trace.stem}.{k}"
        console.print(f"wrote {path}" + (f", {units_sidecar(path)}" if k == "csv" else ""), highlight=False)


# The live and sweep commands are defined in their own modules (which do not import this one) and
# added after the commands above, so `passivelink --help` lists them in that order.
live_cmd.register(app)
sweep_cmd.register(app)
maps_cmd.register(app)
warmup_cmd.register(app)
device_cmd.register(app)


# `run`'s output process when main() forked it before parsing (_fork_early); run() takes it
_EARLY: dict = {}


def _fork_early(args: list[str]) -> None:
    """Fork the figure's output process of `run` before Typer parses the command line (its pydantic
    coercion and then NumPy cost ~0.15 s that the child, importing NumPy and matplotlib, need not
    wait for). A guess from the words alone, which run() checks: a wrong one costs a fork, never a
    wrong output."""
    if not args or args[0] != "run" or any(a in ("-h", "--help", "--no-figure") for a in args[1:]):
        return
    from .output_process import OutputProcess  # lazy: what forking needs (pickle, tempfile)

    _EARLY["worker"] = OutputProcess.start("figure")


# set by `run` once its outputs are in place and printed (main() may then end the process at once)
_DONE: dict = {}


def _quick_exit(code) -> None:
    """End the program now that `run` has written and printed everything: the interpreter's own
    teardown (every module and object freed one by one: ~0.05-0.08 s CPU after a run, measured)
    does nothing a finished process needs. The atexit handlers still run and the standard streams
    are flushed; with another thread alive, or a stream that cannot be flushed, the normal exit."""
    import atexit
    import os
    import threading

    if threading.active_count() > 1:
        return
    atexit._run_exitfuncs()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (OSError, ValueError):
        return
    os._exit(code if isinstance(code, int) else 0 if code is None else 1)


def main(argv=None, *, exit_quickly: bool = False):
    """The CLI on `argv` (default: sys.argv[1:]). exit_quickly (the console script only,
    `program`): end the process at once after a successful `run` (_quick_exit)."""
    import gc

    entry = exit_quickly and argv is None
    args = list(sys.argv[1:] if argv is None else argv)
    single_threaded_blas()  # before NumPy loads, here or in the forked child
    previous = raise_gc_threshold()  # before the fork: the child imports as much
    _fork_early(args)
    try:
        run_cli(app, args)
    except SystemExit as exc:
        if entry and _DONE.pop("run", False) and exc.code in (0, None):
            _quick_exit(exc.code)
        raise
    finally:
        worker = _EARLY.pop("worker", None)
        if worker is not None:  # not taken by run() (bad usage, or the guess was wrong): ended
            worker.close()
        gc.set_threshold(*previous)


def program():
    """The `passivelink` console script: main(), ending the process at once after a successful
    `run` (_quick_exit skips the interpreter's teardown, and with it any `finally` of code that
    called main() -- so only here, where no such code is around: `python -m passivelink` and
    callers of main() end normally)."""
    main(exit_quickly=True)


if __name__ == "__main__":
    main()
