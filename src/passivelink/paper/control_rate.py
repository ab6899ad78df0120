"""Table I under sampled control: which control rate the paper's gains need.

The paper never states its control rate. Under `control.rendering = "sampled"` a half's command is
evaluated at the sample instant and held (zero-order hold), so a velocity gain on a device is
bounded by blocks/device.zoh_damping_limit: for the Table I device (10 g, 10 N s/m) 21.6 N s/m at
1 kHz, below K_pr = 32 N s/m. Two measurements, both in results.md ("Sampled control"):

- `rate_table`: every controller on `paper-simulation` with sampled control at 1, 2, 5 and 10 kHz
  (the physics integrated at 10 kHz or the control rate if faster), next to the ideal-servo run;
- `kpr_boundary`: the largest K_pr for which `r-passivity` (eq 25, no PC) stays bounded on the
  first 4 s of `paper-simulation` with both devices of mass m, by bisection, against the ZOH limit;
- `wave_boundary_study`: the same for the wave impedance b of `wave`, reported as b T/m.
"""

from __future__ import annotations

import warnings

import numpy as np

from ..analysis.metrics import metrics
from ..blocks.device import zoh_damping_limit
from ..engine.simulate import simulate
from ..scenario.loader import load_scenario

RATES_HZ = (1000.0, 2000.0, 5000.0, 10000.0)
PHYSICS_DT_S = 1e-4  # physics step of the study: 10 kHz, or the control period if shorter


def sampled_overrides(rate_hz: float) -> list[str]:
    dt = 1.0 / rate_hz
    substeps = max(1, int(round(dt / PHYSICS_DT_S)))
    return ["control.rendering=sampled", f"simulation.dt_s={dt!r}", f"simulation.physics_substeps={substeps}"]


def rate_table(controllers, preset: str = "paper-simulation", rates=RATES_HZ) -> dict:
    """{column label: {controller: metrics}}: ideal-servo at the preset's rate, then sampled per rate."""
    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = load_scenario(preset, ["control.rendering=ideal-servo"])
        out[f"ideal-servo, {1 / sc.simulation.dt_s:g} Hz"] = {c: metrics(simulate(sc, c)) for c in controllers}
        for rate in rates:
            sc = load_scenario(preset, sampled_overrides(rate))
            out[f"sampled, {rate:g} Hz"] = {c: metrics(simulate(sc, c)) for c in controllers}
    return out


def _bounded(controller: str, gain_key: str, gain: float, mass_kg: float, rate_hz: float, preset: str,
             duration_s: float) -> bool:
    sc = load_scenario(preset, sampled_overrides(rate_hz) + [
        f"simulation.duration_s={duration_s}", f"master.mass_kg={mass_kg!r}", f"slave.mass_kg={mass_kg!r}",
        f"gains.{gain_key}={gain!r}"])
    return not simulate(sc, controller).diverged


def gain_boundary(mass_kg: float, rate_hz: float, controller: str = "r-passivity", gain_key: str = "k_pr_Ns_per_m",
                  preset: str = "paper-simulation", duration_s: float = 4.0, iterations: int = 10) -> float:
    """Largest gain [N s/m] (`gains.<gain_key>`) with a bounded run of `controller`, both devices of
    mass m, sampled control at rate_hz: geometric bisection between 1 and 5000 N s/m."""
    lo, hi = 1.0, 5000.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if not _bounded(controller, gain_key, lo, mass_kg, rate_hz, preset, duration_s):
            return float("nan")
        if _bounded(controller, gain_key, hi, mass_kg, rate_hz, preset, duration_s):
            return hi
        for _ in range(iterations):
            mid = float(np.sqrt(lo * hi))
            ok = _bounded(controller, gain_key, mid, mass_kg, rate_hz, preset, duration_s)
            lo, hi = (mid, hi) if ok else (lo, mid)
    return float(np.sqrt(lo * hi))


def kpr_boundary(mass_kg: float, rate_hz: float, **kw) -> float:
    """Largest K_pr of r-passivity (eq 25) with a bounded run (gain_boundary)."""
    return gain_boundary(mass_kg, rate_hz, "r-passivity", "k_pr_Ns_per_m", **kw)


def wave_boundary_study(masses_kg=(0.01, 0.05), rates=RATES_HZ, viscosity=10.0) -> list[dict]:
    """The wave impedance b at which `wave` stops being bounded (its master renders b v_m from the
    sampled velocity), as b T/m, against the ZOH damping limit of the master device."""
    rows = []
    for rate in rates:
        for m in masses_kg:
            b = gain_boundary(m, rate, "wave", "wave_impedance_Ns_per_m")
            rows.append({"rate_hz": rate, "mass_kg": m, "measured_Ns_per_m": b, "bT_over_m": b / rate / m,
                         "zoh_limit_Ns_per_m": zoh_damping_limit(m, viscosity, 1.0 / rate)})
    return rows


def boundary_study(masses_kg=(0.005, 0.01, 0.02, 0.05), rates=RATES_HZ, viscosity=10.0) -> dict:
    """Measured K_pr boundary and the ZOH damping limit per (rate, mass)."""
    rows = []
    for rate in rates:
        for m in masses_kg:
            rows.append({"rate_hz": rate, "mass_kg": m, "measured_Ns_per_m": kpr_boundary(m, rate),
                         "zoh_limit_Ns_per_m": zoh_damping_limit(m, viscosity, 1.0 / rate)})
    return {"viscosity_Ns_per_m": viscosity, "rows": rows}
