"""`passivelink warmup`: compile ahead (fill Numba's on-disk cache) so the first real run is fast.

Module-level imports stay light (typer only, as for every command module: cli/main.py imports
this one on every invocation); Numba loads inside the command.
"""

from __future__ import annotations

import time

import typer

from .common import CONTROLLERS_PLACEHOLDER, CliError, RegistryHelpCommand, split_names, status_line


def register(app: typer.Typer) -> None:
    """Add `warmup` to the CLI (cli/main.py calls this)."""
    app.command(cls=RegistryHelpCommand)(warmup)


def warmup(
    controllers: str = typer.Option("", "--controllers", "-c", metavar="NAME,NAME...",
                                    help="Comma-separated controller names, from " + CONTROLLERS_PLACEHOLDER
                                    + " (default: all)."),
    parts: str = typer.Option("run,batch,live", "--parts", metavar="PART,PART...",
                              help="What to compile: run (the single-run loops of the built-in scenarios' devices: run, compare), batch (the "
                                   "batch kernel: sweep, reproduce), live (the live node's halves)."),
):
    """Compile every controller's engines into the Numba cache now, so the first run does not.

    With an empty cache the first `run` of a controller compiles its loop (several seconds) and its
    first sweep the batch kernel (tens of seconds); every controller and part takes minutes once.
    What is cached already is only loaded.
    """
    from ..controllers import controller_names, get_controller  # lazy: Numba
    from ..core.jitcache import configure_cache
    from ..engine.warmup import PARTS, warm_up

    names = split_names(controllers) if controllers else controller_names()
    for n in names:
        get_controller(n)  # UnknownController: one line naming the allowed ones
    chosen = tuple(p.strip() for p in parts.split(",") if p.strip())
    for p in chosen:
        if p not in PARTS:
            raise CliError(f"--parts {p!r} is unknown; allowed: {', '.join(PARTS)}")
    if not chosen:
        raise CliError(f"--parts: give at least one of {', '.join(PARTS)}")
    cache = configure_cache()
    status_line(f"warming up {len(names)} controller(s) x {', '.join(chosen)} into {cache}")
    t0 = time.perf_counter()
    warm_up(names, chosen, progress=lambda w: status_line(
        f"  {w.controller or '-':14s} {w.part:6s} {w.seconds:6.1f} s" + (f"  ({w.variant})" if w.variant else "")))
    print(f"warm: {len(names)} controller(s) x {len(chosen)} part(s) in {time.perf_counter() - t0:.1f} s")
