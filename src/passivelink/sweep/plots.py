"""Sweep figures: metric maps over two grid axes, distributions over seeds, max stable delay.

All are pure functions of a SweepResult (matplotlib, Agg back-end), one panel per controller.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..analysis.metrics import METRIC_NAMES
from ..analysis.plots import plt, save_figure  # matplotlib, Agg back-end
from .runner import SweepResult

# Heatmaps drawn for every sweep with >= 2 grid axes: (metric, how cells aggregate the seeds).
HEATMAPS = (("diverged", "fraction"), ("rms_position_error_m", "median"))
# Distributions over seeds: drift (final position error) and peak free-motion force.
DISTRIBUTIONS = (("final_position_error_m", "drift: final |x_m - x_s| [mm]", 1e3),
                 ("peak_free_motion_feedback_N", "peak free-motion f_fb [N]", 1.0),
                 ("rms_position_error_m", "rms position error [mm]", 1e3))


def axis_label(name: str) -> str:
    """A grid axis name for a plot: `a.b.c+d.e.f` becomes `a.b.c (+1 key)`."""
    keys = name.split("+")
    return keys[0] if len(keys) == 1 else f"{keys[0]} (+{len(keys) - 1} key{'s' if len(keys) > 2 else ''})"


def _ctrl_array(res: SweepResult) -> np.ndarray:
    return np.array([c for _, c, _ in res.plan.runs])


def cell_values(res: SweepResult, controller: str, metric: str, how: str,
                ax_x: int = 0, ax_y: int = 1) -> np.ndarray:
    """len(y values) x len(x values) array aggregating finished runs of `controller` per cell.

    Runs at the same (x, y) -- other seeds and, with more than two axes, other values of the
    remaining axes -- are aggregated: 'fraction' = share of runs with metric > 0.5 (for
    'diverged'), 'median' / 'max' = median / max of the finite values. NaN where a cell has no
    finished run.
    """
    plan = res.plan
    xs, ys = plan.axes[ax_x].values, plan.axes[ax_y].values
    j = METRIC_NAMES.index(metric)
    ctrl = _ctrl_array(res)
    grid: list[list[list[float]]] = [[[] for _ in xs] for _ in ys]
    for i in np.nonzero(res.done & (ctrl == controller))[0]:
        vals = plan.points[plan.runs[i][0]][0]
        grid[ys.index(vals[ax_y])][xs.index(vals[ax_x])].append(res.metrics[i, j])
    out = np.full((len(ys), len(xs)), np.nan)
    for r, row in enumerate(grid):
        for c, cell in enumerate(row):
            v = np.array(cell)
            if how == "fraction" and v.size:
                out[r, c] = float(np.mean(v > 0.5))
            elif v.size and np.isfinite(v).any():
                agg = np.max if how == "max" else np.median
                out[r, c] = float(agg(v[np.isfinite(v)]))
    return out


def heatmap(res: SweepResult, metric: str, how: str, path: Path) -> Path:
    plan = res.plan
    ctrls = plan.controllers
    ax_x, ax_y = plan.axes[0], plan.axes[1]
    fig, axs = plt.subplots(1, len(ctrls), figsize=(3.6 * len(ctrls) + 1.0, 3.4), squeeze=False,
                            constrained_layout=True)
    cells = {c: cell_values(res, c, metric, how) for c in ctrls}
    finite = np.concatenate([v[np.isfinite(v)] for v in cells.values()] + [np.zeros(0)])
    vmin, vmax = (0.0, 1.0) if how == "fraction" else (
        (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0))
    im = None
    for a, c in zip(axs[0], ctrls):
        im = a.imshow(cells[c], origin="lower", aspect="auto", vmin=vmin, vmax=vmax,
                      cmap="magma_r" if how == "fraction" else "viridis")
        a.set_title(c)
        a.set_xticks(range(len(ax_x.values)), [f"{v:g}" if isinstance(v, float) else str(v) for v in ax_x.values],
                     rotation=90, fontsize=7)
        a.set_yticks(range(len(ax_y.values)), [f"{v:g}" if isinstance(v, float) else str(v) for v in ax_y.values],
                     fontsize=7)
        a.set_xlabel(axis_label(ax_x.name), fontsize=7)
    axs[0][0].set_ylabel(axis_label(ax_y.name), fontsize=7)
    label = f"{metric} ({'fraction of runs' if how == 'fraction' else 'median over runs'})"
    fig.colorbar(im, ax=axs[0].tolist(), label=label, shrink=0.9)
    extra = f"; aggregated over {', '.join(a.name for a in plan.axes[2:])}" if len(plan.axes) > 2 else ""
    fig.suptitle(f"{plan.scenario}: {plan.seeds} seed(s) per cell{extra}", fontsize=9)
    return save_figure(fig, path, dpi=110)


def distributions(res: SweepResult, path: Path) -> Path:
    """Box plots over all finished runs (seeds and grid points) per controller."""
    plan = res.plan
    ctrl = _ctrl_array(res)
    fig, axs = plt.subplots(1, len(DISTRIBUTIONS), figsize=(4.2 * len(DISTRIBUTIONS), 3.6),
                            constrained_layout=True)
    for a, (metric, label, scale) in zip(axs, DISTRIBUTIONS):
        j = METRIC_NAMES.index(metric)
        data, names = [], []
        for c in plan.controllers:
            v = res.metrics[res.done & (ctrl == c), j] * scale
            data.append(v[np.isfinite(v)])
            names.append(c)
        if any(d.size for d in data):
            a.boxplot([d if d.size else np.array([np.nan]) for d in data], showfliers=True)
            a.set_xticks(range(1, len(names) + 1), names, rotation=30, fontsize=8)
        a.set_title(label, fontsize=9)
        a.grid(alpha=0.3)
    fig.suptitle(f"{plan.scenario}: {res.n_done} runs ({plan.seeds} seed(s) per grid point)", fontsize=9)
    return save_figure(fig, path, dpi=110)


def max_stable(res: SweepResult, controller: str, delay_axis: int, other_axis: int,
               max_error_m: float | None = None) -> np.ndarray:
    """Per value of `other_axis`: the largest delay d such that every run at a delay <= d is stable.

    Stable: did not diverge and, if `max_error_m` is given, kept max |x_m - x_s| <= max_error_m
    (a bounded oscillation of 10 cm is not what anyone calls stable). NaN if the smallest delay
    of the grid is already unstable.
    """
    div = cell_values(res, controller, "diverged", "fraction", ax_x=delay_axis, ax_y=other_axis)
    bad = ~(div == 0.0)
    if max_error_m is not None:
        err = cell_values(res, controller, "max_position_error_m", "max", ax_x=delay_axis, ax_y=other_axis)
        bad |= ~(err <= max_error_m)
    delays = np.array(res.plan.axes[delay_axis].values, dtype=float)
    order = np.argsort(delays)
    out = np.full(div.shape[0], np.nan)
    for r in range(div.shape[0]):
        for c in order:
            if bad[r, c]:
                break
            out[r] = delays[c]
    return out


def write_figures(res: SweepResult, out: Path) -> list[Path]:
    """heatmap-<metric>.png (>= 2 axes) and distributions.png."""
    paths = []
    if res.n_done == 0:
        return paths
    if len(res.plan.axes) >= 2:
        for metric, how in HEATMAPS:
            paths.append(heatmap(res, metric, how, out / f"heatmap-{metric}.png"))
    paths.append(distributions(res, out / "distributions.png"))
    return paths
