"""The local virtual wall under sampled control against its exact discrete-time closed loop.

Oracle (blocks/device.sampled_wall_loop, derived from the integrator's equations, not from the engine's
period code): the built-in
master plant advances a mass m with viscosity b by n backward-Euler sub-steps h = T/n under a force
held over the period. One sub-step maps (x, v, F) to
    v' = (m v + h F) / (m + h b),   x' = x + h v',
a linear map S; a period is S^n. With the sampled wall F_k = -K x_k - B v_k (ideal sensing,
bilateral wall at 0), the closed loop is x_{k+1} = A x_k with A = M[:2, :2] + M[:2, 2] [-K, -B],
M = S^n. The loop is stable iff the spectral radius of A is < 1. For a velocity gain on the exact
ZOH plant (n -> inf) that is B < b (1 + a) / (1 - a), a = exp(-b T / m): about 21.6 N s/m for the
10 g, 10 N s/m device at 1 kHz.
"""

import math

import numpy as np
import pytest

from passivelink.blocks.device import (sampled_wall_gain_limit, sampled_wall_loop, sampled_wall_spectral_radius,
                                     zoh_damping_limit)
from passivelink.engine.simulate import simulate
from passivelink.scenario import config as cfg

PULSE_S = 0.005  # a 5 ms push, then the response is free


closed_loop = sampled_wall_loop
spectral_radius = sampled_wall_spectral_radius


def boundary(m, b, T, n, *, K=None, B=None):
    """The gain (K with B fixed, or B with K fixed) at which the spectral radius reaches 1."""
    return sampled_wall_gain_limit(m, b, T, n, stiffness=K, damping=B)


def wall_scenario(m, b, T, n, K, B, rendering="sampled", duration_s=None):
    steps = 3000
    return cfg.Scenario(
        controller="virtual-wall",
        simulation=cfg.Simulation(dt_s=T, duration_s=duration_s or steps * T, physics_substeps=n,
                                  position_bound_m=1e3, velocity_bound_m_per_s=1e6),
        master=cfg.Device(mass_kg=m, viscosity_Ns_per_m=b),
        operator=cfg.Operator(kind="force", forces=[cfg.ForceStep(start_s=0.0, stop_s=PULSE_S, force_N=1.0)]),
        gains=cfg.Gains(virtual_wall_stiffness_N_per_m=K, virtual_wall_damping_Ns_per_m=B,
                        virtual_wall_unilateral=False),
        control=cfg.Control(rendering=rendering),
    )


CASES = [  # (m [kg], b [N s/m], T [s], physics sub-steps)
    (0.01, 10.0, 1e-3, 1),
    (0.01, 10.0, 1e-3, 10),
    (0.1, 1.0, 1e-3, 4),
    (0.05, 2.0, 5e-4, 2),
    (0.01, 0.5, 2e-3, 1),
]


@pytest.mark.parametrize("m,b,T,n", CASES)
def test_free_response_is_the_exact_discrete_map(m, b, T, n):
    K = 0.7 * boundary(m, b, T, n, B=0.0)
    B = 0.2 * b
    tr = simulate(wall_scenario(m, b, T, n, K, B), "virtual-wall")
    A = closed_loop(m, b, T, n, K, B)
    first = int(round(PULSE_S / T)) + 1  # rows whose period has no scripted force
    X = np.column_stack([tr["x_m"], tr["v_m"]])[first:]
    pred = X[:-1] @ A.T
    scale = np.max(np.abs(X), axis=0)
    # Tolerance: the engine sums the same terms in another order; 1e-12 of the signal's peak.
    assert np.max(np.abs(pred - X[1:]) / scale) < 1e-12
    assert np.max(np.abs(X[:, 0])) > 1e-6  # the response is not trivially zero


