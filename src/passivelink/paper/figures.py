"""Figures equivalent to the paper's Fig. 5, 6, 8 and 9, plus energy and delay-rate figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..analysis.plots import MM, _save, compare_figure, outside_legend, plt, styled
from ..blocks.device import zoh_damping_limit


@styled
def tracking_figure(trace, path, title):
    """(a) position tracking, (b) force tracking -- the layout of Fig. 5, 6 and 8."""
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True, layout="constrained")
    t = trace.t
    ax[0].plot(t, trace["x_m"] * MM, label="master")
    ax[0].plot(t, trace["x_s"] * MM, label="slave")
    ax[0].set_ylabel("position [mm]")
    ax[0].set_title("(a) position tracking", fontsize=10)
    outside_legend(ax[0])
    ax[1].plot(t, trace["f_fb"], label="felt by the operator $f_{fb}$")
    ax[1].plot(t, trace["f_e"], label="environment $f_e$")
    ax[1].set_ylabel("force [N]")
    ax[1].set_xlabel("time [s]")
    ax[1].set_title("(b) force tracking", fontsize=10)
    outside_legend(ax[1])
    fig.suptitle(title)
    return _save(fig, path, layout="constrained")


@styled
def damping_figure(trace, path, title):
    """Fig. 9: the damping added to the master by eq 30, with the observer power that drives it."""
    fig, ax = plt.subplots(2, 1, figsize=(9, 5), sharex=True, layout="constrained")
    ax[0].plot(trace.t, trace["B_act"], color="C2")
    ax[0].set_ylabel("$B_{act}$ [N s/m]")
    ax[1].plot(trace.t, trace["P_m_obs"], color="C1", lw=0.8)
    ax[1].axhline(0, color="k", lw=0.5)
    ax[1].set_ylabel("$P_m^o$ [W] (eq 27)")
    ax[1].set_xlabel("time [s]")
    fig.suptitle(title)
    return _save(fig, path, layout="constrained")


@styled
def energy_figure(trace, path, title):
    """Master energy balance of `proposed`: observer energy, what B_act dissipated, and the slave."""
    fig, ax = plt.subplots(figsize=(10, 4), layout="constrained")
    t = trace.t
    ax.plot(t, trace["E_m_obs"], label=r"$\int P_m^o dt$ (master observer)")
    ax.plot(t, trace["E_Bact"], label=r"$\int B_{act} v_m^2 dt$ (adaptive damping)")
    ax.plot(t, trace["E_m"], label="master balance (sum)")
    ax.plot(t, trace["E_s"], label=r"$\int P_s dt$ after the slave PC")
    ax.plot(t, trace["E_m"] + trace["E_s"], "k--", lw=1, label="both ports")
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("energy [J]")
    outside_legend(ax)
    fig.suptitle(title)
    return _save(fig, path, layout="constrained")


@styled
def tdot_figure(trace, path, title, window=(2.0, 3.0)):
    """Why Tdot must be estimated, not differentiated: the age of the packet in use, its raw
    derivative per step, and the receiver's estimate (gains.tdot_estimator)."""
    t = trace.t
    m = (t >= window[0]) & (t <= window[1])
    age = trace["T1"]
    raw = np.gradient(age, t)
    fig, ax = plt.subplots(2, 1, figsize=(9, 5), sharex=True, layout="constrained")
    ax[0].plot(t[m], age[m] * 1e3, lw=0.8)
    ax[0].set_ylabel("$T_1$ in use [ms]")
    ax[1].plot(t[m], raw[m], lw=0.5, color="0.6", label="raw d$T_1$/dt per step")
    ax[1].plot(t[m], trace["Tdot1"][m], color="C3", label=f"estimate ({trace.scenario.gains.tdot_estimator})")
    ax[1].set_ylim(-3, 3)
    ax[1].set_ylabel(r"$\dot T_1$ [-]")
    ax[1].set_xlabel("time [s]")
    outside_legend(ax[1])
    fig.suptitle(title)
    return _save(fig, path, layout="constrained")


@styled
def overlay_figure(traces, path, title):
    """Several controllers on one scenario (analysis/plots.compare_figure)."""
    return compare_figure(traces, path, title=title)


__all__ = ["tracking_figure", "damping_figure", "energy_figure", "tdot_figure", "overlay_figure",
           "kpr_boundary_figure", "zeta_map_figure", "drift_figure", "Path"]


