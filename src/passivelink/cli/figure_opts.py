"""--format and --style, shared by the commands that draw (run, compare, sweep, reproduce).

Only typer at module level (cli start-up rule, cli/main.py); matplotlib is imported when a figure
option is checked, which happens before anything runs, so a bad value is a one-line error (exit 2)
with nothing written.
"""

from __future__ import annotations

from typing import Optional

import typer

from .common import CliError

FORMAT_HELP = "Figure file format: png (default), svg or pdf."
STYLE_HELP = ("Matplotlib style for the figures: a style name (e.g. seaborn-v0_8-paper, ggplot) or a "
              ".mplstyle file of rcParams.")


def format_option() -> str:
    return typer.Option("png", "--format", metavar="png|svg|pdf", help=FORMAT_HELP)


def style_option() -> Optional[str]:
    return typer.Option(None, "--style", metavar="FILE|NAME", help=STYLE_HELP)


def check_figure_options(fmt: str, style: str | None) -> tuple[str, str | None]:
    """(format, style) validated; CliError naming the option and what is allowed."""
    if fmt == "png" and style is None:  # the defaults: no need to load matplotlib (live starts sooner)
        return fmt, style
    from ..analysis.plots import FigureStyleError, check_format, check_style  # lazy: matplotlib

    try:
        return check_format(fmt), check_style(style)
    except FigureStyleError as exc:
        raise CliError(str(exc)) from None
