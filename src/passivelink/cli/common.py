"""Helpers shared by CLI commands: clean errors, exit codes, tables, provenance of output files."""

from __future__ import annotations

import hashlib
import json
import os
import shlex
import signal
import sys
import types
import warnings

import typer
import typer.core
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from ..core.io import write_json  # noqa: F401  (re-exported for the commands)

try:  # recent Typer vendors click as typer._click (imported by typer itself); older Typer uses click
    from typer._click import exceptions as _cx
except ImportError:
    from click import exceptions as _cx

# Not a terminal (piped, redirected): no wrapping at 80 columns, no numbers cut to "…" (tables are
# printed as wide as they need; see metrics_table); a terminal keeps Rich's width detection.
console = Console() if sys.stdout.isatty() else Console(width=10_000)
err_console = Console(stderr=True)

SET_HELP = "Override a scenario field, e.g. --set channel.forward.delay.value_s=0.2 (repeatable)."
SET_METAVAR = "KEY=VALUE"

# Schema of every JSON file the CLI writes (metrics.json, compare's metrics.json, sweep summary.json,
# reproduce results.json); bump it when a file's layout changes. See docs/metrics.md.
SCHEMA_VERSION = 1
# The command line of this invocation (set by run_cli), recorded in the files' provenance.
_ARGV: list[str] = []

# In an option's help, replaced by the registered controller names when the help is shown
# (RegistryHelpCommand): the registry loads Numba, which `--help` must not pay for at start-up.
CONTROLLERS_PLACEHOLDER = "{controllers}"
CONTROLLER_HELP = "Controller: " + CONTROLLERS_PLACEHOLDER + " (default: the scenario's)."


class RegistryHelpCommand(typer.core.TyperCommand):
    """A command whose option help may name the controller registry's choices (CONTROLLERS_PLACEHOLDER)."""

    def format_help(self, ctx, formatter):
        from ..controllers import controller_names  # lazy: Numba (~0.6 s), only when this help is shown

        names = ", ".join(controller_names())
        for p in self.params:
            text = getattr(p, "help", None)
            if text and CONTROLLERS_PLACEHOLDER in text:
                p.help = text.replace(CONTROLLERS_PLACEHOLDER, names)
        return super().format_help(ctx, formatter)


class CliError(Exception):
    """Bad input: printed as one line, exit code 2."""


class Terminated(BaseException):
    """SIGTERM arrived: unwinds like KeyboardInterrupt (atomic writes remove their temporary file),
    then run_cli exits 143 (128 + SIGTERM)."""


def _on_sigterm(signum, frame):
    raise Terminated()


def _install_sigterm():
    """SIGTERM -> Terminated; returns the previous handler (None off the main thread, where Python
    cannot install handlers: the CLI called from a thread keeps the default)."""
    try:
        return signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:
        return None


def input_errors():
    """The exception types that mean bad user input (one-line message, exit 2)."""
    # lazy: these modules load pydantic and Numba; run_cli calls this only for an exception that got
    # past its Typer clauses, so --help, usage errors and light commands do not pay for them
    from ..controllers import UnknownController
    from ..channel.models import ChannelInputError
    from ..plants.base import PlantConfigError
    from ..scenario.loader import ScenarioError
    from ..trace.trace import TraceError
    from ..core.io import OutputPathError

    return (CliError, ScenarioError, UnknownController, ChannelInputError, TraceError, OutputPathError,
            PlantConfigError)


def warn_lines(caught):
    for w in caught:
        err_console.print(f"warning: {w.message}", highlight=False, markup=False)


