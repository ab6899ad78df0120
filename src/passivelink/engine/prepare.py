"""Turn a Scenario into the flat arrays the loop consumes (parameters, inputs, channel schedule)."""

from __future__ import annotations

import csv
import warnings
from dataclasses import dataclass

import numpy as np

from ..arch import layout as L
from ..arch.registry import get_architecture
from ..blocks.device import r_passivity_margin
from ..blocks.sensors import encoder_resolution, lowpass_alpha
from ..channel.models import STREAMS, ChannelInputError, link_delays
from ..channel.schedule import held_sequence, ring_size
from ..scenario import config as cfg


class RPassivityWarning(UserWarning):
    """A device violates b + B >= lambda m, the r-passivity condition of its local loop."""


@dataclass(frozen=True)
class RunInputs:
    arch: int
    params: np.ndarray
    x_ref: np.ndarray
    v_ref: np.ndarray
    f_script: np.ndarray
    held_fwd: np.ndarray
    held_bwd: np.ndarray
    delay_fwd: np.ndarray
    delay_bwd: np.ndarray
    ring_n: int

    @property
    def n_steps(self) -> int:
        return self.x_ref.shape[0]


def pack_params(sc: cfg.Scenario) -> np.ndarray:
    """Scenario -> parameter vector (arch/layout.py P_*)."""
    p = np.zeros(L.N_PARAMS)
    dt = sc.simulation.dt_s
    p[L.P_DT] = dt
    for dev, o in ((sc.master, L.P_M_MASS), (sc.slave, L.P_S_MASS)):
        p[o + 0] = dev.mass_kg
        p[o + 1] = dev.viscosity_Ns_per_m
        p[o + 2] = dev.local_damping_Ns_per_m
        p[o + 3] = dev.local_stiffness_N_per_m
        p[o + 4] = dev.force_limit_N
        enc = dev.encoder
        p[o + 5] = encoder_resolution(enc.counts_per_rev, enc.pulley_radius_m) if enc.enabled else 0.0
        p[o + 6] = lowpass_alpha(enc.velocity_cutoff_hz, dt)
    op = sc.operator
    p[L.P_OP_HAND] = 1.0 if op.kind == "hand" else 0.0
    p[L.P_OP_K] = op.stiffness_N_per_m
    p[L.P_OP_B] = op.damping_Ns_per_m
    g = sc.gains
    p[L.P_K_COUPLE] = g.coupling_stiffness_N_per_m
    p[L.P_B_COUPLE] = g.coupling_damping_Ns_per_m
    p[L.P_K_PR] = g.k_pr_Ns_per_m
    p[L.P_LAMBDA] = g.lambda_per_s
    p[L.P_WAVE_B] = g.wave_impedance_Ns_per_m
    p[L.P_ZETA] = g.zeta_m2_per_s2
    p[L.P_BACT_CONST] = g.b_act_const_Ns_per_m
    p[L.P_BACT_MAX] = g.b_act_max_Ns_per_m
    p[L.P_ALPHA_MAX] = g.alpha_max_Ns_per_m
    p[L.P_TDOT_TAU] = g.tdot_filter_s
    p[L.P_TDOT_MAX] = g.tdot_bound
    p[L.P_F_EPS] = g.force_eps_N
    p[L.P_R_EPS] = g.velocity_eps_m_per_s
    p[L.P_E0] = g.tdpa_initial_energy_J
    p[L.P_OBS_B] = g.observer_impedance_Ns_per_m
    p[L.P_X_BOUND] = sc.simulation.position_bound_m
    p[L.P_V_BOUND] = sc.simulation.velocity_bound_m_per_s
    walls = sc.environment.walls
    p[L.P_N_WALLS] = len(walls)
    for i, w in enumerate(walls):
        o = L.P_WALL0 + L.WALL_STRIDE * i
        p[o + L.W_POS] = w.position_m
        p[o + L.W_SIDE] = w.side
        p[o + L.W_K] = w.stiffness_N_per_m
        p[o + L.W_B] = w.damping_Ns_per_m
        p[o + L.W_MODEL] = 1.0 if w.model == "hunt-crossley" else 0.0
        p[o + L.W_EXP] = w.exponent
    return p