@pytest.mark.parametrize("m,b,T,n", CASES)
def test_sampled_wall_is_stable_exactly_where_the_eigenvalues_say(m, b, T, n):
    K_star = boundary(m, b, T, n, B=0.0)
    for factor, stable in ((0.9, True), (1.1, False)):
        K = factor * K_star
        rho = spectral_radius(m, b, T, n, K, 0.0)
        assert (rho < 1.0) == stable
        tr = simulate(wall_scenario(m, b, T, n, K, 0.0), "virtual-wall")
        x = np.abs(tr["x_m"])
        if tr.diverged:
            assert not stable
            continue
        # The envelope over the run grows or decays as rho^steps (within a factor 3 for where in
        # its oscillation each window's maximum falls).
        k0 = int(round(PULSE_S / T)) + 1
        w = 200
        early, late = np.max(x[k0:k0 + w]), np.max(x[-w:])
        steps = (len(x) - w) - k0
        expected = rho ** steps
        if expected < 1e-200:  # decayed to the underflow of float64
            assert late < 1e-100 * early
        else:
            assert expected / 3 < late / early < 3 * expected, (late / early, expected)


@pytest.mark.parametrize("m,b,T,n", CASES[:3])
def test_ideal_servo_rendering_shows_no_boundary(m, b, T, n):
    """The same walls, rendered on the end-of-period state, are stable far past the sampled
    boundary: the idealisation hides exactly the instability passivity control exists to fight."""
    K_star = boundary(m, b, T, n, B=0.0)
    for factor in (1.1, 10.0):
        tr = simulate(wall_scenario(m, b, T, n, factor * K_star, 0.0, rendering="ideal-servo"), "virtual-wall")
        x = np.abs(tr["x_m"])
        assert not tr.diverged and np.max(x[-200:]) < np.max(x[:200])


def test_zoh_velocity_gain_bound_of_the_table_I_device():
    m, b, T = 0.01, 10.0, 1e-3
    a = math.exp(-b * T / m)
    exact_zoh = b * (1 + a) / (1 - a)
    assert exact_zoh == pytest.approx(21.64, abs=0.01)
    assert zoh_damping_limit(m, b, T) == exact_zoh
    assert zoh_damping_limit(m, 0.0, T) == 2 * m / T
    # The engine's plant with fine physics sub-steps converges to the exact ZOH plant.
    # Backward Euler over-damps by O(h): the error falls as 1/n (measured: +0.21 % at n = 200).
    errors = [abs(boundary(m, b, T, n, K=0.0) / exact_zoh - 1.0) for n in (20, 200, 2000)]
    assert errors[0] > errors[1] > errors[2] and errors[1] < 3e-3 and errors[2] < 3e-4
    # With one backward-Euler step per period the rendered bound is b + 2m/T = 30 N s/m, not 21.6:
    # the integrator, not the device, would decide -- why physics_substeps exists.
    assert boundary(m, b, T, 1, K=0.0) == pytest.approx(b + 2 * m / T, rel=1e-9)


def test_table_I_needs_more_than_1_kHz_under_sampled_control():
    """docs/results.md, "Sampled control": K_pr = 32 N s/m exceeds the 1 kHz ZOH limit of the
    Table I device (21.6 N s/m), so r-passivity diverges on paper-simulation at 1 kHz and is bounded
    at 5 kHz; the measured K_pr boundary at 1 kHz lies within 10 % of the limit."""
    from passivelink.paper.control_rate import kpr_boundary, sampled_overrides
    from passivelink.scenario.loader import load_scenario

    assert simulate(load_scenario("paper-simulation", sampled_overrides(1000.0)), "r-passivity").diverged
    assert not simulate(load_scenario("paper-simulation", sampled_overrides(5000.0)), "r-passivity").diverged
    assert kpr_boundary(0.01, 1000.0) == pytest.approx(zoh_damping_limit(0.01, 10.0, 1e-3), rel=0.1)


