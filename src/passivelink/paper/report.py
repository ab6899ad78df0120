"""`passivelink reproduce`: run the presets, write the figures and results.md."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np

from ..analysis.metrics import METRIC_LABELS, format_metric, metrics
from ..core.io import write_json, write_text
from ..engine.simulate import simulate
from ..scenario.loader import load_scenario
from . import claims as C
from . import control_rate as CR
from . import damping_map as DM
from . import figures as F

# The metrics shown in the results tables (labels from analysis/metrics.METRIC_LABELS).
_SHOWN = ("rms_position_error_m", "max_position_error_m", "final_position_error_m", "force_tracking_rmse_N",
          "peak_free_motion_feedback_N", "peak_free_motion_feedback_rate_N_per_s", "min_energy_master_J",
          "min_energy_slave_J", "passivity_violations", "operator_energy_min_J", "channel_energy_min_J", "diverged")
TABLE = tuple(m for m in METRIC_LABELS if m[0] in _SHOWN)


def _fmt(v, scale=None):
    return format_metric(v, scale, digits=3, dash="–")


def metrics_markdown(rows: dict) -> str:
    names = list(rows)
    out = ["| metric | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    for key, label, scale in TABLE:
        out.append(f"| {label} | " + " | ".join(_fmt(rows[n].get(key), scale) for n in names) + " |")
    return "\n".join(out)


def _quiet(fn, *a, **k):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*a, **k)


def reproduce(out: Path, progress=print, quick: bool = False, provenance: dict | None = None,
              schema_version: int | None = None, fig_format: str = "png", style: str | None = None) -> Path:
    """Run everything; write out/results.md, out/results.json and out/figures/*.<fig_format>.

    schema_version and provenance (what made the file: cli/common.provenance) lead results.json
    when given. fig_format (png, svg, pdf) names the figure files, and results.md links them;
    style (a Matplotlib style name or file) is applied to every figure.
    """
    out = Path(out)
    fig = out / "figures"
    fig.mkdir(parents=True, exist_ok=True)
    data: dict = {}
    if schema_version is not None:
        data["schema_version"] = schema_version
    if provenance is not None:
        data["provenance"] = provenance

    sims = {}
    for name in ("paper-simulation", "paper-experiment"):
        sc = load_scenario(name)
        sims[name] = {c: _quiet(simulate, sc, c) for c in C.ALL}
        progress(f"ran {name} with {', '.join(C.ALL)}")
    data["tables"] = {n: {c: metrics(tr) for c, tr in d.items()} for n, d in sims.items()}
    data["contact_onsets"] = {n: {c: m["contact_onsets"] for c, m in d.items()} for n, d in data["tables"].items()}

    s, e = sims["paper-simulation"], sims["paper-experiment"]
    F.tracking_figure(s["power-pc"], fig / f"fig5-power-pc.{fig_format}", "Fig. 5 equivalent: power-pc on paper-simulation", style=style)
    F.tracking_figure(s["proposed"], fig / f"fig6-proposed.{fig_format}", "Fig. 6 equivalent: proposed on paper-simulation", style=style)
    F.tracking_figure(e["proposed"], fig / f"fig8-experiment.{fig_format}", "Fig. 8 equivalent: proposed on paper-experiment", style=style)
    F.damping_figure(e["proposed"], fig / f"fig9-damping.{fig_format}", "Fig. 9 equivalent: B_act on paper-experiment", style=style)
    F.energy_figure(e["proposed"], fig / f"energy-proposed.{fig_format}", "proposed on paper-experiment: energy balance", style=style)
    F.tdot_figure(e["proposed"], fig / f"tdot.{fig_format}", "paper-experiment: delay-rate estimate (eq 27-28)", style=style)
    F.overlay_figure([s[c] for c in ("tdpa", "wave", "power-pc", "proposed")], fig / f"compare-simulation.{fig_format}",
                     "paper-simulation: tdpa, wave, power-pc, proposed", style=style)
    progress("wrote figures")

    claims = [C.spikes(), C.synchronisation(), C.force_tracking()]
    progress("checked claims 1-3")
    delays = (0.1, 0.5, 1.0) if quick else (0.05, 0.1, 0.2, 0.3, 0.5, 0.75, 1.0)
    claims.append(C.stability(delays=delays, duration_s=15.0 if quick else 30.0))
    progress("checked claim 4 (stability sweep)")
    claims.append(C.passivity())
    progress("checked claim 5")
    claims.append(C.operator_passivity())
    progress("checked claim 6")

    sens = {}
    for b in (30.0, 50.0, 77.3, 100.0, 200.0):
        sc = load_scenario("paper-simulation", [f"gains.observer_impedance_Ns_per_m={b}"])
        sens[b] = {c: metrics(_quiet(simulate, sc, c)) for c in ("power-pc", "proposed")}
    tdot = {}
    for label, ov in (("delay-derivative (default)", []),
                      ("rate-filter (0.1.0)", ["gains.tdot_estimator=rate-filter"]),
                      ("zero (Tdot = 0)", ["gains.tdot_estimator=zero"]),
                      ("unfiltered (tau 0, bound 0.99)", ["gains.tdot_filter_s=0.0", "gains.tdot_bound=0.99"])):
        sc = load_scenario("paper-experiment", ov)
        tr = _quiet(simulate, sc, "proposed")
        tdot[label] = {"metrics": metrics(tr), "mean_tdot1": float(np.mean(tr["Tdot1"][np.isfinite(tr["T1"])])),
                       "mean_tdot2": float(np.mean(tr["Tdot2"][np.isfinite(tr["T2"])])),
                       "observers_J": float(tr["E_m_obs"][-1] + tr["E_s_obs"][-1])}
    progress("ran sensitivity studies")
    ports = {}
    for name in ("paper-simulation", "paper-experiment"):
        ports[name] = {"power-pc (velocity, default)": data["tables"][name]["power-pc"],
                       "power-pc (r)": metrics(_quiet(simulate, load_scenario(name, ["gains.power_pc_port=r"]), "power-pc"))}
    data["power_pc_port"] = ports
    drift_sc = load_scenario("drift-60s")
    drift = {}
    for c in ("wave", "tdpa", "proposed"):
        tr = _quiet(simulate, drift_sc, c)
        err = tr["x_m"] - tr["x_s"]
        at_rest = np.abs(tr["v_m"]) < 1e-4  # the holds
        drift[c] = {"final_mm": float(err[-1] * 1e3), "max_abs_mm": float(np.max(np.abs(err)) * 1e3),
                    "rest_mean_abs_mm": float(np.mean(np.abs(err[at_rest])) * 1e3), "t": tr.t, "err": err}
    F.drift_figure({c: (d["t"], d["err"]) for c, d in drift.items()}, fig / f"drift.{fig_format}",
                   "drift-60s: position error x_m - x_s", style=style)
    for d in drift.values():
        d.pop("t"), d.pop("err")
    data["drift"] = drift
    progress("ran the power-pc port and drift studies")
    rates = CR.rate_table(C.ALL)
    boundary = CR.boundary_study()
    boundary["wave"] = CR.wave_boundary_study()
    F.kpr_boundary_figure(boundary, fig / f"kpr-boundary.{fig_format}", "Sampled control: largest stable K_pr (r-passivity)", style=style)
    data["control_rate"] = {"table": rates, "kpr_boundary": boundary}
    progress("ran the control-rate study")

    damping = {}
    for z, bmax in ((0.01, 20.0), (0.001, 20.0), (0.001, 200.0), (0.0001, 200.0)):
        sc = load_scenario("paper-experiment", [f"gains.zeta_m2_per_s2={z}", f"gains.b_act_max_Ns_per_m={bmax}"])
        tr = _quiet(simulate, sc, "proposed")
        damping[(z, bmax)] = {"E_m_obs": float(tr["E_m_obs"][-1]), "E_Bact": float(tr["E_Bact"][-1]),
                              "E_m_min": float(tr["E_m"].min()), "E_s_end": float(tr["E_s"][-1]),
                              "both_min": float((tr["E_m"] + tr["E_s"]).min()),
                              "saturated": float((tr["B_act"] >= bmax - 1e-12).mean()),
                              "metrics": metrics(tr)}
    progress("ran the damping study")
    zmap = DM.zeta_kpr_map()
    front = DM.pareto(zmap)
    F.zeta_map_figure(zmap, front, fig / f"zeta-kpr-map.{fig_format}", "proposed on paper-simulation: ζ × K_pr", style=style)
    checks = {}
    for r in front:
        ov = [f"gains.k_pr_Ns_per_m={r['k_pr_Ns_per_m']!r}", f"gains.zeta_m2_per_s2={r['zeta_m2_per_s2']!r}",
              *CR.sampled_overrides(1000.0)]
        sc = load_scenario("paper-simulation", ov)
        checks[(r["zeta_m2_per_s2"], r["k_pr_Ns_per_m"])] = {c: metrics(_quiet(simulate, sc, c)) for c in ("power-pc", "proposed")}
    data["zeta_kpr_map"] = {"rows": zmap, "pareto": front}
    progress("ran the zeta x K_pr map")
    text = render(data, claims, sens, tdot, e["proposed"], damping, rates, boundary, zmap, front, checks,
                  ports, drift)
    if fig_format != "png":  # the figure links of results.md name the files written
        text = re.sub(r"\(figures/([\w-]+)\.png\)", lambda m: f"(figures/{m.group(1)}.{fig_format})", text)
    write_text(out / "results.md", text)
    data["claims"] = [{"number": c.number, "title": c.title, "holds": c.holds,
                       "numbers": {k: v for k, v in c.numbers.items() if k != "table"}} for c in claims]
    # as this file has always been written: NaN kept, no newline at the end (docs/results.json)
    write_json(out / "results.json", data, default=str, allow_nan=True, end="")
    return out / "results.md"


def render(data, claims, sens, tdot, tr_energy, damping, rates, boundary, zmap, front, checks, ports, drift) -> str:
    L = []
    L.append("# Reproduction of the paper's results\n")
    L.append("Generated by `passivelink reproduce --out docs` (this file, `docs/figures/` and "
             "`docs/results.json`). Every number below was measured by running the built-in presets "
             "`paper-simulation` and `paper-experiment`; the interpretation of the paper, the parameter "
             "choices and their reasons are in [paper.md](paper.md). Every run is a sampled-data "
             "controller (`control.rendering = \"sampled\"`: the command is computed at the sampling "
             "instant from what the half measured and held over the period) at the presets' 5 kHz "
             "control rate with the plant integrated at 10 kHz, unless a section says otherwise.\n")
    L.append("## Figures\n")
    for f, cap in (("fig5-power-pc.png", "Fig. 5 equivalent: the power-based PO/PC benchmark (`power-pc`)."),
                   ("fig6-proposed.png", "Fig. 6 equivalent: the proposed controller (`proposed`)."),
                   ("fig8-experiment.png", "Fig. 8 equivalent: `proposed` on the experiment preset (encoders, random delay, loss)."),
                   ("fig9-damping.png", "Fig. 9 equivalent: the damping B_act added to the master (eq 30, sign corrected)."),
                   ("compare-simulation.png", "tdpa, wave, power-pc and proposed overlaid on paper-simulation.")):
        L.append(f"![{cap}](figures/{f})\n\n*{cap}*\n")
    for name, rows in data["tables"].items():
        L.append(f"## Results table: `{name}`\n")
        L.append(metrics_markdown(rows) + "\n")
    L.append(_bounces_body(sims_bounces(data)))
    L.append("Metric definitions: [metrics.md](metrics.md). `violations` counts steps where a post-PC "
             "observed power (r-passivity family), energy (tdpa) or energy in transit (wave) is below "
             "-1e-9; – means it does not apply: nothing is observed (direct).\n")
    L.append("## The paper's claims\n")
    for c in claims:
        L.append(f"### Claim {c.number}: {c.title} — {'holds' if c.holds else 'does not hold'}\n")
        L.append(f"*Claim:* {c.statement}\n")
        L.append(_claim_body(c))
    L.append("## Master energy balance of `proposed`\n")
    L.append(_energy_body(tr_energy, damping))
    L.append("![energy](figures/energy-proposed.png)\n")
    L.append("## Sensitivity to the observer impedance b (paper-simulation)\n")
    L.append("The paper does not give b. We use b = 100 N s/m, the first round value above "
             "K_pr/(sqrt(2)-1) = 77.3 N s/m, below which the slave PC cancels every start from rest. "
             "How the comparison moves with b:\n")
    L.append("| b [N s/m] | power-pc peak free f_fb [N] | proposed peak free f_fb [N] | power-pc peak free rate [N/s] | proposed peak free rate [N/s] | power-pc force rmse [N] | proposed force rmse [N] | proposed violations |")
    L.append("|---:|---:|---:|---:|---:|---:|---:|---:|")
    for b, r in sens.items():
        a, p = r["power-pc"], r["proposed"]
        L.append(f"| {b:g} | {_fmt(a['peak_free_motion_feedback_N'])} | {_fmt(p['peak_free_motion_feedback_N'])} | "
                 f"{_fmt(a['peak_free_motion_feedback_rate_N_per_s'])} | {_fmt(p['peak_free_motion_feedback_rate_N_per_s'])} | "
                 f"{_fmt(a['force_tracking_rmse_N'])} | {_fmt(p['force_tracking_rmse_N'])} | {_fmt(p['passivity_violations'])} |")
    L.append("")
    L.append("## Delay-rate estimate (Tdot in eq 27-28)\n")
    L.append("Tdot is estimated from packet timestamps alone (no clock synchronisation; "
             "`gains.tdot_estimator`, channel/receiver.py). The default is the derivative of the "
             "low-passed delay of the newest packet (tau 50 ms): its samples telescope, so a stationary "
             "delay has mean rate 0. The 0.1.0 estimator filtered 1 - Δsend/Δreceive once per accepted "
             "packet, weighted by Δreceive/(tau + Δreceive), and is biased under random delay. The delay "
             "here is stationary (true mean rate 0). Observers: E_m_obs + E_s_obs at the end of the run, "
             "eq 27 + eq 28 integrated. Effect on `proposed` (paper-experiment):\n")
    L.append("| estimator | mean Tdot1 | mean Tdot2 | observers E_m_obs + E_s_obs [J] |")
    L.append("|---|---:|---:|---:|")
    for label, r in tdot.items():
        L.append(f"| {label} | {r['mean_tdot1']:.4f} | {r['mean_tdot2']:.4f} | {_fmt(r['observers_J'])} |")
    L.append("")
    L.append(metrics_markdown({k: r["metrics"] for k, r in tdot.items()}) + "\n")
    L.append("![tdot](figures/tdot.png)\n")
    L.extend(render_power_pc_port(ports))
    L.extend(render_drift(drift))
    L.extend(render_control_rate(rates, boundary))
    L.extend(render_zeta_map(zmap, front, checks))
    return "\n".join(L) + "\n"


_PORT_ROWS = ("rms_position_error_m", "force_tracking_rmse_N", "peak_free_motion_feedback_N",
              "free_motion_chatter_steps", "free_motion_feedback_hf_rms_N", "passivity_violations",
              "operator_energy_min_J", "contact_onsets", "diverged")


def render_power_pc_port(ports) -> list[str]:
    """results.md section: power-pc's master PC on v_m (the default) or on r_m (gains.power_pc_port)."""
    L = ["## power-pc: the master PC on the velocity or on r\n"]
    L.append("The benchmark's master impedance PC acts on the measured velocity v_m (the textbook PC, "
             "`gains.power_pc_port = \"velocity\"`, the default since this release) or on r_m = v_m + λ x_m "
             "(`\"r\"`, how 0.1.0 read Fig. 5), which also renders α λ x_m, a spring towards the origin. "
             "Both cap α so that the master's damping stays below 0.5 × its ZOH limit "
             "(`gains.alpha_zoh_fraction`; without the cap the velocity PC diverges under sampled control, "
             "α = −P/v² growing without bound as v_m → 0):\n")
    labels = {k: (lab, sc) for k, lab, sc in METRIC_LABELS}
    for name, rows in ports.items():
        cols = list(rows)
        L.append(f"`{name}`:\n")
        L.append("| metric | " + " | ".join(cols) + " |")
        L.append("|---|" + "---:|" * len(cols))
        for key in _PORT_ROWS:
            lab, sc = labels[key]
            L.append(f"| {lab} | " + " | ".join(_fmt(rows[c].get(key), sc) for c in cols) + " |")
        L.append("")
    return L


def render_drift(drift) -> list[str]:
    """results.md section: position drift of wave and tdpa (velocity channels) next to proposed."""
    L = ["## Position drift: wave and tdpa\n"]
    L.append("wave and tdpa transmit velocity (or its wave), so no position information reaches the slave: a "
             "position error made under random delay and loss is not corrected, only not made larger. How much "
             "accumulates on `drift-60s` (60 s of reach-hold-return moves, random 50-150 ms delay, 5 % loss), "
             "x_m − x_s, with proposed (which sends r = v + λ x) for reference:\n")
    L.append("| controller | final [mm] | max abs [mm] | mean abs while the master rests [mm] |")
    L.append("|---|---:|---:|---:|")
    for c, d in drift.items():
        L.append(f"| {c} | {_fmt(d['final_mm'])} | {_fmt(d['max_abs_mm'])} | {_fmt(d['rest_mean_abs_mm'])} |")
    L.append("")
    L.append("![drift](figures/drift.png)\n")
    return L


def render_zeta_map(rows, front, checks) -> list[str]:
    """results.md section: choosing ζ (and K_pr) for proposed (paper/damping_map.py)."""
    L = ["## Choosing ζ and K_pr for proposed\n"]
    L.append("A smaller ζ damps the master harder for the same deficit (eq 30), which steadies the contact "
             "and raises the free-motion force; K_pr sets how hard the slave pulls. proposed on "
             "`paper-simulation` (sampled at 5 kHz, as the tables above): contact onsets (3 intended), the "
             "free-motion force ratio power-pc/proposed at the same K_pr (Claim 1 asks >= 5) and the rms "
             "position error. Points on the Pareto front of (fewest onsets, highest ratio) are marked *.\n")
    L.append("| ζ [m²/s²] | K_pr [N s/m] | contact onsets | force ratio | rms x_m-x_s [mm] |")
    L.append("|---:|---:|---:|---:|---:|")
    on_front = {(r["zeta_m2_per_s2"], r["k_pr_Ns_per_m"]) for r in front}
    for r in rows:
        mark = " *" if (r["zeta_m2_per_s2"], r["k_pr_Ns_per_m"]) in on_front else ""
        L.append(f"| {r['zeta_m2_per_s2']:g}{mark} | {r['k_pr_Ns_per_m']:g} | "
                 f"{'diverged' if r['diverged'] else r['contact_onsets']} | {_fmt(r['force_ratio'])} | "
                 f"{_fmt(r['rms_position_error_m'], 1e3)} |")
    L.append("")
    for (z, k), m in checks.items():
        p, a = m["proposed"], m["power-pc"]
        L.append(f"The front point ζ = {z:g} m²/s², K_pr = {k:g} N s/m under sampled control at 1 kHz "
                 f"(K_pr below the device's 21.6 N s/m ZOH limit): proposed "
                 f"{'diverges' if p['diverged'] else 'is bounded'}, {p['contact_onsets']} contact onsets, peak "
                 f"free-motion force {_fmt(p['peak_free_motion_feedback_N'])} N, "
                 f"{p['free_motion_chatter_steps']:.0f} chatter steps; power-pc "
                 f"{'diverges at ' + format(a['diverged_at_s'], '.2f') + ' s' if a['diverged'] else 'is bounded'}.\n")
    L.append("![zeta x K_pr](figures/zeta-kpr-map.png)\n")
    return L


def _rate_cell(m) -> str:
    if m["diverged"]:
        return f"diverged at {m['diverged_at_s']:.2f} s"
    return f"{_fmt(m['rms_position_error_m'], 1e3)} mm / {_fmt(m['peak_free_motion_feedback_N'])} N"


def render_control_rate(rates, boundary) -> list[str]:
    """results.md section: Table I under sampled control (paper/control_rate.py)."""
    L = ["## Sampled control: the control rate Table I needs\n"]
    L.append("A digital controller evaluates its command at the sample instant and holds it (`sampled`, "
             "every table above), which bounds a velocity gain on a device by the zero-order-hold limit "
             "b(1 + a)/(1 - a), a = exp(-b dt/m): for the Table I device (10 g, 10 N s/m) 21.6 N s/m at "
             "1 kHz, below K_pr = 32 N s/m, and 100 N s/m at 5 kHz. The paper does not give its control "
             "rate; the presets use 5 kHz (docs/paper.md). The first column is the `ideal-servo` "
             "idealisation (the actuator renders the half's gains on the device's end-of-period state, "
             "0.1.0's only model) at the presets' rate. `paper-simulation`, physics at 10 kHz, rms x_m - "
             "x_s / peak free-motion felt force, or the divergence time:\n")
    cols = list(rates)
    ctrls = list(rates[cols[0]])
    L.append("| controller | " + " | ".join(cols) + " |")
    L.append("|---|" + "---:|" * len(cols))
    for c in ctrls:
        L.append(f"| {c} | " + " | ".join(_rate_cell(rates[k][c]) for k in cols) + " |")
    L.append("")
    L.append("Largest K_pr for which `r-passivity` (eq 25, no PC) stays bounded over the first 4 s of "
             "`paper-simulation` with sampled control, both devices of mass m (10 N s/m), by bisection, "
             "against the ZOH damping limit of that device:\n")
    L.append("| rate [kHz] | m [g] | measured K_pr [N s/m] | ZOH limit [N s/m] |")
    L.append("|---:|---:|---:|---:|")
    for r in boundary["rows"]:
        L.append(f"| {r['rate_hz'] / 1e3:g} | {r['mass_kg'] * 1e3:g} | {_fmt(r['measured_Ns_per_m'])} | "
                 f"{_fmt(r['zoh_limit_Ns_per_m'])} |")
    L.append("")
    L.append("![K_pr boundary](figures/kpr-boundary.png)\n")
    L.append("The wave master renders b v_m from the sampled velocity (docs/paper.md), so `wave` is bounded "
             "only while its wave impedance b stays below the same limit for the master device: b T/m about 2 "
             "for a light viscosity. Largest bounded b, same procedure:\n")
    L.append("| rate [kHz] | m [g] | measured b [N s/m] | b T/m | ZOH limit [N s/m] |")
    L.append("|---:|---:|---:|---:|---:|")
    for r in boundary["wave"]:
        L.append(f"| {r['rate_hz'] / 1e3:g} | {r['mass_kg'] * 1e3:g} | {_fmt(r['measured_Ns_per_m'])} | "
                 f"{_fmt(r['bT_over_m'])} | {_fmt(r['zoh_limit_Ns_per_m'])} |")
    L.append("")
    return L


def sims_bounces(data):
    return data["contact_onsets"]


def _bounces_body(onsets) -> str:
    lines = ["Contact onsets (the operator makes 3 contacts; more means the slave bounces on the wall):\n",
             "| preset | " + " | ".join(next(iter(onsets.values()))) + " |",
             "|---|" + "---:|" * len(next(iter(onsets.values())))]
    for name, row in onsets.items():
        lines.append(f"| {name} | " + " | ".join(str(v) for v in row.values()) + " |")
    if all(row.get("proposed", 0) <= 3 for row in onsets.values()):
        return "\n".join(lines) + "\n\nproposed makes steady contacts.\n"
    lines.append("\nWith the delay of the presets the unprotected and the proposed controllers keep a bounded "
                 "contact oscillation of a few hertz: the slave leaves and re-touches the wall while the "
                 "operator holds (visible in the Fig. 6 and 8 equivalents). The paper shows a steady contact. "
                 "power-pc and wave damp it with their extra master damping and impedance.\n")
    return "\n".join(lines) + "\n"


def _claim_body(c) -> str:
    n = c.numbers
    if c.number == 1:
        s = (f"Peak free-motion felt force: power-pc {n['peak_free_force_power_pc_N']:.3g} N, proposed "
             f"{n['peak_free_force_proposed_N']:.3g} N (ratio {n['force_ratio']:.2g}). Peak free-motion "
             f"force rate: power-pc {n['peak_free_rate_power_pc_N_per_s']:.3g} N/s, proposed "
             f"{n['peak_free_rate_proposed_N_per_s']:.3g} N/s (ratio {n['rate_ratio']:.2g}).\n")
        s += (f"\nWhat the spikes are, measured over free motion (docs/metrics.md): chatter steps (a felt-force "
              f"step > 10 mN one way and back the next) power-pc {n['free_motion_chatter_steps_power_pc']:.0f}, "
              f"proposed {n['free_motion_chatter_steps_proposed']:.0f}; mean |df_fb/dt| power-pc "
              f"{n['free_motion_feedback_total_variation_N_per_s_power_pc']:.3g} N/s, proposed "
              f"{n['free_motion_feedback_total_variation_N_per_s_proposed']:.3g} N/s; high-pass (50 Hz) rms "
              f"power-pc {n['free_motion_feedback_hf_rms_N_power_pc'] * 1e3:.3g} mN, proposed "
              f"{n['free_motion_feedback_hf_rms_N_proposed'] * 1e3:.3g} mN. ")
        cp, cq = n["free_motion_chatter_steps_power_pc"], n["free_motion_chatter_steps_proposed"]
        if cp >= 10 and cq <= cp / 10:
            s += "By these, proposed does remove the benchmark's chatter; the peak-rate criterion of the claim misses it.\n"
        else:
            s += ("With its PC on the velocity and its gain capped below the ZOH limit, the benchmark "
                  "hardly chatters here, so there is little for proposed to remove (0.1.0's r-port form "
                  "chatters more: see \"power-pc: the master PC on the velocity or on r\").\n")
        if not c.holds:
            force_half = ("the force-magnitude half holds. The rate half does not"
                          if n["force_ratio"] >= 5 else
                          f"neither half holds. The peak force is {n['force_ratio']:.2g}x lower, not 5x: the "
                          "benchmark's master PC is capped at half the ZOH limit of the device "
                          "(gains.alpha_zoh_fraction), which also caps the felt force it can add. The rate half fails")
            s += (f"\n*Why not:* {force_half}, for two measured "
                  "reasons. (1) The benchmark's felt force is large and smooth: with b large enough for "
                  "the slave PC to let motion start (b >= K_pr/(sqrt 2 - 1)), eq 27 is dominated by "
                  "-b r_m^2/2, a deficit the master PC absorbs with alpha = -P_m^o/v_m^2 up to its cap, "
                  f"a large extra damping -- {n['peak_free_force_power_pc_N']:.2g} N of felt force at its "
                  "free-motion peak (Fig. 5 equivalent). "
                  "(2) The fastest changes of proposed's felt force come from the channel, not from the "
                  "damping law: without the B_act v_m term its peak free-motion rate is "
                  f"{n['peak_free_rate_proposed_received_force_N_per_s']:.3g} N/s. Under random "
                  "per-packet delay the receiver holds the newest packet, so the received force is a "
                  "staircase whose steps span several periods of the slave's force; in power-pc the "
                  "smooth alpha v_m term dominates the felt force and masks it. See the b-sensitivity "
                  "table below.\n")
        return s + "\n"
    if c.number == 2:
        return (f"{n['holds']} hold phases of 3 s in `drift-60s`. proposed: slowest settling below 0.5 mm "
                f"{n['max_settle_time_s']:.3g} s; largest error at the end of a hold "
                f"{n['proposed_hold_end_error_max_m'] * 1e3:.3g} mm; growth of the hold-end error from the "
                f"first to the second half of the run {n['proposed_drift_growth_m'] * 1e3:.3g} mm. tdpa: "
                f"largest hold-end error {n['tdpa_hold_end_error_max_m'] * 1e3:.3g} mm, growth "
                f"{n['tdpa_drift_growth_m'] * 1e3:.3g} mm, final {n['tdpa_final_error_m'] * 1e3:.3g} mm "
                "(velocity is integrated and the slave PC modifies it: the offset accumulates as a random walk, "
                "so on one run its growth may have either sign and moves with the arithmetic's last bits; over "
                "100 seeds its RMS grows ~ t^0.4-0.5: [tdpa-drift.md](tdpa-drift.md)).\n\n")
    if c.number == 3:
        parts = []
        for k in n:
            if k.endswith("_rmse_N"):
                name = k[:-7]
                parts.append(f"`{name}`: RMS error {n[k]:.3g} N, peak contact force "
                             f"{n[name + '_peak_contact_N']:.3g} N, ratio {n[name + '_relative'] * 100:.3g} %")
        return "; ".join(parts) + ".\n\n"
    if c.number == 4:
        table = n["table"]
        scen = sorted({k[0] for k in table})
        chans = list(dict.fromkeys(k[1] for k in table))
        ctrls = list(dict.fromkeys(k[2] for k in table))
        lines = [f"Stable = not diverged and max |x_m - x_s| < {C.WORKSPACE_ERROR_M * 1e3:g} mm over the run.\n"]
        for s in scen:
            lines.append(f"`{s}`:\n")
            lines.append("| channel | " + " | ".join(ctrls) + " |")
            lines.append("|---|" + "---|" * len(ctrls))
            for ch in chans:
                lines.append(f"| {ch} | " + " | ".join("stable" if table[(s, ch, c)] else "**unstable**" for c in ctrls) + " |")
            lines.append("")
        fu = n["first_unstable_delay_s"]
        lines.append("Smallest constant delay at which the unprotected controllers fail: " +
                     ", ".join(f"{k}: {'none up to 1 s' if v is None else f'{v:g} s'}" for k, v in fu.items()) + ".\n")
        lines.append("With a firm grasp and a moderate wall (paper-simulation) even the unprotected "
                     "controllers stay bounded: the operator's hand and the devices' 10 N s/m viscosity "
                     "damp the loop. With a light grasp pushing on a stiff wall they fail.\n")
        return "\n".join(lines) + "\n"
    if c.number == 5:
        worst = min(v for k, v in n.items() if k.endswith("_min_P_s_W"))
        fin = all(v for k, v in n.items() if k.endswith("_all_finite"))
        return (f"Smallest post-PC slave observer power over the presets: {worst:.3g} W (tolerance 1e-9 W); "
                f"all physical columns finite: {'yes' if fin else 'no'}. tests/test_claims.py repeats the "
                "check with hypothesis over random delays, losses, gains and stiffness.\n\n")
    if c.number == 6:
        t = n["table"]
        ctrls = list(dict.fromkeys(k[2] for k in t))
        cols = list(dict.fromkeys(k[:2] for k in t))
        lines = ["min over the run of the energy the operator put in, ∫ f_h v_m dt [J] (negative: energy "
                 "returned to the operator's hand; `operator_energy_min_J`):\n",
                 "| controller | " + " | ".join(f"{name}, {v:g} N s/m" for v, name in cols) + " |",
                 "|---|" + "---:|" * len(cols)]
        for ctrl in ctrls:
            cells = []
            for v, name in cols:
                r = t[(v, name, ctrl)]
                cells.append("diverged" if r["diverged"] else _fmt(r["operator_energy_min_J"]))
            lines.append(f"| {ctrl} | " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n\n"
    return "\n"


def _energy_body(tr, damping) -> str:
    em_obs = tr["E_m_obs"][-1]
    eb = tr["E_Bact"][-1]
    em = tr["E_m"]
    es = tr["E_s"]
    both = em + es
    text = (f"On `paper-experiment` (ζ = 0.01 m²/s², B_act ≤ 20 N s/m): the master observer (eq 27) "
            f"integrates to {em_obs:.3g} J; the adaptive damping dissipates {eb:.3g} J (∫ B_act v_m² dt, "
            f"{abs(eb / em_obs) * 100:.2g} % of the deficit); the master balance ends at {em[-1]:.3g} J "
            f"(minimum {em.min():.3g} J). The slave port after its PC ends at {es[-1]:.3g} J and is never "
            f"negative. Both ports together end at {both[-1]:.3g} J (minimum {both.min():.3g} J).\n\n")
    text += ("More damping does not close the gap (same preset):\n\n"
             "| ζ [m²/s²] | B_act bound [N s/m] | ∫P_m^o dt [J] | ∫B_act v_m² dt [J] | min master balance [J] | "
             "time at the bound | both ports, min [J] | rms x_m-x_s [mm] | peak free f_fb [N] |\n"
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n")
    for (z, bmax), d in damping.items():
        m = d["metrics"]
        text += (f"| {z:g} | {bmax:g} | {d['E_m_obs']:.3g} | {d['E_Bact']:.3g} | {d['E_m_min']:.3g} | "
                 f"{d['saturated'] * 100:.0f} % | {d['both_min']:.3g} | {m['rms_position_error_m'] * 1e3:.3g} | "
                 f"{m['peak_free_motion_feedback_N']:.3g} |\n")
    b = tr.scenario.gains.observer_impedance_Ns_per_m
    wave_term = float(np.sum(-0.5 * b * tr["r_m"] ** 2) * tr.scenario.simulation.dt_s)
    passive_master = em.min() >= -1e-9
    text += "\n*What this shows:* "
    if passive_master:
        text += "with the damping's dissipation counted, the master balance stays non-negative.\n"
    else:
        text += ("eq 30 does **not** keep the master port passive in the observer's sense. The "
                 f"master's deficit is the -b r_m²/2 term of eq 27 (∫ -b r_m²/2 dt = {wave_term:.3g} J of "
                 f"the {em_obs:.3g} J): the energy that the split of "
                 "eq 16 books at the master and credits to the slave (+b r_sd²/2 in eq 28). It depends "
                 "on r_m = v_m + λ x_m, so it is there even when the master moves slowly. Damping on "
                 "v_m removes little of it: stronger damping (smaller ζ, higher bound) slows the master "
                 "and raises the felt force, yet the master balance stays negative. ")
        text += ("The two ports together " + ("stay non-negative in this run: the slave's surplus covers "
                 "the master's deficit.\n" if both.min() >= -1e-9 else
                 "are slightly negative too, so the channel as observed is not passive either.\n"))
    return text
