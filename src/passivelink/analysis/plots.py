"""Figures: pure functions of traces (matplotlib).

Every figure function takes `style=` (a Matplotlib style name or a .mplstyle file, applied with
matplotlib.style.context while the figure is drawn) and writes the format of its path's suffix
(.png, .svg or .pdf, FIGURE_FORMATS). Layout is constrained (no label clipped) or, for the column
figures of `run` and `compare`, fixed margins measured from their texts (column_layout: the same
look, less time); legends sit beside the panels, off the data, and every axis names its unit (tests/test_figures.py checks all of this
on every figure the project makes).

No module of passivelink chooses a matplotlib backend (a notebook keeps its inline one); the CLI,
which only writes files, selects Agg itself (cli/common.run_cli).
"""

from __future__ import annotations

import contextlib
import functools
import sys
from pathlib import Path

import matplotlib.style
import numpy as np

from ..core.io import atomic_write


MM = 1e3
FIGURE_FORMATS = ("png", "svg", "pdf")


def __getattr__(name):
    # `plt` for the modules that draw with pyplot (paper, sweep and map figures), imported when
    # one of them asks: `run` and `compare` draw on matplotlib.figure.Figure and skip pyplot's import
    if name == "plt":
        import matplotlib.pyplot

        return matplotlib.pyplot
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def figure(figsize=None, layout=None):
    """A matplotlib.figure.Figure on an Agg canvas, without pyplot (rcParams, hence the style
    context, apply as with pyplot; the same PNG bytes). Not registered with pyplot, so no backend
    is chosen and nothing is kept open."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def subplots(*args, figsize=None, layout=None, **kwargs):
    """plt.subplots without pyplot: figure() and its axes."""
    fig = figure(figsize=figsize, layout=layout)
    return fig, fig.subplots(*args, **kwargs)


class FigureStyleError(ValueError):
    """--style names neither a Matplotlib style nor a readable style file."""


def check_style(style: str | None) -> str | None:
    """`style` if it is a Matplotlib style name or an existing .mplstyle file; FigureStyleError
    (one line naming what is allowed) otherwise."""
    if style is None:
        return None
    if style in matplotlib.style.available or style == "default" or Path(style).is_file():
        try:
            with matplotlib.style.context(style):
                pass
        except (OSError, ValueError, KeyError) as exc:
            raise FigureStyleError(f"--style {style!r}: not a readable style file ({exc})") from None
        return style
    raise FigureStyleError(f"--style {style!r} is neither a style file nor a Matplotlib style; allowed: a "
                           f".mplstyle path or one of {', '.join(sorted(matplotlib.style.available))}")


def check_format(fmt: str) -> str:
    """`fmt` lower-cased if it is one of FIGURE_FORMATS; ValueError otherwise."""
    f = fmt.lower().lstrip(".")
    if f not in FIGURE_FORMATS:
        raise FigureStyleError(f"--format {fmt!r} is unknown; allowed: {', '.join(FIGURE_FORMATS)}")
    return f


def styled(fn):
    """Decorator: the figure function accepts style=None (name or file) and draws inside
    matplotlib.style.context(style), so rcParams apply to every artist it creates."""
    @functools.wraps(fn)
    def wrapper(*args, style: str | None = None, **kwargs):
        with matplotlib.style.context(style) if style else contextlib.nullcontext():
            return fn(*args, **kwargs)
    return wrapper


def _save(fig, path, layout="constrained"):
    """Save and close, with constrained layout (no label clipped; ~0.2-0.5 s more than fixed
    margins, paid only by commands that draw) or, layout="column", column_layout's fixed margins."""
    path = Path(path)
    if layout == "column":
        column_layout(fig, fig.axes)
    elif layout == "constrained" and not fig.get_layout_engine():
        fig.set_layout_engine("constrained")
    save_figure(fig, path, dpi=100)
    return path


PAD_IN = 3 / 72  # the space kept around texts [in], as constrained layout's default pads


