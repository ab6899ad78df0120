"""Displayed impedance: what the operator feels, Z_d(jw) = F_h/V_h, against the environment's Z_e(jw).

The operator is replaced by a known force source (operator.kind = "force"): a constant preload
that holds the slave in contact with walls[0] (placed at x = 0, where the slave starts, so the
environment is the linear Kelvin-Voigt impedance Z_e(s) = B + K/s while contact lasts) plus a
periodic multisine (operator.excitation, blocks/operator.multisine_force). Control is sampled.
From the rows after `settle_s` + one period, the hand force f_h (held over each period) and the
master's mean velocity over the same period, (x_m[n+1] - x_m[n])/dt, give the admittance by
Welch's averaged cross-spectrum (scipy.signal.csd / welch over whole excitation periods,
rectangular window, so every tone is one bin without leakage): Y = S_fv/S_ff (the H1 estimate, exact for a noise-free input), and
Z_d = 1/Y at the tone frequencies; scipy.signal.coherence says where the response is linear in the
input (coherence > COHERENCE_MIN; the rest is shown faint and left out of every number).

Numbers per controller and delay:
- transparency error |Z_d - Z_e|/|Z_e| over the band (median, max over coherent tones);
- displayed stiffness K_d, damping B_d and mass M_d: the least-squares fit of
  Z_d(jw) ~ B_d + j (M_d w - K_d/w) over the coherent tones up to `fit_max_hz`;
- analytic Z_d where one exists (constant delay T each way, linear everything):
  wave (Niemeyer-Slotine) Z_d = Z_m + b (Z_e' + b tanh sT)/(b + Z_e' tanh sT),
  direct Z_d = Z_m + e^{-2sT} Z_e', where Z_m = m_m s + b_m + B_m + K_m/s is the master device and
  Z_e' = Z_c (Z_s + Z_e)/(Z_c + Z_s + Z_e) what the slave's command port sees: the coupling PD
  Z_c = B_c + K_c/s in series with the slave device Z_s and the environment. T is the delay the
  engine realises, max(1, ceil(d/dt)) periods (channel/schedule.arrival_step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from ..blocks.operator import multisine_tones
from ..controllers import get_controller
from ..scenario import config as cfg
from ..scenario.config import Scenario
from ..sweep.grid import GridAxis
from ..sweep.runner import SweepPlan, run_sweep
from .zwidth import M_DIV, MapError, sampled, with_delay

COHERENCE_MIN = 0.95


@dataclass(frozen=True)
class Excitation:
    """The known force source: preload [N] + multisine (rms [N], band [Hz], period [s])."""

    preload_N: float = 1.0
    rms_N: float = 0.1
    f_min_hz: float = 0.5
    f_max_hz: float = 50.0
    period_s: float = 2.0
    settle_s: float = 2.0
    periods: int = 6  # analysed periods after settle_s + one period

    @property
    def start_s(self) -> float:
        return self.settle_s + self.period_s  # rows analysed from here

    @property
    def duration_s(self) -> float:
        return self.start_s + self.periods * self.period_s


def identification_scenario(base: Scenario, controller: str, delay_s: float, ex: Excitation) -> Scenario:
    """The scenario of one identification run (module doc): force source, wall at 0, sampled, delay."""
    if ex.periods < 2:
        raise MapError(f"--periods {ex.periods}: at least 2 periods are needed for an averaged spectrum")
    if ex.preload_N < 0 or ex.rms_N <= 0:
        raise MapError("--preload must be >= 0 N and --rms > 0 N")
    sc = sampled(with_delay(base, delay_s))
    data = sc.model_dump()
    data["operator"] = {"kind": "force", "forces": [{"start_s": 0.0, "force_N": ex.preload_N}],
                        "excitation": {"kind": "multisine", "rms_N": ex.rms_N, "f_min_hz": ex.f_min_hz,
                                       "f_max_hz": ex.f_max_hz, "period_s": ex.period_s, "start_s": ex.settle_s}}
    data["simulation"]["duration_s"] = ex.duration_s + sc.simulation.dt_s  # one more row: the last mean velocity
    if not get_controller(controller).local:
        if not sc.environment.walls:
            raise MapError("environment.walls: the scenario has no wall; transparency identifies against walls[0]")
        data["environment"]["walls"][0]["position_m"] = 0.0
        data["environment"]["walls"][0]["side"] = 1
        data["environment"]["walls"][0]["model"] = "kelvin-voigt"
    else:
        data["gains"]["virtual_wall_position_m"] = 0.0
    try:
        return Scenario.model_validate(data)
    except ValueError as exc:  # pydantic ValidationError: a bad excitation (e.g. above Nyquist)
        msg = exc.errors()[0]["msg"] if hasattr(exc, "errors") else str(exc)
        raise MapError(f"transparency excitation: {msg.removeprefix('Value error, ')}") from None


def environment_impedance(sc: Scenario, controller: str, s: np.ndarray) -> np.ndarray:
    """Z_e(s) = B + K/s [N s/m] of the environment the map varies (walls[0] or the virtual wall)."""
    if get_controller(controller).local:
        k, b = sc.gains.virtual_wall_stiffness_N_per_m, sc.gains.virtual_wall_damping_Ns_per_m
    else:
        w = sc.environment.walls[0]
        k, b = w.stiffness_N_per_m, w.damping_Ns_per_m
    return b + k / s


def device_impedance(dev: cfg.Device, s: np.ndarray) -> np.ndarray:
    """Z(s) = m s + b + B + K/s [N s/m] of a device with its local feedback (eq 22-24)."""
    return dev.mass_kg * s + dev.viscosity_Ns_per_m + dev.local_damping_Ns_per_m + dev.local_stiffness_N_per_m / s


def realised_delay_s(delay_s: float, dt: float) -> float:
    """The one-way delay a constant delay d becomes: max(1, ceil(d/dt)) periods."""
    return max(1, math.ceil(delay_s / dt - 1e-9)) * dt


def wave_displayed_impedance(z_env, b, s, T):
    """Z_d = b (Z_e + b tanh sT)/(b + Z_e tanh sT) [N s/m]: the impedance at the master port of a
    wave channel of impedance b with constant delay T each way, terminated by Z_e (Niemeyer-Slotine)."""
    th = np.tanh(s * T)
    return b * (z_env + b * th) / (b + z_env * th)


def slave_port_impedance(sc: Scenario, z_env, s):
    """Z_e' = Z_c (Z_s + Z_e)/(Z_c + Z_s + Z_e): the coupling PD in series with slave device + environment."""
    g = sc.gains
    z_c = g.coupling_damping_Ns_per_m + g.coupling_stiffness_N_per_m / s
    z_load = device_impedance(sc.slave, s) + z_env
    return z_c * z_load / (z_c + z_load)


