"""Regenerate docs/figures/live-vs-sim.png and docs/figures/live-timing.png (docs/live.md).

Runs `passivelink live` on a scenario (default: paper-experiment, 19 s, the paper's rig with a
50-150 ms random delay and 2 % loss) through the impairment proxy on loopback, simulates the same
scenario, draws the live run next to its simulation and the node timing, and prints the numbers
quoted in docs/live.md as Markdown.

    .venv/bin/python scripts/make_live_figure.py [--scenario NAME] [--controller NAME] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from passivelink.analysis.metrics import metrics  # noqa: E402
from passivelink.engine.simulate import simulate  # noqa: E402
from passivelink.live.orchestrate import LiveOptions, run_live  # noqa: E402
from passivelink.scenario.loader import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
MM = 1e3


def live_vs_sim(live, sim, path):
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True, constrained_layout=True)
    t = live.t
    ax[0].plot(sim.t, sim["x_m"] * MM, color="C0", lw=2.5, alpha=0.35, label="master, simulation")
    ax[0].plot(sim.t, sim["x_s"] * MM, color="C1", lw=2.5, alpha=0.35, label="slave, simulation")
    ax[0].plot(t, live["x_m"] * MM, color="C0", lw=0.9, label="master, live")
    ax[0].plot(t, live["x_s"] * MM, color="C1", lw=0.9, label="slave, live")
    ax[0].set_ylabel("position [mm]")
    ax[1].plot(sim.t, (sim["x_m"] - sim["x_s"]) * MM, color="k", lw=2.5, alpha=0.3, label="simulation")
    ax[1].plot(t, (live["x_m"] - live["x_s"]) * MM, color="C3", lw=0.9, label="live")
    ax[1].set_ylabel("$x_m - x_s$ [mm]")
    ax[2].plot(sim.t, sim["f_fb"], color="k", lw=2.5, alpha=0.3, label="felt $f_{fb}$, simulation")
    ax[2].plot(t, live["f_fb"], color="C2", lw=0.9, label="felt $f_{fb}$, live")
    ax[2].plot(t, live["f_e"], color="C4", lw=0.9, ls="--", label="environment $f_e$, live")
    skipped = np.nonzero((live["ran_m"] == 0) | (live["ran_s"] == 0))[0]
    for a in ax:
        for k in skipped:
            a.axvline(t[k], color="r", alpha=0.15, lw=0.5)
        a.legend(loc="upper right", fontsize=8)
    ax[2].set_ylabel("force [N]")
    ax[2].set_xlabel("time [s]  (red ticks: control steps skipped by a stall)")
    fig.suptitle(f"{live.scenario.name} - {live.controller}: live (3 processes, UDP, proxy) vs simulation")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def timing_figure(live, timing, path):
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    bins = np.logspace(-7, -1, 61)
    for side, c in (("m", "C0"), ("s", "C1")):
        late = live[f"late_{side}"]
        late = late[np.isfinite(late)]
        ax[0].hist(np.maximum(late, 1e-7), bins=bins, histtype="step", color=c,
                   label="master" if side == "m" else "slave")
    ax[0].set_xscale("log")
    ax[0].set_yscale("log")
    ax[0].axvline(live.scenario.simulation.dt_s, color="r", lw=0.8, ls="--", label="one period")
    ax[0].set_xlabel("wake-up lateness after the deadline [s]")
    ax[0].set_ylabel("control steps")
    ax[0].legend(fontsize=8)
    for leg, c in (("forward", "C0"), ("backward", "C1")):
        d = live["delay_fwd" if leg == "forward" else "delay_bwd"]
        ax[1].hist(d[np.isfinite(d)] * 1e3, bins=50, histtype="step", color=c, label=f"{leg} (applied by the proxy)")
    ax[1].set_xlabel("packet delay [ms]")
    ax[1].set_ylabel("packets")
    ax[1].legend(fontsize=8)
    fig.suptitle("live node timing and the channel the proxy applied")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def same_packet_fractions(live) -> dict:
    """Share of control steps at which each live receiver holds the packet the simulation holds."""
    from passivelink.engine.prepare import prepare

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        inp = prepare(live.scenario, live.controller)
    n = live.array.shape[0]
    out = {}
    for side, held, col in (("slave", inp.held_fwd, "rx_seq_s"), ("master", inp.held_bwd, "rx_seq_m")):
        got = np.nan_to_num(live[col], nan=-1).astype(np.int64)
        out[side] = {"same": float(np.mean(got == held[:n])), "older": float(np.mean(got < held[:n])),
                     "newer": float(np.mean(got > held[:n]))}
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-experiment")
    ap.add_argument("--controller", default="proposed")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "live-figure")
    ap.add_argument("--figures", type=Path, default=ROOT / "docs" / "figures")
    ap.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO for nodes (and proxy, one above)")
    args = ap.parse_args()
    sc = load_scenario(args.scenario)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = simulate(sc, args.controller, engine="reference")
    rt = args.rt_priority
    res = run_live(sc, args.controller, args.out,
                   LiveOptions(node_args=["--rt-priority", rt], proxy_args=["--rt-priority", rt + 1 if rt > 0 else 0]))
    args.figures.mkdir(parents=True, exist_ok=True)
    live_vs_sim(res.trace, sim, args.figures / "live-vs-sim.png")
    timing_figure(res.trace, res.timing, args.figures / "live-timing.png")
    ms = metrics(sim)
    ml = res.metrics
    print(f"## {sc.name} / {args.controller}, {sc.simulation.duration_s:g} s, scheduling: "
          f"{res.timing['master']['scheduling']['policy']}, load average {os.getloadavg()[0]:.2f}\n")
    print("| metric | simulation | live | live / sim |\n|---|---|---|---|")
    for k in ("rms_position_error_m", "max_position_error_m", "final_position_error_m", "force_tracking_rmse_N",
              "peak_free_motion_feedback_N", "peak_feedback_rate_N_per_s", "min_energy_slave_J", "passivity_violations"):
        a, b = ms[k], ml[k]
        ratio = f"{b / a:.3f}" if isinstance(a, (int, float)) and isinstance(b, (int, float)) and a else "-"
        print(f"| {k} | {a:.4g} | {b:.4g} | {ratio} |" if isinstance(a, float) else f"| {k} | {a} | {b} | {ratio} |")
    print("\n| node | steps | skipped | overruns | longest stall | wake late p50 / p99 / max | "
          "abs period error p99 | compute p50 / p99 |\n|---|---|---|---|---|---|---|---|")

    def us(v):
        return f"{v * 1e6:.0f} us" if v < 1e-3 else f"{v * 1e3:.1f} ms"

    for side in ("master", "slave"):
        t = res.timing[side]["timing"]
        wl, pe, cp = t["wake_late_s"], t["period_error_abs_s"], t["compute_s"]
        print(f"| {side} | {t['steps']} | {t['steps_skipped']} | {t['overruns']} | {us(t['longest_stall_s'])} | "
              f"{us(wl['p50'])} / {us(wl['p99'])} / {us(wl['max'])} | {us(pe['p99'])} | {us(cp['p50'])} / {us(cp['p99'])} |")
    for leg, r in res.timing["proxy"]["legs"].items():
        rl = r["release_late_s"]
        print(f"\nproxy {leg}: {r['datagrams']} datagrams, relayed {r['relayed']}, lost {r['lost']}; "
              f"release late p50 {us(rl['p50'])}, p99 {us(rl['p99'])}, max {us(rl['max'])}")
    print("\npackets:", json.dumps({s: res.timing[s]["packets"] for s in ("master", "slave")}))
    for side, f in same_packet_fractions(res.trace).items():
        print(f"{side} holds the simulation's packet at {100 * f['same']:.1f} % of the steps "
              f"(older {100 * f['older']:.1f} %, newer {100 * f['newer']:.1f} %)")


if __name__ == "__main__":
    main()
