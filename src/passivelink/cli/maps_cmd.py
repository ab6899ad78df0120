"""`passivelink zwidth` and `passivelink transparency`: stability/passivity maps and displayed impedance (issue 11).

Module-level imports stay light (typer only): pydantic, Numba, pyarrow, scipy and matplotlib load
inside the commands.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import List, Optional

import typer
from rich.markup import escape
from rich.table import Table

from ..core.io import atomic_write, json_safe, write_json
from .common import (CONTROLLER_HELP, SCHEMA_VERSION, SET_HELP, SET_METAVAR, CliError, RegistryHelpCommand, console,
                     err_console, provenance)
from .sweep_cmd import _check_scheduler

DELAY_HELP = "Constant one-way delays [s], comma-separated (each way), e.g. 0,0.05,0.1,0.2."
RANGE_HELP = "start:stop:step (stop included) or v1,v2,..."


def register(app: typer.Typer) -> None:
    """Add `zwidth` and `transparency` to the CLI (cli/main.py calls this)."""
    app.command(cls=RegistryHelpCommand)(zwidth)
    app.command(cls=RegistryHelpCommand)(transparency)


def _names(values: list[str] | None, default: str) -> list[str]:
    names = [n.strip() for v in values or [] for n in v.split(",") if n.strip()]
    return names or [default]


def _numbers(text: str, option: str) -> list[float]:
    out = []
    for item in text.split(","):
        item = item.strip()
        try:
            v = float(item)
        except ValueError:
            raise CliError(f"{option} {item!r}: not a number (expected {DELAY_HELP if option == '--delay' else RANGE_HELP})") from None
        if not math.isfinite(v):
            raise CliError(f"{option} {item!r}: must be finite")
        out.append(v)
    return out


def _range(text: str, option: str) -> list[float]:
    """RANGE_HELP values, parsed like `sweep --grid` (sweep/grid.parse_grid)."""
    from ..sweep.grid import GridError, parse_grid  # lazy: pydantic

    try:
        ax = parse_grid(f"x={text}")
    except GridError as exc:
        raise CliError(f"{option} {text!r}: {str(exc).split(': ', 1)[-1]}") from None
    if any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in ax.values):
        raise CliError(f"{option} {text!r}: expected numbers ({RANGE_HELP})")
    return sorted(float(v) for v in ax.values)


def _progress_bar(label: str):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn  # lazy: only while a map runs

    return Progress(TextColumn(f"[bold]{label}[/] {{task.description}}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), console=err_console, transient=False)


def _check_common(workers, scheduler):
    if workers is not None and workers < 1:
        raise CliError(f"--workers {workers}: must be >= 1")
    if workers is not None and scheduler:
        raise CliError("--workers applies to local runs; with --scheduler the cluster's workers decide")
    if scheduler:
        if "://" not in scheduler:
            raise CliError(f"--scheduler {scheduler!r}: expected an address such as tcp://HOST:PORT")
        _check_scheduler(scheduler)


def zwidth(
    scenario: str = typer.Argument(..., help="Built-in scenario name or path to a TOML file."),
    controller: Optional[List[str]] = typer.Option(None, "--controller", "-c", metavar="NAME[,NAME...]",
                                                   help=CONTROLLER_HELP.replace("Controller:", "Controller(s), comma-separated:")),
    delay: str = typer.Option("0", "--delay", metavar="S[,S...]", help=DELAY_HELP),
    k: Optional[str] = typer.Option(None, "--k", metavar="RANGE",
                                    help="Environment stiffness K [N/m]: " + RANGE_HELP + " (default 0:20000:1000)."),
    b: Optional[str] = typer.Option(None, "--b", metavar="RANGE",
                                    help="Environment damping B [N s/m]: " + RANGE_HELP + " (default 0:20:2)."),
    device: bool = typer.Option(False, "--device", help="Map the master device instead: its viscosity "
                                "(--viscosity) and mass (--mass) at the scenario's environment."),
    viscosity: Optional[str] = typer.Option(None, "--viscosity", metavar="RANGE",
                                            help="With --device: master viscosity b [N s/m]: " + RANGE_HELP + " (default 0:20:1)."),
    mass: Optional[str] = typer.Option(None, "--mass", metavar="RANGE",
                                       help="With --device: master mass m [kg]: " + RANGE_HELP + " (default 0.005,0.01,0.02,0.05)."),
    refine: int = typer.Option(6, "--refine", help="Bisection steps on K at every change of verdict along a grid column."),
    workers: Optional[int] = typer.Option(None, "--workers", help="Local threads (default: all cores)."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", metavar="ADDRESS", help="Run on a Dask cluster, e.g. tcp://HOST:PORT."),
    out: Optional[Path] = typer.Option(None, "--out", metavar="DIR", help="Output folder (default out/<scenario>/zwidth)."),
    set_: Optional[List[str]] = typer.Option(None, "--set", metavar=SET_METAVAR, help=SET_HELP),
    json_out: bool = typer.Option(False, "--json", help="Print summary.json to stdout instead of the table."),
    no_plots: bool = typer.Option(False, "--no-plots", help="Skip the figure."),
):
    """Z-width: the environments (K, B) each controller renders stably and passively at each delay,
    under sampled control (grid + bisection): zwidth.png, results.parquet, summary.json.
    With --device: the master devices (viscosity, mass) that render the scenario's environment."""
    from ..scenario.loader import load_scenario  # lazy: pydantic

    if refine < 0:
        raise CliError(f"--refine {refine}: must be >= 0")
    _check_common(workers, scheduler)
    if device and (k is not None or b is not None):
        raise CliError("--k/--b vary the environment; with --device give --viscosity and --mass")
    if not device and (viscosity is not None or mass is not None):
        raise CliError("--viscosity/--mass vary the device: add --device")
    base = load_scenario(scenario, set_)
    delays = _numbers(delay, "--delay")
    if device:
        k_values, b_values = _range(viscosity or "0:20:1", "--viscosity"), _range(mass or "0.005,0.01,0.02,0.05", "--mass")
    else:
        k_values, b_values = _range(k or "0:20000:1000", "--k"), _range(b or "0:20:2", "--b")
    axes = "device" if device else "environment"
    from ..maps.zwidth import check_ranges, zwidth_map  # lazy: Numba

    names = _names(controller, base.controller)
    check_ranges(base, names, delays, k_values, b_values, axes)  # every input error before the bar
    out = out or Path("out") / base.name / "zwidth"
    with _progress_bar("zwidth") as bar:
        tasks = {}

        def progress(label, done, total):
            if label not in tasks:
                tasks[label] = bar.add_task(label, total=total)
            bar.update(tasks[label], completed=done)

        zmap = zwidth_map(base, names, delays, k_values, b_values, refine=refine, scheduler=scheduler,
                          workers=workers, progress=progress, axes=axes)
    _write_zwidth(zmap, out, no_plots, json_out, provenance([base]))


