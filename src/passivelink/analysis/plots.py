"""Figures: pure functions of traces (matplotlib, Agg backend).

`run` and `compare` figures are built on matplotlib.figure.Figure directly, without pyplot: pyplot
(its figure manager, colormaps registry and backend selection) is ~0.1 s more to import than
the figure itself and `passivelink run` does not need it. `plt` is still importable from here for
the modules that use pyplot (paper/figures.py, sweep/plots.py); it is loaded on first access.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from ..core.io import atomic_write  # noqa: E402


def __getattr__(name):
    if name == "plt":
        import matplotlib.pyplot as plt  # lazy: pyplot only for the modules that use it

        return plt
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def new_figure(nrows: int, figsize: tuple[float, float], sharex: bool = True):
    """(figure, axes) without pyplot (the figure is not registered anywhere; nothing to close)."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(nrows, 1, sharex=sharex)

MM = 1e3


def _save(fig, path, layout="fixed"):
    """Save and close. layout="fixed": fixed margins (for `run`, where constrained or tight layout
    would cost more than drawing the data, ~0.6 s); "constrained": no label clipped (reports)."""
    path = Path(path)
    if layout == "constrained":
        fig.set_layout_engine("constrained")
    else:
        fig.subplots_adjust(left=0.1, right=0.9, bottom=0.07, top=0.92, hspace=0.3)
    save_figure(fig, path, dpi=100)
    return path


def save_figure(fig, path, dpi) -> Path:
    """Write `fig` to `path` atomically (a temporary name with the same suffix, then a rename: an
    interrupt leaves the old file or none, never half a PNG) and close it."""
    try:
        return atomic_write(path, lambda p: fig.savefig(p, dpi=dpi, format=Path(path).suffix.lstrip(".") or None))
    finally:
        if "matplotlib.pyplot" in sys.modules:  # a pyplot figure is kept by pyplot until closed
            sys.modules["matplotlib.pyplot"].close(fig)


def run_figure(trace, path, title=None):
    """Position tracking, force tracking, energies/controller activity of one run."""
    t = trace.t
    fig, ax = new_figure(4, (9, 10))
    ax[0].plot(t, trace["x_m"] * MM, label="master $x_m$")
    ax[0].plot(t, trace["x_s"] * MM, label="slave $x_s$")
    if np.isfinite(trace["x_ref"]).any():
        ax[0].plot(t, trace["x_ref"] * MM, ":", color="gray", label="operator reference")
    ax[0].set_ylabel("position [mm]")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[1].plot(t, trace["f_fb"], label="felt by operator $f_{fb}$")
    ax[1].plot(t, trace["f_e"], label="environment $f_e$")
    ax[1].plot(t, trace["f_h"], alpha=0.5, lw=0.8, label="operator $f_h$")
    ax[1].set_ylabel("force [N]")
    ax[1].legend(loc="upper right", fontsize=8)
    ax[2].plot(t, trace["E_m"], label="$E_m$ (master observer)")
    ax[2].plot(t, trace["E_s"], label="$E_s$ (slave observer)")
    if np.isfinite(trace["E_Bact"]).any():
        ax[2].plot(t, trace["E_Bact"], label=r"$\int B_{act} v_m^2 dt$")
    ax[2].set_ylabel("energy [J]")
    ax[2].legend(loc="upper left", fontsize=8)
    for name, lab in (("alpha", r"$\alpha$ [N s/m]"), ("B_act", r"$B_{act}$ [N s/m]")):
        if np.isfinite(trace[name]).any():
            ax[3].plot(t, trace[name], label=lab)
    if np.isfinite(trace["beta"]).any():
        ax3b = ax[3].twinx()
        ax3b.plot(t, trace["beta"], color="C3", lw=0.8, label=r"$\beta$ [m/(N s)]")
        ax3b.set_ylabel(r"$\beta$", color="C3")
    ax[3].set_ylabel("PC activity")
    ax[3].set_xlabel("time [s]")
    if ax[3].lines:
        ax[3].legend(loc="upper left", fontsize=8)
    fig.suptitle(title or f"{trace.scenario.name} - {trace.controller}" + (" (diverged)" if trace.diverged else ""))
    return _save(fig, path)


def compare_figure(traces, path, title=None):
    """Overlay of several controllers on one scenario: position error, felt force, slave position."""
    fig, ax = new_figure(3, (9, 8))
    for i, tr in enumerate(traces):
        c = f"C{i}"
        lab = tr.controller + (" (diverged)" if tr.diverged else "")
        ax[0].plot(tr.t, tr["x_s"] * MM, color=c, label=lab)
        ax[1].plot(tr.t, (tr["x_m"] - tr["x_s"]) * MM, color=c, label=lab)
        ax[2].plot(tr.t, tr["f_fb"], color=c, label=lab)
    if traces:
        tr = traces[0]
        ax[0].plot(tr.t, tr["x_m"] * MM, color="k", lw=0.8, ls="--", label=f"master ({tr.controller})")
        ax[2].plot(tr.t, tr["f_e"], color="k", lw=0.8, ls="--", label=f"environment ({tr.controller})")
    ax[0].set_ylabel("slave position [mm]")
    ax[1].set_ylabel("$x_m - x_s$ [mm]")
    ax[2].set_ylabel("felt force $f_{fb}$ [N]")
    ax[2].set_xlabel("time [s]")
    for a in ax:
        a.legend(loc="upper right", fontsize=8)
    fig.suptitle(title or (traces[0].scenario.name if traces else ""))
    return _save(fig, path)