@styled
def kpr_boundary_figure(study, path, title):
    """Largest stable K_pr vs device mass per control rate: measured (r-passivity on
    paper-simulation, markers) and the zero-order-hold damping limit (lines)."""
    rows = study["rows"]
    fig, ax = plt.subplots(figsize=(8, 4.5), layout="constrained")
    for i, rate in enumerate(sorted({r["rate_hz"] for r in rows})):
        sel = [r for r in rows if r["rate_hz"] == rate]
        m = np.array([r["mass_kg"] for r in sel])
        mf = np.geomspace(m.min(), m.max(), 50)
        ax.plot(mf * 1e3, [zoh_damping_limit(x, study["viscosity_Ns_per_m"], 1.0 / rate) for x in mf],
                color=f"C{i}", lw=1)
        ax.plot(m * 1e3, [r["measured_Ns_per_m"] for r in sel], "o", color=f"C{i}",
                label=f"{rate / 1e3:g} kHz")
    ax.axhline(32.0, color="0.3", ls="--", lw=1)
    ax.annotate("Table I K_pr = 32 N s/m", (m.min() * 1e3, 32.0), xytext=(2, 3), textcoords="offset points",
                fontsize=8, color="0.3")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ticks = sorted({r["mass_kg"] * 1e3 for r in rows})
    ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
    ax.minorticks_off()
    ax.set_xlabel("device mass m [g] (viscosity %g N s/m)" % study["viscosity_Ns_per_m"])
    ax.set_ylabel("largest stable K_pr [N s/m]")
    outside_legend(ax, title="control rate\n(markers: measured;\nlines: ZOH limit\nb(1+a)/(1-a))",
                   title_fontsize=8)
    fig.suptitle(title)
    return _save(fig, path, layout="constrained")


@styled
def zeta_map_figure(rows, front, path, title):
    """proposed over ζ x K_pr: contact onsets against the free-motion force ratio power-pc/proposed,
    colour = ζ, marker = K_pr; the Pareto front circled."""
    # constrained from the start: a colorbar added before the layout engine is set breaks it
    fig, ax = plt.subplots(figsize=(9, 4.5), layout="constrained")
    zetas = sorted({r["zeta_m2_per_s2"] for r in rows})
    kprs = sorted({r["k_pr_Ns_per_m"] for r in rows})
    markers = "osD^v<>p"
    cmap = plt.get_cmap("viridis")
    for j, k in enumerate(kprs):
        for i, z in enumerate(zetas):
            r = next(r for r in rows if r["zeta_m2_per_s2"] == z and r["k_pr_Ns_per_m"] == k)
            if r["diverged"]:
                continue
            ax.plot(r["force_ratio"], r["contact_onsets"], markers[j % len(markers)], ls="none",
                    color=cmap(i / max(1, len(zetas) - 1)), ms=7,
                    label=f"K_pr {k:g} N s/m" if i == len(zetas) // 2 else None)
    for r in front:
        ax.plot(r["force_ratio"], r["contact_onsets"], "o", ms=15, mfc="none", mec="C3", mew=1.5)
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, len(zetas) - 1))
    cb = fig.colorbar(sm, ax=ax, ticks=range(len(zetas)))
    cb.ax.set_yticklabels([f"{z:g}" for z in zetas])
    cb.set_label("ζ [m²/s²]")
    ax.axvline(5.0, color="0.5", ls="--", lw=1)
    ax.axhline(3.0, color="0.5", ls=":", lw=1)
    ax.set_xlabel("free-motion force ratio power-pc / proposed [-] (Claim 1 asks ≥ 5)")
    ax.set_ylabel("contact onsets [-] (3 intended)")
    outside_legend(ax)
    fig.suptitle(title)
    return _save(fig, path, layout="constrained")


@styled
def drift_figure(errors, path, title):
    """Position error x_m - x_s over a long run, one line per controller: {name: (t [s], err [m])}."""
    fig, ax = plt.subplots(figsize=(8, 3.5), layout="constrained")
    for name, (t, err) in errors.items():
        ax.plot(t, err * MM, lw=0.8, label=name)
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("x_m - x_s [mm]")
    outside_legend(ax)
    fig.suptitle(title)
    return _save(fig, path, layout="constrained")