def _write_zwidth(zmap, out: Path, no_plots: bool, json_out: bool, prov: dict):
    import pyarrow.parquet as pq  # lazy: pyarrow

    from ..maps.zwidth import runs_table, summary  # lazy: Numba

    doc = {"schema_version": SCHEMA_VERSION, "provenance": prov, **summary(zmap)}
    table = runs_table(zmap)
    out.mkdir(parents=True, exist_ok=True)
    paths = [atomic_write(out / "results.parquet", lambda p: pq.write_table(table, p)),
             write_json(out / "summary.json", doc)]
    if not no_plots:
        from ..maps.plots import zwidth_figure  # lazy: matplotlib

        paths.append(zwidth_figure(zmap, out / "zwidth.png"))
    if json_out:
        print(json.dumps(doc, indent=2))
    else:
        console.print(_zwidth_table(doc))
        console.print(f"{doc['runs']} runs ({', '.join(map(str, zmap.stage_runs))} per stage) in {zmap.wall_s:.1f} s",
                      highlight=False)
    err_console.print(f"wrote {', '.join(p.name for p in paths)} in {out}", highlight=False)


def _zwidth_table(doc):
    t = Table(title=escape(f"Z-width of {doc['scenario']} at {doc['control_rate_hz']:g} Hz sampled control"
                           + ("" if doc["axes"] == "environment" else f" ({doc['y_axis']} x {doc['x_axis']})")))
    for col in ("controller", "delay [ms]", "max stable K at B=0 [N/m]", "stable [% of grid]",
                "passive, port [% of grid]", "passive, observed [% of grid]"):
        t.add_column(escape(col), justify="right", overflow="fold")
    for c, per in doc["controllers"].items():
        for d, e in per["delays"].items():
            ms = e.get("max_stable_K_at_B0_N_per_m")
            how = e.get("max_stable_K_at_B0_how")
            ks = "-" if how is None else ("none" if how == "none" else (f">= {ms:.4g}" if how == "beyond-grid" else f"{ms:.4g}"))
            fr = e["grid_fraction"]
            cells = ["-" if fr[x] is None else f"{100 * fr[x]:.0f}" for x in ("stable", "passive_port", "passive_observed")]
            t.add_row(escape(c), f"{1e3 * float(d):g}", ks, *cells)
    return t


