"""Regenerate the sweep figures of docs/sweeps.md: maximum stable delay vs environment stiffness.

    .venv/bin/python scripts/make_sweep_figures.py [--out docs/figures] [--results DIR]

The sweep is the same as the CLI invocation

    passivelink sweep stiff-wall-200ms -c direct,wave,tdpa,power-pc,proposed \
      --grid channel.forward.delay.value_s+channel.backward.delay.value_s=0:0.5:0.025 \
      --grid environment.walls.0.stiffness_N_per_m=500,1000,2000,5000,10000,20000,50000

(constant delay, the same both ways; one seed, since nothing in it is random). A run is stable when
it does not diverge within the scenario's 15 s (states stay within 1 m and 50 m/s) and its max
|x_m - x_s| stays <= 20 mm (the commanded move; direct coupling otherwise counts a 15 cm bounded
oscillation as stable); the maximum stable delay at a stiffness is the largest grid delay d such
that every delay <= d is stable. Both criteria are printed.
Writes sweep-max-stable-delay.png and sweep-diverged.png and prints the numbers as a Markdown table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
CONTROLLERS = ["direct", "wave", "tdpa", "power-pc", "proposed"]
DELAY = "channel.forward.delay.value_s+channel.backward.delay.value_s"
STIFFNESS = "environment.walls.0.stiffness_N_per_m"
MAX_ERROR_M = 0.02  # the commanded move is 20 mm: a larger error means the slave is not following
GRID = [f"{DELAY}=0:0.5:0.025", f"{STIFFNESS}=500,1000,2000,5000,10000,20000,50000"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "figures")
    ap.add_argument("--results", type=Path, default=None, help="also write the sweep's results folder here")
    args = ap.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from passivelink.scenario.loader import load_raw
    from passivelink.sweep.grid import parse_grids
    from passivelink.sweep.plots import heatmap, max_stable
    from passivelink.sweep.results import write_results
    from passivelink.sweep.runner import plan_sweep, run_sweep

    plan = plan_sweep(load_raw("stiff-wall-200ms"), parse_grids(GRID), CONTROLLERS, 1)
    res = run_sweep(plan)
    print(f"{res.n_done} runs, {res.steps / 1e6:.1f} M steps in {res.wall_s:.2f} s", file=sys.stderr)
    if args.results:
        write_results(res, args.results)
    args.out.mkdir(parents=True, exist_ok=True)
    heatmap(res, "diverged", "fraction", args.out / "sweep-diverged.png")

    stiff = np.array(plan.axes[1].values, dtype=float)
    delays = np.array(plan.axes[0].values, dtype=float)
    top = delays.max()
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11.5, 4.2), constrained_layout=True)
    tables = {"diverged": {}, "bounded": {}}
    for i, c in enumerate(CONTROLLERS):
        tables["diverged"][c] = max_stable(res, c, delay_axis=0, other_axis=1)
        d = tables["bounded"][c] = max_stable(res, c, delay_axis=0, other_axis=1, max_error_m=MAX_ERROR_M)
        y = np.where(np.isnan(d), 0.0, d)
        ax.plot(stiff, y + 0.004 * (i - 2), marker="o", label=c)  # tiny offset: coinciding lines stay visible
    ax.axhline(top, color="0.6", lw=0.8, ls="--")
    ax.text(stiff[0], top + 0.012, f"grid limit {top:g} s: stable at every delay tried", fontsize=8, color="0.4")
    ax.set_xscale("log")
    ax.set_xlabel("wall stiffness [N/m]")
    ax.set_ylabel("maximum stable one-way delay [s]")
    ax.set_ylim(-0.02, top + 0.07)
    ax.set_title(f"stable = no divergence in 15 s and max |x_m - x_s| <= {MAX_ERROR_M * 1e3:g} mm", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    # the price of passivity: synchronisation error against delay on the 10 kN/m wall
    from passivelink.sweep.plots import cell_values

    r10k = list(stiff).index(10000.0)
    for c in CONTROLLERS:
        rms = cell_values(res, c, "rms_position_error_m", "median")[r10k] * 1e3
        div = cell_values(res, c, "diverged", "fraction")[r10k] > 0
        ax2.plot(delays, np.where(div, np.nan, rms), marker=".", label=c)
    ax2.set_yscale("log")
    ax2.set_xlabel("one-way delay [s]")
    ax2.set_ylabel("rms |x_m - x_s| [mm] (gaps: diverged)")
    ax2.set_title("10 kN/m wall: position error against delay", fontsize=9)
    ax2.grid(alpha=0.3, which="both")
    ax2.legend(fontsize=8)
    fig.suptitle("passivelink sweep stiff-wall-200ms: constant delay x wall stiffness, "
                 f"{res.n_done} runs", fontsize=10)
    fig.savefig(args.out / "sweep-max-stable-delay.png", dpi=120)
    plt.close(fig)

    for name, table in tables.items():
        crit = "no divergence" if name == "diverged" else f"no divergence and max error <= {MAX_ERROR_M * 1e3:g} mm"
        print(f"\nmaximum stable delay [s] ({crit}):\n")
        print("| stiffness [N/m] | " + " | ".join(CONTROLLERS) + " |")
        print("|---:|" + "---:|" * len(CONTROLLERS))
        for r, k in enumerate(stiff):
            cells = []
            for c in CONTROLLERS:
                v = table[c][r]
                cells.append("unstable at 0" if np.isnan(v) else (f">= {v:g}" if v >= top else f"{v:g}"))
            print(f"| {k:g} | " + " | ".join(cells) + " |")
    print("\nrms position error [mm] on the 10 kN/m wall:\n")
    print("| delay [s] | " + " | ".join(CONTROLLERS) + " |")
    print("|---:|" + "---:|" * len(CONTROLLERS))
    for j, dl in enumerate(delays):
        if j % 4:
            continue
        cells = []
        for c in CONTROLLERS:
            rms = cell_values(res, c, "rms_position_error_m", "median")[r10k, j] * 1e3
            div = cell_values(res, c, "diverged", "fraction")[r10k, j] > 0
            cells.append("diverged" if div else f"{rms:.2f}")
        print(f"| {dl:g} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
