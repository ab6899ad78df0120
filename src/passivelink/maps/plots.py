"""Figures of the maps (matplotlib, Agg back-end): Z-width boundaries and displayed-impedance Bode plots.

Pure functions of a ZWidthMap / TransparencyResult; units on every axis.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..analysis.plots import plt, save_figure  # matplotlib, Agg back-end
from .zwidth import AXES

STYLES = {"stable": ("-", "o", "stable"), "passive_port": ("--", "s", "passive (port energy)"),
          "passive_observed": (":", "^", "passive (observed energies)")}


def _panels(n: int):
    cols = min(n, 4)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.6 * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, list(axes.flat[:n])


def zwidth_figure(zmap, path: Path, dpi: int = 110) -> Path:
    """One panel per controller: K [N/m] against B [N s/m] (device maps: master viscosity against
    mass); per delay, the stable boundary (solid)
    and the port-energy passive boundary (dashed) as refined points; the stable region of the
    grid at the largest delay is shaded."""
    fig, axes = _panels(len(zmap.controllers))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, c in zip(axes, zmap.controllers):
        for di, d in enumerate(zmap.delays_s):
            col = colors[di % len(colors)]
            for crit in ("stable", "passive_port"):
                ls, mk, label = STYLES[crit]
                pts = zmap.boundaries[(c, d)][crit]
                if pts:
                    b = np.array([p["x"] for p in pts])
                    k = np.array([p["y"] for p in pts])
                    ax.plot(b, k, ls=ls, marker=mk, ms=3, color=col, label=f"{1e3 * d:g} ms, {label}")
            stable = np.array(zmap.grid[(c, d)]["stable"], dtype=float)  # [b, k]
            if di == len(zmap.delays_s) - 1:  # the largest delay: usually the smallest region
                ax.contourf(zmap.b_values, zmap.k_values, stable.T, levels=[0.5, 1.5], colors=[col], alpha=0.12)
        ax.set_title(c)
        ax.set_xlabel(AXES[zmap.axes].x_label)
        ax.set_ylabel(AXES[zmap.axes].y_label)
        ax.set_xlim(zmap.b_values[0], zmap.b_values[-1])
        ax.set_ylim(zmap.k_values[0], zmap.k_values[-1])
        positive = [k for k in zmap.k_values if k > 0]
        if positive and zmap.k_values[-1] / positive[0] > 100:  # a grid over decades: log K
            ax.set_yscale("symlog", linthresh=positive[0]) if zmap.k_values[0] == 0 else ax.set_yscale("log")
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    for ax in axes[1:]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=min(4, len(labels)), fontsize=7, frameon=False)
    sc = zmap.scenario
    what = "Z-width" if zmap.axes == "environment" else "Devices that render the environment"
    fig.suptitle(f"{what}, {sc.name}: {1 / sc.simulation.dt_s:g} Hz sampled control, {sc.simulation.duration_s:g} s runs\n"
                 f"(shaded: stable grid region at {1e3 * zmap.delays_s[-1]:g} ms)", fontsize=9)
    fig.tight_layout(rect=(0, 0.14 if len(labels) > 4 else 0.1, 1, 0.92))
    return save_figure(fig, path, dpi)


def bode_figure(results, path: Path, title: str = "", dpi: int = 110) -> Path:
    """|Z| [N s/m] and phase [deg] against frequency [Hz]: identified Z_d per result (points where
    coherence > the threshold, faint elsewhere), the environment's Z_e (black) and, when a result
    has one, its analytic Z_d (dotted); coherence in a third row."""
    fig, (am, ph, co) = plt.subplots(3, 1, figsize=(7.0, 8.0), sharex=True,
                                     gridspec_kw={"height_ratios": [3, 2, 1]})
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    ze_drawn = False
    for i, r in enumerate(results):
        col = colors[i % len(colors)]
        f = r.freq_hz
        good = r.good
        am.loglog(f[good], np.abs(r.z_d[good]), ".", ms=3, color=col, label=r.label)
        am.loglog(f[~good], np.abs(r.z_d[~good]), ".", ms=2, color=col, alpha=0.2)
        ph.semilogx(f[good], np.degrees(np.angle(r.z_d[good])), ".", ms=3, color=col)
        co.semilogx(f, r.coherence, "-", lw=0.8, color=col)
        if r.z_analytic is not None:
            am.loglog(f, np.abs(r.z_analytic), ":", lw=1.0, color=col)
            ph.semilogx(f, np.degrees(np.angle(r.z_analytic)), ":", lw=1.0, color=col)
        if not ze_drawn:
            am.loglog(f, np.abs(r.z_e), "-", lw=1.2, color="k", label="Z_e (environment)")
            ph.semilogx(f, np.degrees(np.angle(r.z_e)), "-", lw=1.2, color="k")
            co.axhline(r.coherence_min, color="k", lw=0.6, ls="--")
            ze_drawn = True
    am.set_ylabel("|Z| [N s/m]")
    ph.set_ylabel("phase of Z [deg]")
    ph.set_ylim(-100, 100)
    co.set_ylabel("coherence [-]")
    co.set_ylim(0, 1.05)
    co.set_xlabel("frequency [Hz]")
    for ax in (am, ph, co):
        ax.grid(alpha=0.3, which="both")
    am.legend(fontsize=7, ncol=2)
    if title:
        am.set_title(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path, dpi)