def transparency(
    scenario: str = typer.Argument(..., help="Built-in scenario name or path to a TOML file (walls[0] is the environment)."),
    controller: Optional[List[str]] = typer.Option(None, "--controller", "-c", metavar="NAME[,NAME...]",
                                                   help=CONTROLLER_HELP.replace("Controller:", "Controller(s), comma-separated:")),
    delay: str = typer.Option("0", "--delay", metavar="S[,S...]", help=DELAY_HELP),
    rms: float = typer.Option(0.1, "--rms", help="RMS of the multisine force [N]."),
    preload: float = typer.Option(1.0, "--preload", help="Constant force holding the slave in contact [N]."),
    band: str = typer.Option("0.5:50", "--band", metavar="LO:HI", help="Excitation band and error band [Hz]."),
    period: float = typer.Option(2.0, "--period", help="Multisine period [s] (its tones: multiples of 1/period)."),
    periods: int = typer.Option(6, "--periods", help="Periods analysed (after settling and one more period)."),
    settle: float = typer.Option(2.0, "--settle", help="Preload only, before the multisine starts [s]."),
    fit_max: float = typer.Option(5.0, "--fit-max", help="Displayed K, B, M fitted over coherent tones up to this [Hz]."),
    workers: Optional[int] = typer.Option(None, "--workers", help="Local threads (default: all cores)."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", metavar="ADDRESS", help="Run on a Dask cluster, e.g. tcp://HOST:PORT."),
    out: Optional[Path] = typer.Option(None, "--out", metavar="DIR", help="Output folder (default out/<scenario>/transparency)."),
    set_: Optional[List[str]] = typer.Option(None, "--set", metavar=SET_METAVAR, help=SET_HELP),
    json_out: bool = typer.Option(False, "--json", help="Print summary.json to stdout instead of the table."),
    no_plots: bool = typer.Option(False, "--no-plots", help="Skip the figures."),
):
    """Displayed impedance Z_d = F_h/V_h (known force source: preload + multisine at the master)
    against Z_e = B + K/s of walls[0], per controller and delay: Bode figures, errors, displayed K/B/M."""
    from ..scenario.loader import load_scenario  # lazy: pydantic

    _check_common(workers, scheduler)
    parts = band.split(":")
    if len(parts) != 2:
        raise CliError(f"--band {band!r}: expected LO:HI in Hz, e.g. 0.5:50")
    lo, hi = (_numbers(p, "--band")[0] for p in parts)
    if not 0 < lo <= hi:
        raise CliError(f"--band {band!r}: need 0 < LO <= HI")
    for name, v in (("--period", period), ("--settle", settle + 1.0), ("--fit-max", fit_max), ("--rms", rms)):
        if not (math.isfinite(v) and v > 0):
            raise CliError(f"{name}: must be a finite number > 0")
    if not (math.isfinite(preload) and preload >= 0):
        raise CliError("--preload: must be a finite number >= 0 N")
    base = load_scenario(scenario, set_)
    delays = _numbers(delay, "--delay")
    from ..maps.transparency import Excitation, identification_scenario  # lazy: Numba
    from ..maps.transparency import transparency as run_transparency  # lazy: Numba

    ex = Excitation(preload_N=preload, rms_N=rms, f_min_hz=lo, f_max_hz=hi, period_s=period, settle_s=settle,
                    periods=periods)
    names = _names(controller, base.controller)
    for c in names:
        for d in delays:
            if not (math.isfinite(d) and d >= 0):
                raise CliError(f"--delay {d!r}: must be a finite number of seconds >= 0")
            identification_scenario(base, c, d, ex)  # every input error before the bar
    out = out or Path("out") / base.name / "transparency"
    with _progress_bar("transparency") as bar:
        task = bar.add_task(base.name, total=len(names) * len(delays))
        results, wall = run_transparency(base, names, delays, ex, scheduler=scheduler, workers=workers,
                                         progress=lambda done, total: bar.update(task, completed=done))
    _write_transparency(results, wall, (lo, hi), fit_max, ex, base, out, no_plots, json_out, provenance([base]))


def _write_transparency(results, wall, band, fit_max, ex, base, out, no_plots, json_out, prov):
    import numpy as np  # lazy: with pyarrow, only when writing
    import pyarrow as pa  # lazy: pyarrow
    import pyarrow.parquet as pq

    from ..maps.transparency import COHERENCE_MIN, result_summary  # lazy: Numba

    doc = {"schema_version": SCHEMA_VERSION, "provenance": prov, "scenario": base.name,
           "control_rate_hz": 1.0 / base.simulation.dt_s, "rendering": "sampled",
           "excitation": dataclasses.asdict(ex), "coherence_min": COHERENCE_MIN, "wall_s": wall,
           "results": [result_summary(r, band, fit_max) for r in results]}
    rows = {k: [] for k in ("controller", "delay_s", "freq_hz", "z_d_re", "z_d_im", "coherence", "z_e_re", "z_e_im",
                            "z_analytic_re", "z_analytic_im")}
    for r in results:
        n = r.freq_hz.shape[0]
        za = r.z_analytic if r.z_analytic is not None else np.full(n, np.nan + 0j)
        for key, vals in (("controller", [r.controller] * n), ("delay_s", [r.delay_s] * n), ("freq_hz", r.freq_hz),
                          ("z_d_re", r.z_d.real), ("z_d_im", r.z_d.imag), ("coherence", r.coherence),
                          ("z_e_re", r.z_e.real), ("z_e_im", r.z_e.imag), ("z_analytic_re", za.real),
                          ("z_analytic_im", za.imag)):
            rows[key].extend(list(vals))
    table = pa.table({k: pa.array(v) if k == "controller" else pa.array(np.asarray(v, dtype=float), from_pandas=True)
                      for k, v in rows.items()})
    out.mkdir(parents=True, exist_ok=True)
    paths = [atomic_write(out / "transparency.parquet", lambda p: pq.write_table(table, p)),
             write_json(out / "summary.json", json_safe(doc))]
    if not no_plots:
        from ..maps.plots import bode_figure  # lazy: matplotlib

        for c in dict.fromkeys(r.controller for r in results):
            paths.append(bode_figure([r for r in results if r.controller == c], out / f"bode-{c}.png",
                                     title=f"{c} on {base.name}: displayed impedance at "
                                           f"{1 / base.simulation.dt_s:g} Hz sampled control"))
    if json_out:
        print(json.dumps(json_safe(doc), indent=2))
    else:
        console.print(_transparency_table(doc))
    err_console.print(f"wrote {', '.join(p.name for p in paths)} in {out}", highlight=False)


def _transparency_table(doc):
    t = Table(title=escape(f"Displayed impedance on {doc['scenario']} ({doc['control_rate_hz']:g} Hz sampled)"))
    for col in ("controller", "delay [ms]", "coherent tones", "median |Zd-Ze|/|Ze|", "K_d [N/m]", "B_d [N s/m]",
                "M_d [kg]", "median |Zd-analytic|/|analytic|", "contact lost [rows]"):
        t.add_column(escape(col), justify="right", overflow="fold")

    def fmt(v):
        return "-" if v is None else f"{v:.3g}"

    for r in doc["results"]:
        d = r["displayed"]
        an = r.get("analytic_error")
        t.add_row(escape(r["controller"]), f"{1e3 * r['delay_s']:g}",
                  "diverged" if r["diverged"] else f"{r['coherent_tones']}/{r['tones_in_band']}",
                  fmt(r["transparency_error"]["median"]), fmt(d["stiffness_N_per_m"]), fmt(d["damping_Ns_per_m"]),
                  fmt(d["mass_kg"]), "-" if an is None else fmt(an["median"]), str(r["contact_lost_rows"]))
    return t