def _min_jerk(s):
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def reference_trajectory(ref: cfg.Reference, t: np.ndarray) -> np.ndarray:
    """Operator reference position [m] at times t."""
    if isinstance(ref, cfg.Sinusoid):
        return ref.offset_m + ref.amplitude_m * np.sin(2 * np.pi * ref.frequency_hz * t + ref.phase_rad)
    if isinstance(ref, cfg.Moves):
        x = np.zeros_like(t)
        start_t, start_x = 0.0, 0.0
        for seg in ref.segments:
            end_t = start_t + seg.duration_s
            target = start_x if seg.to_m is None else seg.to_m
            m = (t >= start_t) & (t < end_t)
            x[m] = start_x + (target - start_x) * _min_jerk((t[m] - start_t) / seg.duration_s)
            start_t, start_x = end_t, target
        x[t >= start_t] = start_x
        return x
    if isinstance(ref, cfg.CsvReference):
        tt, xx = read_reference_csv(ref.path)
        return np.interp(t, tt, xx)
    raise TypeError(ref)


def read_reference_csv(path):
    try:
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as exc:
        raise ChannelInputError(f"operator.reference.path {str(path)!r}: cannot read ({exc.strerror})") from None
    if not rows or "t" not in rows[0] or "x" not in rows[0]:
        raise ChannelInputError(f"operator.reference.path {str(path)!r}: needs a header with columns 't' and 'x'")
    try:
        t = np.array([float(r["t"]) for r in rows])
        x = np.array([float(r["x"]) for r in rows])
    except (TypeError, ValueError):
        raise ChannelInputError(f"operator.reference.path {str(path)!r}: non-numeric value") from None
    if np.any(np.diff(t) <= 0) or not np.all(np.isfinite(x)):
        raise ChannelInputError(f"operator.reference.path {str(path)!r}: t must increase and x be finite")
    return t, x


def check_r_passivity(sc: cfg.Scenario, arch_name: str) -> list[str]:
    """Warnings for devices that violate b + B >= lambda m under an r-passivity controller."""
    if arch_name not in ("r-passivity", "power-pc", "proposed"):
        return []
    lam = sc.gains.lambda_per_s
    out = []
    for side, dev in (("master", sc.master), ("slave", sc.slave)):
        margin = r_passivity_margin(dev.mass_kg, dev.viscosity_Ns_per_m, dev.local_damping_Ns_per_m, lam)
        if margin < 0:
            out.append(
                f"{side}: b + B = {dev.viscosity_Ns_per_m + dev.local_damping_Ns_per_m:g} N s/m < "
                f"lambda m = {lam * dev.mass_kg:g} N s/m; the device is not r-passive"
            )
    return out


def direction_delays(sc: cfg.Scenario, direction: str, seed: int, n: int) -> np.ndarray:
    """Per-packet delays [s] of one direction of scenario `sc` run with `seed` (NaN = lost).

    A packet delayed beyond channel.max_delay_s is dropped by the channel, so it is recorded as
    lost. The one place that turns a link model into a run's packets (prepare, batch, sweeps).
    """
    link = getattr(sc.channel, direction)
    try:
        d = link_delays(link, seed, STREAMS[direction], n, sc.simulation.dt_s)
    except ChannelInputError as exc:
        raise ChannelInputError(f"channel.{direction}.delay.path: {exc}") from None
    d[d > sc.channel.max_delay_s] = np.nan
    return d


def prepare(sc: cfg.Scenario, controller: str | None = None) -> RunInputs:
    """All arrays of one run. Raises UnknownController / ChannelInputError on bad input."""
    name = controller or sc.controller
    arch = get_architecture(name)
    for msg in check_r_passivity(sc, name):
        warnings.warn(msg, RPassivityWarning, stacklevel=2)
    dt = sc.simulation.dt_s
    n = sc.n_steps
    t = np.arange(n) * dt
    op = sc.operator
    if op.kind == "hand":
        x_ref = reference_trajectory(op.reference, t)
        v_ref = np.gradient(x_ref, dt) if n > 1 else np.zeros(n)
    else:
        x_ref = np.zeros(n)
        v_ref = np.zeros(n)
    f_script = np.zeros(n)
    for fs in op.forces:
        f_script[(t >= fs.start_s) & (t < fs.stop_s)] += fs.force_N
    ring_n = ring_size(sc.channel.max_delay_s, dt)
    seed = sc.simulation.seed
    d_f = direction_delays(sc, "forward", seed, n)
    d_b = direction_delays(sc, "backward", seed, n)
    return RunInputs(
        arch=arch.code, params=pack_params(sc), x_ref=x_ref, v_ref=v_ref, f_script=f_script,
        held_fwd=held_sequence(d_f, dt, ring_n), held_bwd=held_sequence(d_b, dt, ring_n),
        delay_fwd=d_f, delay_bwd=d_b, ring_n=ring_n,
    )