def column_layout(fig, axes) -> None:
    """Fixed margins for a column of panels with their legends beside them (run_figure,
    compare_figure), measured from the texts around them: y tick labels and labels on the left,
    legends on the right (anchored at 1.01 of the axes width), x tick labels and label below the
    last panel, offset texts above each, the suptitle on top. The y axes are measured twice, as
    constrained layout measures everything twice (their ticks, hence their labels' widths, follow
    the panels' new heights); only the axes' texts are measured, not every artist with the long
    data lines, and there is no solver. Style-proof: the texts are measured as drawn."""
    r = fig.canvas.get_renderer()
    W, H = fig.bbox.width, fig.bbox.height
    pad = PAD_IN * fig.dpi
    title = fig._suptitle if fig._suptitle is not None and fig._suptitle.get_text() else None
    if title is not None:  # at the top edge, as constrained layout puts it
        title.set_y(1.0 - pad / H)
        title.set_verticalalignment("top")
    n = len(axes)
    # what does not depend on the panels' heights, measured once: x tick labels and labels below,
    # titles above, legends beside
    below, titled, legend = [], [], 0.0
    for a in axes:
        box, xa = a.get_window_extent(r), a.xaxis.get_tightbbox(r)
        below.append(max(0.0, box.y0 - xa.y0 if xa is not None else 0.0))
        titled.append(a.title.get_window_extent(r).y1 - box.y1 if a.get_title() else 0.0)
        leg = a.get_legend()
        if leg is not None:
            legend = max(legend, leg.get_window_extent(r).width)
    for _ in range(2):  # the y axes' ticks (their labels' widths, offset texts) follow the heights
        left = 0.0
        above = []
        for a, up in zip(axes, titled):
            box, ya = a.get_window_extent(r), a.yaxis.get_tightbbox(r)
            left = max(left, box.x0 - ya.x0 if ya is not None else 0.0)
            above.append(max(0.0, up, ya.y1 - box.y1 if ya is not None else 0.0))
        left_px = left + pad
        # the legend sits at x = 1.01 axes widths: right = 0.01 (W - left - right) + legend + pad
        right_px = (0.01 * (W - left_px) + legend + pad) / 1.01
        top_px = above[0] + pad + (title.get_window_extent(r).height + 2 * pad if title is not None else 0.0)
        bottom_px = below[-1] + pad
        gap = max([below[i] + above[i + 1] for i in range(n - 1)] or [0.0]) + 4 * pad
        height = (H - top_px - bottom_px - (n - 1) * gap) / n  # of each panel
        fig.subplots_adjust(left=left_px / W, right=1.0 - right_px / W, bottom=bottom_px / H, top=1.0 - top_px / H,
                            hspace=gap / height if n > 1 else 0.0)


def save_figure(fig, path, dpi) -> Path:
    """Write `fig` to `path` atomically (a temporary name with the same suffix, then a rename: an
    interrupt leaves the old file or none, never half a PNG) and close it."""
    try:
        return atomic_write(path, lambda p: fig.savefig(p, dpi=dpi, format=Path(path).suffix.lstrip(".") or None))
    finally:
        if "matplotlib.pyplot" in sys.modules:  # a pyplot figure is kept by pyplot until closed
            sys.modules["matplotlib.pyplot"].close(fig)


def outside_legend(ax, **kw):
    """A legend beside `ax` (to its right, top-aligned), off the data; constrained layout makes room."""
    if not ax.get_legend_handles_labels()[0]:
        return None
    return ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8, **kw)


def _finite(trace, name) -> bool:
    return name in trace.columns and bool(np.isfinite(trace[name]).any())


@styled
def run_figure(trace, path, title=None):
    """Position tracking, force tracking, energies, and the passivity controller's activity of one
    run (a damping panel [N s/m] for α / B_act and a β panel [m/(N s)] where the controller has them).
    An n-DOF run: ndof_figure."""
    if trace.scenario.simulation.dof > 1:
        return ndof_figure.__wrapped__(trace, path, title)
    t = trace.t
    damping = [(n, lab) for n, lab in (("alpha", r"master PC gain $\alpha$"), ("B_act", r"adaptive damping $B_{act}$"))
               if _finite(trace, n)]
    has_beta = _finite(trace, "beta")
    n = 3 + bool(damping) + has_beta
    fig, ax = subplots(n, 1, figsize=(10, 2.3 * n + 0.6), sharex=True)
    ax[0].plot(t, trace["x_m"] * MM, label="master $x_m$")
    ax[0].plot(t, trace["x_s"] * MM, label="slave $x_s$")
    if _finite(trace, "x_ref"):
        ax[0].plot(t, trace["x_ref"] * MM, ":", color="gray", label="operator reference")
    ax[0].set_ylabel("position [mm]")
    ax[1].plot(t, trace["f_fb"], label="felt by operator $f_{fb}$")
    ax[1].plot(t, trace["f_e"], label="environment $f_e$")
    ax[1].plot(t, trace["f_h"], alpha=0.5, lw=0.8, label="operator $f_h$")
    ax[1].set_ylabel("force [N]")
    ax[2].plot(t, trace["E_m"], label="$E_m$ (master observer)")
    ax[2].plot(t, trace["E_s"], label="$E_s$ (slave observer)")
    if _finite(trace, "E_Bact"):
        ax[2].plot(t, trace["E_Bact"], label=r"$\int B_{act} v_m^2 dt$")
    ax[2].set_ylabel("energy [J]")
    k = 3
    if damping:
        for name, lab in damping:
            ax[k].plot(t, trace[name], label=lab)
        ax[k].set_ylabel("PC damping [N s/m]")
        k += 1
    if has_beta:
        ax[k].plot(t, trace["beta"], color="C3", lw=0.8, label=r"slave PC gain $\beta$")
        ax[k].set_ylabel(r"$\beta$ [m/(N s)]")
    ax[-1].set_xlabel("time [s]")
    for a in ax:
        outside_legend(a)
    fig.suptitle(title or f"{trace.scenario.name} - {trace.controller}" + (" (diverged)" if trace.diverged else ""))
    return _save(fig, path, layout="column")


