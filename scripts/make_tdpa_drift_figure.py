"""Figure and numbers for docs/tdpa-drift.md: the position drift of the velocity-based TDPA.

Runs the built-in `drift-60s` scenario (60 s of reach-hold-return moves in free space, uniform
50-150 ms delay and 5 % loss each way) with tdpa, wave and proposed over SEEDS seeds, writes
docs/figures/tdpa-drift.png and the doc's numbers paragraph (a generated section).

    .venv/bin/python scripts/make_tdpa_drift_figure.py [--out docs/figures/tdpa-drift.png]
    .venv/bin/python scripts/make_tdpa_drift_figure.py --check    exit 1 if the paragraph is stale

Why 100 seeds: one tdpa run is chaotic in its last bits -- a change of the arithmetic at the
rounding level (2026-12-17: divisions written as products with reciprocals) moved seed 2's
end-of-hold offsets by millimetres, and the RMS over 12 seeds at 60 s from 2.27 to 1.40 mm
(fitted exponent 0.74 -> 0.26). What is reproducible is the ensemble: its RMS, and the exponent
with its bootstrap interval over the seeds.
"""

from __future__ import annotations

import argparse
import sys
import textwrap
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
SEEDS = range(100)
BOOTSTRAP = 2000  # resamples of the seeds for the exponent's interval
DOC = ROOT / "docs" / "tdpa-drift.md"
BEGIN, END = "<!-- BEGIN drift-numbers -->\n", "<!-- END drift-numbers -->"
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


def exponent(t, rms):
    """p of the least-squares fit rms ~ t^p (a random walk: 1/2; a bounded error: ~0)."""
    return float(np.polyfit(np.log(t), np.log(rms), 1)[0])


def exponent_interval(t, errors, rng):
    """5th and 95th percentiles of the fitted exponent over BOOTSTRAP resamples of the seeds."""
    n = errors.shape[0]
    ps = [exponent(t, np.sqrt(np.mean(errors[rng.integers(0, n, n)] ** 2, axis=0))) for _ in range(BOOTSTRAP)]
    return tuple(float(v) for v in np.percentile(ps, [5, 95]))


def mm_list(values) -> str:
    return ", ".join(f"{v * MM:.2f}".replace("-", "−") for v in values)


def section(ens, errors, seed, tr, channel, pc, wave_violations) -> str:
    """The doc's numbers paragraph from the runs (tr, channel, pc: the top panel's run, `seed`)."""
    te, rms = ens["tdpa"]
    p = exponent(te, rms)
    lo, hi = exponent_interval(te, errors["tdpa"], np.random.default_rng(0))
    _, wrms = ens["wave"]
    ends = rest_hold_ends(tr)
    n = len(SEEDS)
    reading = ("consistent with a random walk (exponent 1/2)" if lo <= 0.5 <= hi else
               "not the random walk's 1/2")
    text = (f"*Top:* `tdpa` on the built-in `{SCENARIO}` (seed {seed}: 60 s of reach-hold-return moves in "
            f"free space, uniform 50–150 ms delay and 5 % Bernoulli loss each way). After every move the slave "
            f"settles at a different offset and stays there through each 3 s hold: {mm_list((tr['x_m'] - tr['x_s'])[ends])} mm "
            f"at the ends of the successive holds at x = 0 (one run: its offsets move by millimetres with a change "
            f"of the arithmetic's last bits). *Middle:* RMS over {n} seeds of x_m − x_s at the end of each hold at "
            f"x = 0. For `tdpa` it grows from {rms[0] * MM:.2f} mm at {te[0]:.1f} s to {rms[-1] * MM:.2f} mm at "
            f"{te[-1]:.1f} s, fitted exponent {p:.2f} (5–95 % over {BOOTSTRAP} bootstrap resamples of the seeds: "
            f"{lo:.2f}–{hi:.2f}; {reading}). `wave`, which sends waves instead of raw velocity, drifts far less on "
            f"the same channel ({wrms[0] * MM:.3f} → {wrms[-1] * MM:.3f} mm), but on this channel it is not passive: "
            f"held and skipped waves make its channel energy E_m − E_s negative in {wave_violations:,} of the "
            f"{tr.array.shape[0]:,} rows (`passivity_violations`). `proposed` sends r = v + λx, which carries "
            f"position: its RMS stays at or below {max(ens['proposed'][1]) * MM:.3f} mm. *Bottom:* the decomposition above for "
            f"the top run: at 60 s the channel accounts for {channel[-1] * MM:.2f} mm and the PC for "
            f"{pc[-1] * MM:.2f} mm.")
    return BEGIN + "\n".join(textwrap.wrap(text, width=100, break_on_hyphens=False)) + "\n" + END


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "figures" / "tdpa-drift.png")
    ap.add_argument("--check", action="store_true", help="exit 1 if the doc's paragraph is stale (no figure)")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")

    ens, errors = {}, {}
    for c in CONTROLLERS:
        rows = []
        for seed in SEEDS:
            tr = simulate(load_scenario(SCENARIO, [f"simulation.seed={seed}"]), c)
            ends = rest_hold_ends(tr)
            rows.append((tr["x_m"] - tr["x_s"])[ends])
            t_ends = tr.t[ends]
        errors[c] = np.array(rows)
        ens[c] = (t_ends, np.sqrt(np.mean(errors[c] ** 2, axis=0)))

    sc = load_scenario(SCENARIO)
    tr = simulate(sc, "tdpa")
    t = tr.t
    flight, channel, pc = decompose(tr, sc)
    assert np.allclose(tr["x_m"] - tr["x_sd"], flight + channel + pc, atol=1e-12)
    from passivelink.analysis.metrics import metrics

    wave_violations = int(metrics(simulate(sc, "wave"))["passivity_violations"])
    sys.path.insert(0, str(ROOT / "scripts"))
    import generated_section

    text = generated_section.render(DOC, BEGIN, END, section(ens, errors, sc.simulation.seed, tr, channel, pc, wave_violations))
    if args.check:
        return generated_section.main(["--check"], DOC, text, "make_tdpa_drift_figure.py")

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
    generated_section.main([], DOC, text, "make_tdpa_drift_figure.py")

    for c in CONTROLLERS:
        te, rms = ens[c]
        p = np.polyfit(np.log(te), np.log(rms), 1)[0]
        print(f"{c:9s} RMS at rest-hold ends [mm]: "
              + ", ".join(f"{a:.1f} s: {b * MM:.3f}" for a, b in zip(te, rms)) + f"; exponent {p:.2f}")
    ends = rest_hold_ends(tr)
    print(f"seed {sc.simulation.seed}: channel part at end {channel[-1] * MM:.2f} mm, PC part {pc[-1] * MM:.2f} mm, "
          f"x_m - x_s at rest-hold ends [mm] " + ", ".join(f"{v * MM:.2f}" for v in (tr['x_m'] - tr['x_s'])[ends]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
