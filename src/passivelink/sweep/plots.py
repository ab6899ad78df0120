"""Sweep figures: metric maps over two grid axes, distributions over seeds, max stable delay.

All are pure functions of a SweepResult (matplotlib, Agg back-end), one panel per controller.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import matplotlib.style
import numpy as np

from ..analysis.metrics import METRIC_LABELS, NDOF_METRIC_LABELS
from ..analysis.plots import plt, save_figure  # matplotlib, Agg back-end
from .runner import SweepResult

# Heatmaps drawn for every sweep with >= 2 grid axes: (metric, how cells aggregate the seeds).
HEATMAPS = (("diverged", "fraction"), ("rms_position_error_m", "median"))
# Distributions over seeds: drift (final position error) and peak free-motion force.
DISTRIBUTIONS = (("final_position_error_m", "drift: final |x_m - x_s| [mm]", 1e3),
                 ("peak_free_motion_feedback_N", "peak free-motion f_fb [N]", 1.0),
                 ("rms_position_error_m", "rms position error [mm]", 1e3))


# Unit suffixes of scenario keys (docs/scenario-format.md): (suffix, unit shown, factor to it).
# Metres are shown in mm, as the tables do.
_UNITS = (("_Ns_per_m", "N s/m", 1.0), ("_N_per_m", "N/m", 1.0), ("_m2_per_s2", "m²/s²", 1.0),
          ("_m_per_s", "mm/s", 1e3), ("_N_per_s", "N/s", 1.0), ("_hz", "Hz", 1.0), ("_Hz", "Hz", 1.0),
          ("_kg", "kg", 1.0), ("_ms", "ms", 1.0), ("_s", "s", 1.0), ("_m", "mm", 1e3), ("_N", "N", 1.0),
          ("_J", "J", 1.0), ("_W", "W", 1.0))


def key_unit(key: str) -> tuple[str, str, float]:
    """(words, unit, factor) of a dotted scenario key: `channel.forward.delay.value_s` is
    ('channel forward delay value', 's', 1.0); `..._m` is shown in mm (factor 1e3); a key without a
    unit suffix has unit '-' (dimensionless, a count or a name)."""
    parts = key.split(".")
    last = parts[-1]
    for suffix, unit, factor in _UNITS:
        if last.endswith(suffix) and len(last) > len(suffix):
            parts[-1] = last[: -len(suffix)]
            break
    else:
        unit, factor = "-", 1.0
    words = " ".join(p.replace("_", " ") for p in parts)
    return words, unit, factor


def axis_label(name: str) -> str:
    """A grid axis name for a plot, with its unit: `channel.forward.delay.value_s` becomes
    `channel forward delay value [s]`; `a+b` (keys set together) adds `(+1 key)`."""
    keys = name.split("+")
    words, unit, _ = key_unit(keys[0])
    more = "" if len(keys) == 1 else f" (+{len(keys) - 1} key{'s' if len(keys) > 2 else ''})"
    return f"{words}{more} [{unit}]"


def tick_labels(name: str, values) -> list[str]:
    """Grid values in the unit of axis_label (metres as mm)."""
    factor = key_unit(name.split("+")[0])[2]
    return [f"{v * factor:g}" if isinstance(v, (int, float)) and not isinstance(v, bool) else str(v) for v in values]


def metric_label(metric: str) -> tuple[str, float]:
    """(label with unit, factor) of a metric as the tables show it (analysis/metrics.METRIC_LABELS)."""
    for name, label, scale in METRIC_LABELS + NDOF_METRIC_LABELS:
        if name == metric:
            return label, scale or 1.0
    return metric, 1.0


def seeds_note(res: SweepResult) -> str:
    """'4 seeds per grid point', or, when every grid point's seeds gave identical metrics (a
    channel without randomness), '4 seeds per grid point, all identical (deterministic)'."""
    plan = res.plan
    if plan.seeds == 1:
        return "1 seed per grid point"
    runs = res.done_runs()
    # a group is (controller, point) = run // seeds; each finished run is compared with the first
    # finished run of its group, one metric column at a time
    group = runs // plan.seeds
    first = np.searchsorted(group, group)  # runs ascend, so a group's rows are consecutive
    same = True
    for name in plan.metric_names:
        col = res.metric(name)
        a, b = col, col[first]
        if not np.array_equal(a, b, equal_nan=True):
            same = False
            break
    return f"{plan.seeds} seeds per grid point" + (", all identical (deterministic)" if same and runs.size else "")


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
    k = plan.controllers.index(controller)
    runs = res.done_runs()
    mine = res.controller_index() == k
    col = res.metric(metric)[mine]
    grid: list[list[list[float]]] = [[[] for _ in xs] for _ in ys]
    for i, v in zip(runs[mine], col):
        vals = plan.points[plan.runs[int(i)][0]][0]
        grid[ys.index(vals[ax_y])][xs.index(vals[ax_x])].append(v)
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
    """The first two grid axes as a map, one panel per controller. The diverged fraction shares
    one 0..1 scale; a continuous metric gets a colour scale per controller (a shared one would
    paint a controller whose values are 1000x smaller in one colour)."""
    plan = res.plan
    ctrls = plan.controllers
    ax_x, ax_y = plan.axes[0], plan.axes[1]
    shared = how == "fraction"
    mlabel, factor = metric_label(metric)
    fig, axs = plt.subplots(1, len(ctrls), figsize=((3.6 if shared else 4.4) * len(ctrls) + 1.2, 3.8), squeeze=False,
                            layout="constrained")
    cells = {c: cell_values(res, c, metric, how) * (1.0 if shared else factor) for c in ctrls}
    im = None
    for a, c in zip(axs[0], ctrls):
        v = cells[c]
        fin = v[np.isfinite(v)]
        vmin, vmax = (0.0, 1.0) if shared else ((float(fin.min()), float(fin.max())) if fin.size else (0.0, 1.0))
        if vmax <= vmin:
            vmax = vmin + (abs(vmin) * 1e-3 or 1e-12)
        im = a.imshow(v, origin="lower", aspect="auto", vmin=vmin, vmax=vmax,
                      cmap="magma_r" if shared else "viridis")
        a.set_title(c, fontsize=9)
        a.set_xticks(range(len(ax_x.values)), tick_labels(ax_x.name, ax_x.values), rotation=90, fontsize=7)
        a.set_yticks(range(len(ax_y.values)), tick_labels(ax_y.name, ax_y.values), fontsize=7)
        a.set_xlabel(axis_label(ax_x.name), fontsize=7)
        a.set_ylabel(axis_label(ax_y.name), fontsize=7)
        if not shared:
            fig.colorbar(im, ax=a, label=f"median {mlabel}", shrink=0.9)
    if shared:
        fig.colorbar(im, ax=axs[0].tolist(), label="diverged [fraction of runs]", shrink=0.9)
    extra = f"; aggregated over {', '.join(axis_label(a.name) for a in plan.axes[2:])}" if len(plan.axes) > 2 else ""
    fig.suptitle(f"{plan.scenario}: {seeds_note(res)}{extra}", fontsize=9)
    return save_figure(fig, path, dpi=110)


def _scale_for(data: list[np.ndarray], a) -> None:
    """Log y-axis when the positive values span more than two decades (a linear one squashes the
    stable controllers against zero next to a diverged one); symlog if zeros are among them."""
    allv = np.concatenate([d for d in data if d.size] + [np.zeros(0)])
    pos = allv[allv > 0]
    if pos.size == 0 or (allv < 0).any() or pos.max() / pos.min() <= 100.0:
        return
    if (allv == 0).any():
        a.set_yscale("symlog", linthresh=float(pos.min()))
    else:
        a.set_yscale("log")


def distributions(res: SweepResult, path: Path) -> Path:
    """Box plots over all finished runs (seeds and grid points) per controller."""
    plan = res.plan
    ctrl = res.controller_index()
    fig, axs = plt.subplots(1, len(DISTRIBUTIONS), figsize=(4.2 * len(DISTRIBUTIONS), 3.8),
                            layout="constrained")
    for a, (metric, label, scale) in zip(axs, DISTRIBUTIONS):
        col = res.metric(metric)
        data, names = [], []
        for k, c in enumerate(plan.controllers):
            v = col[ctrl == k] * scale
            data.append(v[np.isfinite(v)])
            names.append(c)
        if any(d.size for d in data):
            a.boxplot([d if d.size else np.array([np.nan]) for d in data], showfliers=True)
            a.set_xticks(range(1, len(names) + 1), names, rotation=30, fontsize=8)
            _scale_for(data, a)
        a.set_title(label.split(" [")[0], fontsize=9)
        a.set_ylabel(label, fontsize=8)
        a.set_xlabel("controller", fontsize=8)
        a.grid(alpha=0.3)
    fig.suptitle(f"{plan.scenario}: {res.n_done} runs; {seeds_note(res)}", fontsize=9)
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


def write_figures(res: SweepResult, out: Path, fmt: str = "png", style: str | None = None) -> list[Path]:
    """heatmap-<metric>.<fmt> (>= 2 axes) and distributions.<fmt>, drawn in `style` (a Matplotlib
    style name or file)."""
    paths = []
    if res.n_done == 0:
        return paths
    with matplotlib.style.context(style) if style else contextlib.nullcontext():
        if len(res.plan.axes) >= 2:
            for metric, how in HEATMAPS:
                paths.append(heatmap(res, metric, how, out / f"heatmap-{metric}.{fmt}"))
        paths.append(distributions(res, out / f"distributions.{fmt}"))
    return paths
