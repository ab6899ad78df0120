"""Figure and numbers for docs/tdpa-drift.md: the position drift of the velocity-based TDPA.

Runs the built-in `drift-60s` scenario (60 s of reach-hold-return moves in free space, uniform
50-150 ms delay and 5 % loss each way) with tdpa, wave and proposed over SEEDS seeds, and writes
docs/figures/tdpa-drift.png. Prints the numbers quoted in the doc.

    .venv/bin/python scripts/make_tdpa_drift_figure.py [--out docs/figures/tdpa-drift.png]
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from passivelink.engine.prepare import prepare  # noqa: E402
from passivelink.engine.simulate import simulate  # noqa: E402
from passivelink.scenario.loader import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = "drift-60s"
SEEDS = range(12)
CONTROLLERS = ("tdpa", "wave", "proposed")
MM = 1e3


def rest_hold_ends(tr):
    """Indices of the last row of every hold at x_ref = 0 after the first move."""
    xr, t = tr["x_ref"], tr.t
    rest = (np.abs(np.gradient(xr)) < 1e-12) & (np.abs(xr) < 1e-12) & (t > 1.0)
    ends = np.flatnonzero(np.diff(rest.astype(np.int8)) == -1)
    return np.append(ends, len(t) - 1) if rest[-1] else ends


def decompose(tr, sc):
    """x_m - x_sd = in flight + channel (held/skipped velocity packets) + slave PC (tdpa)."""
    held = prepare(sc, "tdpa").held_fwd
    dt = sc.simulation.dt_s
    x_m = tr["x_m"]
    x_sent = np.where(held >= 0, x_m[np.maximum(held, 0)], 0.0)  # master position of the packet in use
    integ = np.cumsum(tr["r_sd"]) * dt  # what integrating every received velocity would give
    pc = np.cumsum(tr["r_sd"] - tr["r_sm"]) * dt  # what the slave PC took off
    return x_m - x_sent, x_sent - integ, pc


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "figures" / "tdpa-drift.png")
    args = ap.parse_args()
    warnings.simplefilter("ignore")

    ens = {}
    for c in CONTROLLERS:
        rows = []
        for seed in SEEDS:
            tr = simulate(load_scenario(SCENARIO, [f"simulation.seed={seed}"]), c)
            ends = rest_hold_ends(tr)
            rows.append((tr["x_m"] - tr["x_s"])[ends])
            t_ends = tr.t[ends]
        ens[c] = (t_ends, np.sqrt(np.mean(np.array(rows) ** 2, axis=0)))

    sc = load_scenario(SCENARIO)
    tr = simulate(sc, "tdpa")
    t = tr.t
    flight, channel, pc = decompose(tr, sc)
    assert np.allclose(tr["x_m"] - tr["x_sd"], flight + channel + pc, atol=1e-12)

    fig, ax = plt.subplots(3, 1, figsize=(9, 10))
    ax[0].plot(t, tr["x_m"] * MM, label="master $x_m$")
    ax[0].plot(t, tr["x_s"] * MM, label="slave $x_s$")
    ax[0].plot(t, (tr["x_m"] - tr["x_s"]) * MM, color="C3", lw=1.2, label="$x_m - x_s$")
    ax[0].set_ylabel("position [mm]")
    ax[0].set_xlabel("time [s]")
    ax[0].set_title(f"tdpa on {SCENARIO} (seed {sc.simulation.seed}): the offset stays after every hold")
    ax[0].legend(loc="upper right", fontsize=8, ncol=3)

    for c, style in zip(CONTROLLERS, ("o-", "s-", "^-")):
        te, rms = ens[c]
        ax[1].plot(te, rms * MM, style, label=c)
    te, rms = ens["tdpa"]
    fit = rms[0] * np.sqrt(te / te[0])
    ax[1].plot(te, fit * MM, "k:", lw=1, label=r"$\propto\sqrt{t}$ (random walk)")
    ax[1].set_ylabel(r"RMS $|x_m - x_s|$ at rest [mm]")
    ax[1].set_xlabel("time of the end of the rest hold [s]")
    ax[1].set_title(f"RMS over {len(SEEDS)} seeds of the error at the end of each hold at x = 0")
    ax[1].legend(loc="upper left", fontsize=8)

    ax[2].plot(t, channel * MM, label="channel: held / skipped velocity packets")
    ax[2].plot(t, pc * MM, label=r"slave PC: $\int (v_{sd} - v_{cmd})\,dt$")
    ax[2].plot(t, (channel + pc) * MM, color="k", lw=0.8, label="sum (drift of $x_{sd}$)")
    ax[2].set_ylabel("position lost [mm]")
    ax[2].set_xlabel("time [s]")
    ax[2].set_title("where tdpa's drift comes from (same run as the top panel)")
    ax[2].legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out}")

    for c in CONTROLLERS:
        te, rms = ens[c]
        p = np.polyfit(np.log(te), np.log(rms), 1)[0]
        print(f"{c:9s} RMS at rest-hold ends [mm]: "
              + ", ".join(f"{a:.1f} s: {b * MM:.3f}" for a, b in zip(te, rms)) + f"; exponent {p:.2f}")
    ends = rest_hold_ends(tr)
    print(f"seed {sc.simulation.seed}: channel part at end {channel[-1] * MM:.2f} mm, PC part {pc[-1] * MM:.2f} mm, "
          f"x_m - x_s at rest-hold ends [mm] " + ", ".join(f"{v * MM:.2f}" for v in (tr['x_m'] - tr['x_s'])[ends]))


if __name__ == "__main__":
    main()