def split_names(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise CliError("--controllers: give at least one name, comma-separated")
    return names


_NOT_IN_TABLES = ("peak_free_motion_feedback_rate_N_per_s", "diverged")


def metrics_table(rows: dict[str, dict], title: str = "") -> Table:
    """Metrics as rows, controllers as columns (fits a terminal for up to ~7 controllers)."""
    from ..analysis.metrics import METRIC_LABELS, format_metric  # lazy: loads Numba (~0.6 s)

    table = Table(title=escape(title) if title else None)
    table.add_column("metric", overflow="fold")
    for name in rows:
        table.add_column(escape(name), justify="right", overflow="fold")
    for key, label, scale in METRIC_LABELS:
        if key in _NOT_IN_TABLES:
            continue
        cells = []
        for m in rows.values():
            v = m.get(key)
            if scale is not None and isinstance(v, float):
                v = v * scale
            cells.append(format_metric(v, dash="–"))
        # labels carry units in brackets ([mm], [steps]): plain text, not Rich markup
        table.add_row(escape(label), *cells)
    return table


def scenario_sha256(sc) -> str:
    """sha256 of the validated scenario's canonical JSON (sorted keys, no spaces; inf as Infinity)."""
    text = json.dumps(sc.model_dump(mode="python"), sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def provenance(scenarios) -> dict:
    """What made a file: package version, the scenario(s) (name, sha256, seed), the command line.

    One scenario gives scenario/scenario_sha256/seed; several (reproduce) give `scenarios`, by name.
    """
    from .. import __version__

    scenarios = list(scenarios)
    out: dict = {"passivelink": __version__}
    if len(scenarios) == 1:
        sc = scenarios[0]
        out.update(scenario=sc.name, scenario_sha256=scenario_sha256(sc), seed=sc.simulation.seed)
    else:
        out["scenarios"] = {sc.name: {"scenario_sha256": scenario_sha256(sc), "seed": sc.simulation.seed}
                            for sc in scenarios}
    out["command"] = shlex.join(_ARGV or ["passivelink"])
    return out


def document(prov: dict, key: str, payload) -> dict:
    """A JSON document as the CLI writes it: schema_version, provenance, then `key`: payload."""
    return {"schema_version": SCHEMA_VERSION, "provenance": prov, key: payload}


def status_line(text: str) -> None:
    """One plain line on stderr. Not through Rich: a Console keeps what it printed in its buffer until
    after the flush, so a signal landing in between would print that line again with the next one."""
    sys.stderr.write(text + "\n")
    sys.stderr.flush()


def exit_error(msg: str) -> None:
    err_console.print(f"error: {msg}", highlight=False, markup=False, soft_wrap=True)
    raise SystemExit(2)


def _named_metavars(cmd):
    """Help shows `--duration DURATION` and `SCENARIO`, argparse-style, where a parameter declares no
    metavar (Typer's default is the Python type, `<float>`, `<str>`). Returns cmd."""
    for param in cmd.params:
        flag = getattr(param, "is_flag", False) or getattr(param, "count", False)
        if param.metavar is None and not flag and param.name and param.name not in ("help", "version"):
            param.metavar = param.name.upper()
    if hasattr(cmd, "commands"):  # a group (Typer's own, not a click.Group subclass)
        for sub in cmd.commands.values():
            _named_metavars(sub)
    return cmd


def run_cli(app: typer.Typer, argv=None) -> None:
    """Run the Typer app; bad input becomes one line on stderr and exit code 2.

    Exit codes: 0 done, 2 bad input, 130 interrupted (SIGINT, Ctrl-C), 143 terminated (SIGTERM).
    In non-standalone mode Typer turns KeyboardInterrupt (and `raise typer.Exit(n)` in a command)
    into a *returned* exit code, so a returned int is the exit code (commands return None).
    """
    global _ARGV
    cx = _click_exceptions()
    args = list(sys.argv[1:] if argv is None else argv)
    _ARGV = ["passivelink", *(str(a) for a in args)]
    previous = _install_sigterm()
    backend = _use_agg()
    try:
        rv = _named_metavars(typer.main.get_command(app))(args=args, standalone_mode=False)
    except cx.Exit as exc:
        raise SystemExit(exc.exit_code) from None
    except cx.Abort:
        err_console.print("aborted")
        raise SystemExit(130) from None
    except getattr(cx, "NoArgsIsHelpError", ()) as exc:
        print(exc.ctx.get_help())
        raise SystemExit(0) from None
    except cx.UsageError as exc:
        hint = f" (see '{exc.ctx.command_path} --help')" if exc.ctx is not None else ""
        exit_error(f"{exc.format_message()}{hint}")
    except input_errors() as exc:
        exit_error(str(exc))
    except KeyboardInterrupt:
        status_line("interrupted")
        raise SystemExit(130) from None
    except Terminated:
        status_line("terminated")
        raise SystemExit(143) from None
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        _restore_backend(backend)
    if isinstance(rv, int) and not isinstance(rv, bool) and rv != 0:
        if rv == 130:
            status_line("interrupted")
        raise SystemExit(rv)
    sys.exit(0)


# The collector's first threshold while a CLI command runs (CPython's default is 700 container
# allocations). Start-up builds ~10^6 objects that all stay alive (modules, classes, pydantic
# schemas, Typer's adapters): at 700 the collector ran ~130 times during one short `run` and found
# nothing, ~0.06 s CPU measured (gc.callbacks; 1 collection at this threshold, 0.014 s). Live
# nodes switch the collector off in their loop anyway (live/node.py).
CLI_GC_THRESHOLD = 50_000


def raise_gc_threshold() -> tuple[int, int, int]:
    """Set CLI_GC_THRESHOLD as the collector's first threshold; returns the previous thresholds
    (for gc.set_threshold once the command is done: main() called in-process gives them back)."""
    import gc

    previous = gc.get_threshold()
    gc.set_threshold(max(CLI_GC_THRESHOLD, previous[0]), *previous[1:])
    return previous


# NumPy's OpenBLAS starts a worker thread per core as NumPy loads, and each spins for about 2^28
# cycles (OpenBLAS's thread timeout) before it sleeps: ~0.1 s of the other core's CPU in every
# command, measured (`run --no-figure`: 0.67 -> 0.57 CPU-s; with the other core busy, 0.63 -> 0.58 s
# wall, the spinning thread no longer taking the main thread's time). The CLI's matrices are small
# (MAX_DOF-sized solves, a MuJoCo Jacobian), where OpenBLAS runs one thread anyway; Dask's workers
# set the same variable for themselves.
BLAS_THREADS_ENV = "OPENBLAS_NUM_THREADS"


def single_threaded_blas() -> None:
    """One OpenBLAS thread for this command and the processes it starts, unless the user set
    OPENBLAS_NUM_THREADS or NumPy is loaded already (main() called in a process that imported it:
    too late, and not ours to change)."""
    if "numpy" not in sys.modules:
        os.environ.setdefault(BLAS_THREADS_ENV, "1")


def _use_agg():
    """The CLI only writes figure files: matplotlib's Agg backend, whatever the environment names
    (the library never picks a backend, so a notebook keeps its own). Through MPLBACKEND, which costs
    no import at start-up; switched directly if matplotlib is already loaded (main() called in a
    process that plotted). Returns the previous MPLBACKEND, for _restore_backend."""
    previous = os.environ.get("MPLBACKEND")
    os.environ["MPLBACKEND"] = "Agg"
    if "matplotlib" in sys.modules:
        sys.modules["matplotlib"].use("Agg")
    return previous


def _restore_backend(previous) -> None:
    """Give the environment back its MPLBACKEND (main() called in-process, e.g. by tests)."""
    if previous is None:
        os.environ.pop("MPLBACKEND", None)
    else:
        os.environ["MPLBACKEND"] = previous


def _click_exceptions():
    """The exception classes Typer raises: recent Typer vendors click as typer._click and defines
    Exit/Abort itself; older Typer re-exports click's."""
    ns = types.SimpleNamespace(**{k: getattr(_cx, k) for k in dir(_cx) if not k.startswith("_")})
    ns.Exit, ns.Abort = typer.Exit, typer.Abort
    return ns


def catch_warnings():
    ctx = warnings.catch_warnings(record=True)
    return ctx