def analytic_displayed_impedance(sc: Scenario, controller: str, delay_s: float, s: np.ndarray):
    """The module doc's analytic Z_d for wave and direct (None for the other controllers)."""
    if controller not in ("wave", "direct"):
        return None
    T = realised_delay_s(delay_s, sc.simulation.dt_s)
    z_e = slave_port_impedance(sc, environment_impedance(sc, controller, s), s)
    z_m = device_impedance(sc.master, s)
    if controller == "wave":
        return z_m + wave_displayed_impedance(z_e, sc.gains.wave_impedance_Ns_per_m, s, T)
    return z_m + np.exp(-2.0 * s * T) * z_e


@dataclass
class TransparencyResult:
    controller: str
    delay_s: float
    freq_hz: np.ndarray  # the tone frequencies [Hz]
    z_d: np.ndarray  # identified displayed impedance [N s/m], complex
    coherence: np.ndarray  # [-]
    z_e: np.ndarray  # environment impedance [N s/m]
    z_analytic: np.ndarray | None
    diverged: bool
    contact_lost_rows: int  # analysed rows without contact (the environment was not linear there)
    coherence_min: float = COHERENCE_MIN

    @property
    def label(self) -> str:
        return f"{self.controller}, {1e3 * self.delay_s:g} ms"

    @property
    def good(self) -> np.ndarray:
        return np.isfinite(self.z_d) & (self.coherence > self.coherence_min)