def test_wave_is_bounded_exactly_below_the_zoh_limit_of_its_master():
    """The wave master renders b v_m from the sampled velocity: under sampled control `wave` is
    bounded for a wave impedance b below the master's ZOH damping limit (b T/m ~ 2), within 10 %."""
    from passivelink.paper.control_rate import gain_boundary

    for m, rate in ((0.01, 1000.0), (0.05, 5000.0)):
        b = gain_boundary(m, rate, "wave", "wave_impedance_Ns_per_m")
        assert b == pytest.approx(zoh_damping_limit(m, 10.0, 1.0 / rate), rel=0.1)


# --- passivity of the port (Colgate & Schenkel: passive iff b > K T / 2 + |B|) ------------------
from hypothesis import given, settings, strategies as st  # noqa: E402

PASSIVITY_CASES = [  # (m [kg], b [N s/m], T [s]); 20 physics sub-steps: close to the exact ZOH plant
    (0.1, 1.0, 1e-3),
    (0.05, 2.0, 5e-4),
    (0.2, 0.5, 2e-3),
]
SUB = 20


def excited_wall(m, b, T, K, B, forces, duration_s, rendering="sampled"):
    sc = wall_scenario(m, b, T, SUB, K, B, rendering=rendering, duration_s=duration_s)
    return sc.model_copy(update={"operator": cfg.Operator(kind="force", forces=forces)})


def sine_forces(amplitude_N, frequency_hz, T, duration_s):
    """A sinusoidal force source, sampled and held over each control period."""
    t = np.arange(int(round(duration_s / T))) * T
    return [cfg.ForceStep(start_s=float(a), stop_s=float(a + T), force_N=float(amplitude_N * math.sin(2 * math.pi * frequency_hz * a)))
            for a in t]


def port_energy_min(tr):
    from passivelink.analysis.metrics import metrics

    return metrics(tr)["operator_energy_min_J"]


@settings(max_examples=30, deadline=None)
@given(case=st.sampled_from(PASSIVITY_CASES), k_frac=st.floats(0.0, 0.8), b_frac=st.floats(-0.8, 0.8),
       pulses=st.lists(st.tuples(st.floats(0.0, 1.5), st.floats(0.001, 0.3), st.floats(-2.0, 2.0)),
                       min_size=1, max_size=8))
def test_sampled_wall_inside_colgate_schenkel_is_passive(case, k_frac, b_frac, pulses):
    """Inside b > K T/2 + |B| (K and |B| at most 80 % of what the bound leaves), the energy the
    operator's force has put into the port, sum f_h (x_{n+1} - x_n), never falls below 0 under
    random force pulses: the port returns no energy it was not given (tolerance 1e-12 J)."""
    m, b, T = case
    B = b_frac * b
    K = k_frac * 2.0 * (b - abs(B)) / T
    forces = [cfg.ForceStep(start_s=s, stop_s=s + d, force_N=f) for s, d, f in pulses]
    tr = simulate(excited_wall(m, b, T, K, B, forces, 2.0), "virtual-wall")
    assert not tr.diverged
    assert port_energy_min(tr) >= -1e-12


@pytest.mark.parametrize("m,b,T", PASSIVITY_CASES)
def test_sampled_wall_outside_colgate_schenkel_returns_energy(m, b, T):
    """20 % past the bound (B = 0, K = 1.2 * 2b/T) a search over sinusoidal force sources near the
    wall's resonance finds one under which the port returns energy to the operator (the port energy
    falls below -0.1 mJ); the same search on the same wall rendered as an ideal servo finds none."""
    K = 1.2 * 2.0 * b / T
    f_res = math.sqrt(K / m) / (2 * math.pi)
    duration = 3.0
    found = {}
    for rendering in ("sampled", "ideal-servo"):
        lowest = math.inf
        for f in f_res * np.array([0.8, 0.9, 1.0, 1.1, 1.2]):
            tr = simulate(excited_wall(m, b, T, K, 0.0, sine_forces(0.1, f, T, duration), duration, rendering),
                          "virtual-wall")
            lowest = min(lowest, port_energy_min(tr))
        found[rendering] = lowest
    assert found["sampled"] < -1e-4
    assert found["ideal-servo"] >= -1e-12
