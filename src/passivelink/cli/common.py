"""Helpers shared by CLI commands: clean errors, tables, output folders."""

from __future__ import annotations

import sys
import types
import warnings

import typer
from rich.console import Console
from rich.table import Table

from ..core.io import write_json  # noqa: F401  (re-exported for the commands)

try:  # recent Typer vendors click as typer._click (imported by typer itself); older Typer uses click
    from typer._click import exceptions as _cx
except ImportError:
    from click import exceptions as _cx

console = Console()
err_console = Console(stderr=True)

SET_HELP = "Override a scenario field, e.g. --set channel.forward.delay.value_s=0.2 (repeatable)."


class CliError(Exception):
    """Bad input: printed as one line, exit code 2."""


def input_errors():
    """The exception types that mean bad user input (one-line message, exit 2)."""
    # lazy: these modules load pydantic and Numba; run_cli calls this only for an exception that got
    # past its Typer clauses, so --help, usage errors and light commands do not pay for them
    from ..controllers import UnknownController
    from ..channel.models import ChannelInputError
    from ..scenario.loader import ScenarioError
    from ..trace.trace import TraceError

    return (CliError, ScenarioError, UnknownController, ChannelInputError, TraceError)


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

    table = Table(title=title or None)
    table.add_column("metric")
    for name in rows:
        table.add_column(name, justify="right")
    for key, label, scale in METRIC_LABELS:
        if key in _NOT_IN_TABLES:
            continue
        cells = []
        for m in rows.values():
            v = m.get(key)
            if scale is not None and isinstance(v, float):
                v = v * scale
            cells.append(format_metric(v))
        table.add_row(label, *cells)
    return table




def exit_error(msg: str) -> None:
    err_console.print(f"error: {msg}", highlight=False, markup=False, soft_wrap=True)
    raise SystemExit(2)


def run_cli(app: typer.Typer, argv=None) -> None:
    """Run the Typer app; bad input becomes one line on stderr and exit code 2."""
    cx = _click_exceptions()
    try:
        app(args=argv, standalone_mode=False)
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
        err_console.print("interrupted")
        raise SystemExit(130) from None
    sys.exit(0)


def _click_exceptions():
    """The exception classes Typer raises: recent Typer vendors click as typer._click and defines
    Exit/Abort itself; older Typer re-exports click's."""
    ns = types.SimpleNamespace(**{k: getattr(_cx, k) for k in dir(_cx) if not k.startswith("_")})
    ns.Exit, ns.Abort = typer.Exit, typer.Abort
    return ns


def catch_warnings():
    ctx = warnings.catch_warnings(record=True)
    return ctx
