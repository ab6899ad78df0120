"""`passivelink sweep`: every grid point x controller x seed, metrics per run (issue 4).

Module-level imports stay light (typer only): pydantic, Numba, pyarrow, matplotlib and Dask load
inside the command, so the start-up of every other command does not pay for them.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import List, Optional

import typer

from ..core.io import check_output_dir, stage_outputs
from .common import (CONTROLLER_HELP, SCHEMA_VERSION, SET_HELP, SET_METAVAR, CliError, RegistryHelpCommand, console,
                     err_console, provenance)
from .figure_opts import check_figure_options, format_option, style_option

GRID_HELP = ("Swept scenario key: KEY=start:stop:step (stop included) or KEY=v1,v2,...; "
             "KEY1+KEY2=... sets several keys to each value (repeatable; the last varies fastest).")


def _controllers(values: list[str] | None, default: str) -> list[str]:
    names = [n.strip() for v in values or [] for n in v.split(",") if n.strip()]
    return names or [default]


def _trace_runs(values: list[str] | None) -> tuple[int, ...]:
    out = []
    for v in values or []:
        for item in v.split(","):
            item = item.strip()
            if not item:
                continue
            try:
                out.append(int(item))
            except ValueError:
                raise CliError(f"--trace-run {item!r}: expected run numbers, e.g. 0,5,17") from None
    return tuple(out)


def register(app: typer.Typer) -> None:
    """Add `sweep` to the CLI (cli/main.py calls this)."""
    app.command(cls=RegistryHelpCommand)(sweep)


def sweep(
    scenario: str = typer.Argument(..., metavar="SCENARIO", help="Built-in scenario name or path to a TOML file."),
    controller: Optional[List[str]] = typer.Option(None, "--controller", "-c", metavar="NAME[,NAME...]",
                                                   help=CONTROLLER_HELP.replace("Controller:", "Controller(s), repeat or comma-separate:")),
    grid: Optional[List[str]] = typer.Option(None, "--grid", metavar="KEY=VALUES", help=GRID_HELP),
    seeds: int = typer.Option(1, "--seeds", metavar="N", help="Runs per grid point; run s uses seed = scenario seed + s."),
    workers: Optional[int] = typer.Option(None, "--workers", metavar="N", help="Local threads (default: all cores)."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", metavar="ADDRESS", help="Run on a Dask cluster, e.g. tcp://HOST:PORT."),
    out: Optional[Path] = typer.Option(None, "--out", metavar="DIR", help="Output folder (default out/<scenario>/sweep)."),
    set_: Optional[List[str]] = typer.Option(None, "--set", metavar=SET_METAVAR, help=SET_HELP),
    trace_run: Optional[List[str]] = typer.Option(None, "--trace-run", metavar="N[,N...]",
                                                  help="Also keep the full trace of these run numbers (comma-separated)."),
    chunk: Optional[int] = typer.Option(None, "--chunk", metavar="RUNS", help="Runs per chunk (default: about 2 M steps)."),
    no_plots: bool = typer.Option(False, "--no-plots", help="Skip the figures."),
    fmt: str = format_option(),
    style: Optional[str] = style_option(),
):
    """Sweep a scenario over a grid x seeds: results.parquet/csv, summary.json, heatmaps, distributions."""
    from ..scenario.loader import load_raw, validate  # lazy: pydantic
    from ..sweep.grid import parse_grids  # lazy: pydantic

    if workers is not None and workers < 1:
        raise CliError(f"--workers {workers}: must be >= 1")
    if workers is not None and scheduler:
        raise CliError("--workers applies to local runs; with --scheduler the cluster's workers decide")
    if chunk is not None and chunk < 1:
        raise CliError(f"--chunk {chunk}: must be >= 1")
    if scheduler and "://" not in scheduler:
        raise CliError(f"--scheduler {scheduler!r}: expected an address such as tcp://HOST:PORT")
    figure_opts = None if no_plots else check_figure_options(fmt, style)
    raw = load_raw(scenario, set_)
    axes = parse_grids(grid)
    from ..sweep.runner import plan_sweep  # lazy: Numba

    base = validate(raw)  # the base scenario itself must be valid too
    plan = plan_sweep(raw, axes, _controllers(controller, base.controller), seeds,
                      trace_runs=_trace_runs(trace_run), name=base.name)
    for msg in plan.warnings:
        err_console.print(f"warning: {msg}", highlight=False, markup=False)
    out = out or Path("out") / base.name / "sweep"
    check_output_dir(out)  # before the sweep runs: its results must have somewhere to go
    if scheduler:
        _check_scheduler(scheduler)  # before the progress bar: a refused address fails now, not in 30 s
    from ..sweep.results import ResultsWriter  # lazy: pyarrow

    # The rows go to disk chunk by chunk as the sweep runs (memory flat in the number of runs),
    # into the staging folder: `out` gets every file or, on an error, none.
    with stage_outputs(out) as tmp:
        with ResultsWriter(plan, tmp) as writer:
            res = _run_with_progress(plan, scheduler, workers, chunk, sink=writer)
            table_paths = writer.close(res)
        paths, summ = _write(res, tmp, table_paths, figure_opts, provenance([base]))
        paths = [out / p.relative_to(tmp) for p in paths]
    _report(res, summ, out, paths)


SCHEDULER_PROBE_S = 5.0


def _check_scheduler(address: str, timeout_s: float = SCHEDULER_PROBE_S) -> None:
    """Open (and close) a TCP connection to a tcp://, tls://, ws:// or wss:// scheduler address: a
    refused or unreachable address is a one-line error at once (Dask's Client retries for 30 s).
    Other schemes are left to Dask."""
    import socket  # lazy: only with --scheduler
    from urllib.parse import urlsplit

    parts = urlsplit(address)
    if parts.scheme not in ("tcp", "tls", "ws", "wss"):
        return
    try:
        host, port = parts.hostname, parts.port
    except ValueError:  # a port that is not a number (or out of range)
        raise CliError(f"--scheduler {address!r}: expected an address such as tcp://HOST:PORT") from None
    if not host or port is None:
        return  # Dask's defaults apply (e.g. tcp://HOST is port 8786)
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
    except OSError as exc:
        raise CliError(f"--scheduler {address!r}: cannot connect ({exc.strerror or exc})") from None


def _run_with_progress(plan, scheduler, workers, chunk, sink=None):
    # lazy: rich.progress (~9 ms), needed only while a sweep runs
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                               TimeRemainingColumn)

    from ..sweep.runner import run_sweep  # lazy: Numba

    total = plan.n_runs
    where = scheduler or "local"
    if plan.plant_objects:  # say so: these runs do not go through the batch engine
        where += ", MuJoCo runs one per task in worker processes, not the batch engine"
    columns = (TextColumn("[bold]sweep[/] {task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[rate]}"), TimeElapsedColumn(), TextColumn("ETA"),
               TimeRemainingColumn())
    with Progress(*columns, console=err_console, transient=False) as bar:
        task = bar.add_task(f"{plan.scenario} ({where})", total=total, rate="")
        t0 = [None]

        def progress(done, steps):
            if t0[0] is None:
                t0[0] = time.perf_counter(), done, steps
                bar.update(task, completed=done)
                return
            dt = time.perf_counter() - t0[0][0]
            rate = ""
            if dt > 0:
                rate = f"{(done - t0[0][1]) / dt:,.0f} runs/s, {(steps - t0[0][2]) / dt / 1e6:.1f} M steps/s"
            bar.update(task, completed=done, rate=rate)

        def interrupted():
            err_console.print("interrupt: finishing the chunk in flight, then writing what is done "
                              "(Ctrl-C again to abort)", highlight=False)

        return run_sweep(plan, scheduler=scheduler, workers=workers, chunk_runs=chunk,
                         progress=progress, handle_sigint=True, on_interrupt=interrupted, sink=sink)


def _write(res, tmp: Path, paths: list[Path], figure_opts: tuple[str, str | None] | None,
           prov: dict) -> tuple[list[Path], dict]:
    """summary.json, kept traces and (unless figure_opts is None, --no-plots) the figures in
    figure_opts = (format, style), in the staging folder `tmp` next to the results table `paths`."""
    from ..analysis.metrics import M_DIVERGED  # lazy: Numba
    from ..sweep.results import summary, write_results  # lazy: pyarrow
    from ..trace.trace import Trace  # lazy: Numba

    summ = summary(res)
    paths = paths + write_results(res, tmp, head={"schema_version": SCHEMA_VERSION, "provenance": prov}, summ=summ)[-1:]
    for i, arr in sorted(res.traces.items()):
        _, ctrl, _ = res.plan.runs[i]
        sc = res.plan.run_scenario(i)
        extra = {}
        if sc.simulation.dof > 1:  # the n-DOF columns of the controller's variant (x_m.0, ...)
            from ..controllers import get_controller

            extra["columns"] = get_controller(ctrl).for_mode(sc.passivity.mode).columns_for(sc.simulation.dof)
        tr = Trace(array=arr, scenario=sc, controller=ctrl,
                   diverged=bool(res.trace_metrics[i][M_DIVERGED] > 0.5), **extra)
        paths.append(tr.to_parquet(tmp / "traces" / f"run-{i}.parquet"))
    if figure_opts is not None:
        from ..sweep.plots import write_figures  # lazy: matplotlib, skipped with --no-plots

        paths += write_figures(res, tmp, *figure_opts)
    return paths, summ


def _report(res, summ: dict, out: Path, paths: list[Path]) -> None:
    from ..sweep.results import summary_table

    console.print(summary_table(res, summ))
    rate = res.steps / res.wall_s / 1e6 if res.wall_s > 0 else float("nan")
    console.print(f"{res.n_done}/{res.plan.n_runs} runs in {res.wall_s:.2f} s ({rate:.1f} M scenario-steps/s); "
                  f"wrote {', '.join(str(p.relative_to(out)) for p in paths)} in {out}", highlight=False)
    if res.interrupted:
        console.print(f"interrupted: kept the {res.n_done} finished runs of {res.plan.n_runs}", highlight=False)
        raise SystemExit(130)