def identify(f_h: np.ndarray, v_h: np.ndarray, dt: float, ex: Excitation):
    """(tone frequencies [Hz], Z_d [N s/m], coherence) from a known force f_h and velocity v_h
    (module doc: H1 estimate by scipy.signal.csd/welch over whole periods)."""
    from scipy import signal  # lazy: scipy only for identification

    nper = int(round(ex.period_s / dt))
    # Whole periods, rectangular window: the excitation is periodic in the segment, so a response in
    # periodic steady state has no leakage and every tone is exactly one bin (a Hann window would
    # leak the preload's bin 0 into the first tone).
    kw = dict(fs=1.0 / dt, window="boxcar", nperseg=nper, noverlap=0, detrend="constant")
    f, p_ff = signal.welch(f_h, **kw)
    _, p_fv = signal.csd(f_h, v_h, **kw)
    _, coh = signal.coherence(f_h, v_h, **kw)
    tones = np.array(multisine_tones(ex.f_min_hz, ex.f_max_hz, ex.period_s), dtype=np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = p_ff[tones] / p_fv[tones]
    return f[tones], z, coh[tones]


def fit_displayed(freq_hz, z_d, good, fit_max_hz) -> dict:
    """Least squares Z_d(jw) ~ B_d + j (M_d w - K_d/w) over the good tones <= fit_max_hz:
    {stiffness_N_per_m, damping_Ns_per_m, mass_kg, tones} (None where fewer than 3 tones)."""
    sel = good & (freq_hz <= fit_max_hz)
    if sel.sum() < 3:
        return {"stiffness_N_per_m": None, "damping_Ns_per_m": None, "mass_kg": None, "tones": int(sel.sum())}
    w = 2 * np.pi * freq_hz[sel]
    z = z_d[sel]
    A = np.column_stack([w, -1.0 / w])
    (m_d, k_d), *_ = np.linalg.lstsq(A, z.imag, rcond=None)
    return {"stiffness_N_per_m": float(k_d), "damping_Ns_per_m": float(np.mean(z.real)), "mass_kg": float(m_d),
            "tones": int(sel.sum())}


def relative_error(z, ref, good) -> dict:
    """|z - ref|/|ref| over the good tones: median and max (None if no tone is good)."""
    if not good.any():
        return {"median": None, "max": None, "tones": 0}
    e = np.abs(z[good] - ref[good]) / np.abs(ref[good])
    return {"median": float(np.median(e)), "max": float(np.max(e)), "tones": int(good.sum())}


def transparency(base: Scenario, controllers: list[str], delays_s: list[float], ex: Excitation = Excitation(),
                 scheduler: str | None = None, workers: int | None = None, progress=None, stop=None):
    """One identification run per (controller, delay), through the sweep runner (local or Dask);
    returns (list of TransparencyResult, wall time [s])."""
    if not controllers:
        raise MapError("--controller: give at least one")
    for c in controllers:
        get_controller(c)
    if not delays_s:
        raise MapError("--delay: give at least one delay")
    keys = [(c, float(d)) for c in controllers for d in delays_s]
    pts = [identification_scenario(base, c, d, ex) for c, d in keys]
    out: list[TransparencyResult] = []
    wall = 0.0
    # A few runs per batch: each keeps its full trace until analysed (~30 MB for 16 s at 5 kHz),
    # so a batch is as wide as the cores, not as the whole list.
    width = max(2, numba.get_num_threads())
    for a in range(0, len(pts), width):
        sub = list(range(a, min(a + width, len(pts))))
        plan = SweepPlan(scenario=base.name, axes=[GridAxis("point", ("point",), tuple(sub))],
                         points=[((i,), pts[i]) for i in sub], controllers=list(dict.fromkeys(keys[i][0] for i in sub)),
                         seeds=1, runs=[(j, keys[i][0], pts[i].simulation.seed) for j, i in enumerate(sub)],
                         trace_runs=tuple(range(len(sub))))
        cb = (lambda done, steps, a=a: progress(a + done, len(pts))) if progress else None
        res = run_sweep(plan, scheduler=scheduler, workers=workers, chunk_runs=1, progress=cb, stop=stop)
        wall += res.wall_s
        for j, i in enumerate(sub):
            if j in res.traces:
                c, d = keys[i]
                out.append(analyse(res.traces.pop(j), pts[i], c, d, ex, diverged=bool(res.metrics[j][M_DIV] > 0.5)))
        if res.interrupted:
            break
    return out, wall


def analyse(arr: np.ndarray, sc: Scenario, controller: str, delay_s: float, ex: Excitation,
            diverged: bool = False) -> TransparencyResult:
    """A TransparencyResult from one run's trace array (columns of the controller's trace)."""
    cols = get_controller(controller).columns
    dt = sc.simulation.dt_s
    n0 = int(round(ex.start_s / dt))
    n1 = n0 + ex.periods * int(round(ex.period_s / dt))
    tones = np.array(multisine_tones(ex.f_min_hz, ex.f_max_hz, ex.period_s), dtype=float) / ex.period_s
    s = 2j * np.pi * tones
    z_e = environment_impedance(sc, controller, s)
    if diverged or arr.shape[0] < n1 + 1:
        nan = np.full(tones.shape, np.nan + 0j)
        return TransparencyResult(controller, delay_s, tones, nan, np.zeros(tones.shape), z_e,
                                  analytic_displayed_impedance(sc, controller, delay_s, s), True, 0)
    x_m = arr[:, cols.index("x_m")]
    f_h = arr[n0:n1, cols.index("f_h")]
    v_h = (x_m[n0 + 1:n1 + 1] - x_m[n0:n1]) / dt
    freq, z_d, coh = identify(f_h, v_h, dt, ex)
    if get_controller(controller).local:
        lost = int(np.sum(x_m[n0:n1] <= 0.0)) if sc.gains.virtual_wall_unilateral else 0
    else:
        lost = int(np.sum(np.abs(arr[n0:n1, cols.index("f_e")]) <= 0.0))
    return TransparencyResult(controller, delay_s, freq, z_d, coh, z_e,
                              analytic_displayed_impedance(sc, controller, delay_s, s), False, lost)


def result_summary(r: TransparencyResult, band: tuple[float, float], fit_max_hz: float) -> dict:
    """JSON-ready numbers of one result over band [Hz] (coherent tones only)."""
    inband = (r.freq_hz >= band[0]) & (r.freq_hz <= band[1])
    good = r.good & inband
    out = {
        "controller": r.controller,
        "delay_s": r.delay_s,
        "diverged": r.diverged,
        "contact_lost_rows": r.contact_lost_rows,
        "band_hz": list(band),
        "coherent_tones": int(good.sum()),
        "tones_in_band": int(inband.sum()),
        "transparency_error": relative_error(r.z_d, r.z_e, good),
        "displayed": fit_displayed(r.freq_hz, r.z_d, good, fit_max_hz),
        "fit_max_hz": fit_max_hz,
    }
    if r.z_analytic is not None:
        out["analytic_error"] = relative_error(r.z_d, r.z_analytic, good)
    return out