@styled
def ndof_figure(trace, path, title=None):
    """An n-DOF run: per-axis panels of the master and slave positions and of the felt and
    environment forces, and the path of both devices in the x-y plane with the walls' traces."""
    from .metrics import vector

    nd = trace.scenario.simulation.dof
    t = trace.t
    x_m, x_s, f_fb, f_e = (vector(trace, c) for c in ("x_m", "x_s", "f_fb", "f_e"))
    fig = figure(figsize=(13, 2.2 * nd + 1.0), layout="constrained")
    grid = fig.add_gridspec(nd, 3, width_ratios=(2.2, 2.2, 1.6))
    axes_x = [fig.add_subplot(grid[i, 0]) for i in range(nd)]
    axes_f = [fig.add_subplot(grid[i, 1], sharex=axes_x[0]) for i in range(nd)]
    for a in axes_x[1:]:
        a.sharex(axes_x[0])
    names = "xyz"
    for i in range(nd):
        axes_x[i].plot(t, x_m[:, i] * MM, label="master $x_m$")
        axes_x[i].plot(t, x_s[:, i] * MM, "--", label="slave $x_s$")
        axes_x[i].set_ylabel(f"{names[i]} [mm]")
        axes_f[i].plot(t, f_fb[:, i], label="felt $f_{fb}$")
        axes_f[i].plot(t, f_e[:, i], "--", label="environment $f_e$")
        axes_f[i].set_ylabel(f"$F_{names[i]}$ [N]")
    for a in (*axes_x[:-1], *axes_f[:-1]):
        a.tick_params(labelbottom=False)
    outside_legend(axes_x[0])
    outside_legend(axes_f[0])
    axes_x[-1].set_xlabel("time [s]")
    axes_f[-1].set_xlabel("time [s]")
    path_ax = fig.add_subplot(grid[:, 2])
    path_ax.plot(x_m[:, 0] * MM, x_m[:, 1] * MM, lw=1.0, label="master")
    path_ax.plot(x_s[:, 0] * MM, x_s[:, 1] * MM, "--", lw=1.0, label="slave")
    xy = np.concatenate([x_m[:, :2], x_s[:, :2]]) * MM
    xy = xy[np.isfinite(xy).all(axis=1)]
    center = 0.5 * (xy.min(axis=0) + xy.max(axis=0)) if xy.size else np.zeros(2)
    lim = 0.65 * float(np.max(xy.max(axis=0) - xy.min(axis=0))) if xy.size else 1.0
    lim = lim or 1.0
    for w in trace.scenario.environment.walls:
        point, nrm = w.geometry(nd)
        # the wall's trace in the x-y plane: the line through the point, along the normal's perpendicular
        p0, n0 = np.asarray(point[:2]) * MM, np.asarray(nrm[:2])
        if np.linalg.norm(n0) > 0:
            d = np.array([-n0[1], n0[0]]) / np.linalg.norm(n0)
            seg = np.array([p0 - 4 * lim * d, p0 + 4 * lim * d])
            path_ax.plot(seg[:, 0], seg[:, 1], color="k", lw=2, alpha=0.6)
    path_ax.set_xlim(center[0] - lim, center[0] + lim)
    path_ax.set_ylim(center[1] - lim, center[1] + lim)
    path_ax.set_aspect("equal")
    path_ax.set_xlabel("x [mm]")
    path_ax.set_ylabel("y [mm]")
    path_ax.set_title("path (x-y)", fontsize=9)
    path_ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.18), ncols=2)
    fig.suptitle(title or f"{trace.scenario.name} - {trace.controller} ({nd}-DOF)" + (" (diverged)" if trace.diverged else ""))
    return _save(fig, path)


def trace_label(trace) -> str:
    """How a trace is named in a legend: its controller, plus its source when it is not a simulation
    (a live run of `proposed` and a simulated one are told apart)."""
    return trace.controller + ("" if trace.source == "simulation" else f" ({trace.source})")


def stable_limits(series: list[np.ndarray], pad: float = 0.08) -> tuple[float, float] | None:
    """y-limits spanning the finite values of `series` with a margin; None if there are none."""
    vals = [s[np.isfinite(s)] for s in series]
    vals = [v for v in vals if v.size]
    if not vals:
        return None
    lo, hi = min(float(v.min()) for v in vals), max(float(v.max()) for v in vals)
    span = hi - lo if hi > lo else max(abs(hi), 1e-9)
    return lo - pad * span, hi + pad * span


def _leaves(t, y, lim) -> float | None:
    """First time y leaves [lim] (or becomes non-finite); None if it never does."""
    out = ~np.isfinite(y) | (y < lim[0]) | (y > lim[1])
    idx = np.flatnonzero(out)
    return float(t[idx[0]]) if idx.size else None


def _along(trace, name):
    """Column `name`; for an n-DOF trace its component along the operator's direction u."""
    nd = trace.scenario.simulation.dof
    if nd == 1:
        return trace[name]
    from .metrics import vector

    return vector(trace, name) @ np.asarray(trace.scenario.operator.unit_direction(nd))


def _error(trace):
    """x_m - x_s; for an n-DOF trace its norm."""
    if trace.scenario.simulation.dof == 1:
        return trace["x_m"] - trace["x_s"]
    from .metrics import vector

    return np.linalg.norm(vector(trace, "x_m") - vector(trace, "x_s"), axis=1)


@styled
def compare_figure(traces, path, title=None, labels=None):
    """Overlay of several controllers (or saved traces) on one scenario: slave position, position
    error, felt force.

    When some runs diverged and others did not, each panel's y-axis spans the stable runs (a diverged
    run would stretch it to metres and flatten the rest); a diverged run is drawn until it first
    leaves that range, marked there with an 'x', and its legend entry says from when. The dashed
    master / environment references are those of the first stable run.
    """
    labels = list(labels) if labels is not None else [trace_label(tr) for tr in traces]
    fig, ax = subplots(3, 1, figsize=(10, 8), sharex=True)
    nd = traces[0].scenario.simulation.dof if traces else 1
    panels = (lambda tr: _along(tr, "x_s") * MM, lambda tr: _error(tr) * MM, lambda tr: _along(tr, "f_fb"))
    stable = [tr for tr in traces if not tr.diverged]
    clip = bool(stable) and len(stable) < len(traces)
    refs = ([lambda tr: _along(tr, "x_m") * MM], [], [lambda tr: _along(tr, "f_e")])  # the dashed references below
    for a, value, ref_values in zip(ax, panels, refs):
        lim = stable_limits([v(tr) for tr in stable for v in (value, *ref_values)]) if clip else None
        for i, (tr, lab) in enumerate(zip(traces, labels)):
            t, y = tr.t, value(tr)
            if tr.diverged:
                lab += " (diverged)"
                t_out = _leaves(t, y, lim) if lim is not None else None
                if t_out is not None:  # drawn up to where it leaves the stable runs' range
                    keep = t < t_out
                    edge = lim[1] if y[~keep][0] > lim[1] or not np.isfinite(y[~keep][0]) else lim[0]
                    t, y = t[keep], y[keep]
                    a.plot([t_out], [edge], "x", color=f"C{i}", ms=8, mew=2, clip_on=False)
                    lab += f", off-scale from {t_out:.2g} s (x)"
            a.plot(t, y, color=f"C{i}", label=lab)
        if lim is not None:
            a.set_ylim(*lim)
    first = next((i for i, tr in enumerate(traces) if not tr.diverged), 0)
    if traces:
        ref, rl = traces[first], labels[first]
        ax[0].plot(ref.t, _along(ref, "x_m") * MM, color="k", lw=0.8, ls="--", label=f"master ({rl})")
        ax[2].plot(ref.t, _along(ref, "f_e"), color="k", lw=0.8, ls="--", label=f"environment ({rl})")
    if nd == 1:
        ax[0].set_ylabel("slave position $x_s$ [mm]")
        ax[1].set_ylabel("$x_m - x_s$ [mm]")
        ax[2].set_ylabel("felt force $f_{fb}$ [N]")
    else:  # n-DOF: along the operator's direction, and the error's norm
        ax[0].set_ylabel("slave $x_s \\cdot u$ [mm]")
        ax[1].set_ylabel("$|x_m - x_s|$ [mm]")
        ax[2].set_ylabel("felt $f_{fb} \\cdot u$ [N]")
    ax[2].set_xlabel("time [s]")
    for a in ax:
        outside_legend(a)
    fig.suptitle(title or (traces[0].scenario.name if traces else ""))
    return _save(fig, path, layout="column")
