"""1-DOF device, eq 22-24 (blocks/device.py): implicit step, actuator limit, impedance response."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from passivelink.blocks.device import actuated_step, device_step, impedance_response, r_passivity_margin
from passivelink.engine.simulate import simulate
from passivelink.scenario import config as cfg

DT = 1e-3
M = 0.01  # the paper's 10 g devices
B = 10.0  # 10 N s/m physical viscosity: b dt/m = 1, where explicit Euler stops contracting

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_subnormal=False)
pos = st.floats(1e-3, 1e3, allow_subnormal=False)
nonneg = st.floats(0.0, 1e5, allow_subnormal=False)


def energy(x, v, m, k):
    return 0.5 * m * v * v + 0.5 * k * x * x


@given(x=finite, v=finite, m=pos, c=nonneg, k=nonneg, f=finite, dt=st.floats(1e-5, 1e-1, allow_subnormal=False))
def test_device_step_solves_the_backward_euler_equation(x, v, m, c, k, f, dt):
    x1, v1 = device_step(x, v, m, c, k, f, dt)
    # m (v1 - v)/dt = f - c v1 - k x1 and x1 = x + dt v1, to rounding of the largest term.
    # (m v/dt enters the scale: m (v1 - v)/dt cancels when the step changes v little.)
    scale = max(m * abs(v) / dt, m * abs(v1) / dt, abs(f), abs(c * v1), abs(k * x1), k * abs(x), 1e-300)
    assert abs(m * (v1 - v) / dt - (f - c * v1 - k * x1)) <= 1e-9 * scale
    assert x1 == x + dt * v1


@given(x=finite, v=finite, m=pos, c=nonneg, k=nonneg, dt=st.floats(1e-5, 1e-1, allow_subnormal=False))
def test_device_step_with_zero_force_is_dissipative(x, v, m, c, k, dt):
    # Backward Euler on m v' = -c v - k x satisfies exactly
    # E1 - E0 = -(dt c v1^2 + m (v1-v)^2/2 + k (x1-x)^2/2) <= 0, E = m v^2/2 + k x^2/2.
    x1, v1 = device_step(x, v, m, c, k, 0.0, dt)
    e0, e1 = energy(x, v, m, k), energy(x1, v1, m, k)
    loss = dt * c * v1 * v1 + 0.5 * m * (v1 - v) ** 2 + 0.5 * k * (x1 - x) ** 2
    tol = 1e-9 * max(e0, 1e-300)  # relative rounding of the energies
    assert e1 <= e0 + tol
    assert abs((e0 - e1) - loss) <= tol + 1e-9 * loss


def test_heavily_damped_light_device_decays_without_overshoot():
    # 10 g with 10 + 31 N s/m (viscosity + slave PD damping) at 1 kHz: c dt/m = 4.1. An explicit
    # step would multiply v by 1 - 4.1 = -3.1 per period (blow-up); backward Euler by 1/(1 + 4.1).
    x, v = 0.0, 1.0
    for _ in range(20):
        x_new, v_new = device_step(x, v, M, B + 31.0, 0.0, 0.0, DT)
        assert 0.0 < v_new < v  # monotone decay, no sign flip
        assert v_new == pytest.approx(v / (1.0 + (B + 31.0) * DT / M), rel=1e-12)
        x, v = x_new, v_new


@pytest.mark.parametrize("c", [0.0, 10.0, 41.0, 1e4])
@pytest.mark.parametrize("k", [0.0, 250.0, 1e4, 1e7])
def test_device_step_is_unconditionally_stable(c, k):
    # Spectral radius of the linear map (x, v) -> (x1, v1) <= 1 for any c, k >= 0 at 1 kHz.
    cols = [device_step(*e, M, c, k, 0.0, DT) for e in ((1.0, 0.0), (0.0, 1.0))]
    a = np.array(cols).T
    assert max(abs(np.linalg.eigvals(a))) <= 1.0 + 1e-12


def test_device_step_converges_to_the_exact_mass_damper_response():
    # m v' = f - b v from rest: v(t) = f/b (1 - exp(-b t/m)). First-order scheme: error O(dt).
    f, t_end = 0.5, 0.01
    for dt, tol in ((1e-4, 3e-3), (1e-5, 3e-4)):
        x, v = 0.0, 0.0
        for _ in range(int(round(t_end / dt))):
            x, v = device_step(x, v, M, B, 0.0, f, dt)
        exact = f / B * (1.0 - math.exp(-B * t_end / M))
        assert v == pytest.approx(exact, rel=tol)


def contact_energies(k_wall, f0, x0, steps=200):
    """A 10 g, 10 N s/m device against a Kelvin-Voigt wall at 10 mm (k_wall, 2 N s/m) at 1 kHz,
    pushed by a constant actuator force f0, from rest at x0, stepped by the engine's contact step
    (plants.builtin.slave_contact_step: the wall integrated implicitly). Returns the mechanical
    energy after each step, E = m v^2/2 + k_wall d^2/2 - f0 d (d = penetration), and the last d."""
    from passivelink.engine.prepare import pack_params
    from passivelink.plants.builtin import slave_contact_step_1dof as slave_contact_step

    sc = cfg.Scenario(slave=cfg.Device(mass_kg=M, viscosity_Ns_per_m=B),
                      environment=cfg.Environment(walls=[cfg.Wall(position_m=0.01, stiffness_N_per_m=k_wall,
                                                                  damping_Ns_per_m=2.0)]))
    p = pack_params(sc)

    def e(x, v):
        d = max(0.0, x - 0.01)
        return 0.5 * M * v * v + 0.5 * k_wall * d * d - f0 * d

    x, v = x0, 0.0
    out = [e(x, v)]
    for _ in range(steps):
        x, v, _, _ = slave_contact_step(p, x, v, f0, 0.0, 0.0, DT)
        out.append(e(x, v))
    return np.array(out), x - 0.01


@pytest.mark.parametrize("k_wall", [2e3, 1e4, 1e5, 1e6])
def test_contact_with_a_stiff_wall_never_gains_energy_at_1khz(k_wall):
    # Up to 1 MN/m (k dt^2/m = 100: an explicit wall force would multiply the energy every period).
    # Tolerance: 1e-12 of the energy scale, rounding (measured: < 3e-16).
    # Released at rest 1 mm inside the wall, no command: the free decay that pushes it out.
    e, _ = contact_energies(k_wall, 0.0, 0.011)
    assert np.all(np.diff(e) <= 1e-12 * e[0])
    # Held in contact by 1 N, released at rest 1.5x the static penetration deep: the device stays
    # in contact, energy decreases every period, and it settles at d = f0 / k (rel. 1e-6 after 0.2 s).
    d_eq = 1.0 / k_wall
    e, d_end = contact_energies(k_wall, 1.0, 0.01 + 1.5 * d_eq)
    assert np.all(np.diff(e) <= 1e-12 * abs(e[0]))
    assert d_end == pytest.approx(d_eq, rel=1e-6)


def release_exit_energy_ratio(k_wall, dt):
    """Kinetic energy with which a 10 g, 10 N s/m device released at rest 1 mm inside a
    Kelvin-Voigt wall (2 N s/m) leaves it, over the spring energy stored at release."""
    # The engine's contact step (plants.builtin.slave_contact_step: wall integrated implicitly).
    from passivelink.plants.builtin import slave_contact_step_1dof as slave_contact_step
    from passivelink.engine.prepare import pack_params

    sc = cfg.Scenario(simulation=cfg.Simulation(dt_s=dt, duration_s=1.0),
                      slave=cfg.Device(mass_kg=M, viscosity_Ns_per_m=B),
                      environment=cfg.Environment(walls=[cfg.Wall(position_m=0.01, stiffness_N_per_m=k_wall,
                                                                  damping_Ns_per_m=2.0)]))
    p = pack_params(sc)
    x, v = 0.011, 0.0
    for _ in range(int(round(0.05 / dt))):
        x, v, _, _ = slave_contact_step(p, x, v, 0.0, 0.0, 0.0, dt)
        if x < 0.01:
            break
    return (0.5 * M * v * v) / (0.5 * k_wall * 0.001**2)


@pytest.mark.parametrize("k_wall", [2e3, 1e4])
def test_wall_release_at_1khz_matches_the_continuous_model(k_wall):
    # The continuous-time reference is the same step at dt = 1 us (converged to < 1e-3 J/J).
    # The implicit contact step may dissipate more than the continuous model (backward Euler) but
    # never returns more energy (tolerance 0.03 J/J); measured at 1 kHz vs 1 us: 4e-9 vs 6e-10 at
    # 2 kN/m, 0.003 vs 0.038 at 10 kN/m.
    at_1khz = release_exit_energy_ratio(k_wall, 1e-3)
    exact = release_exit_energy_ratio(k_wall, 1e-6)
    assert at_1khz <= exact + 0.03
    assert at_1khz < 1.0  # the wall gave back less than it stored: passive


@pytest.mark.parametrize("k_wall", [5e4, 1e5, 1e6])
def test_very_stiff_wall_contact_stays_passive_at_1khz(k_wall):
    # An explicit wall force would return x1.25 (50 kN/m) and x2.5 (100 kN/m) of the stored energy;
    # integrated implicitly the wall gives back less than it stored (continuous model: 0.36, 0.51).
    assert release_exit_energy_ratio(k_wall, 1e-3) < 1.0


@given(x=st.floats(-0.1, 0.1, allow_subnormal=False), v=st.floats(-1, 1, allow_subnormal=False), f0=st.floats(-100, 100, allow_subnormal=False), c_act=st.floats(0, 100, allow_subnormal=False),
       k_act=st.floats(0, 1e4, allow_subnormal=False), f_ext=st.floats(-10, 10, allow_subnormal=False), f_max=st.floats(0.01, 10, allow_subnormal=False))
def test_actuator_force_never_exceeds_its_limit(x, v, f0, c_act, k_act, f_ext, f_max):
    x1, v1, f_act = actuated_step(x, v, M, B, 0.0, 0.0, f_ext, f0, c_act, k_act, f_max, DT)
    assert abs(f_act) <= f_max
    # The state is the device response to the applied force.
    xr, vr = device_step(x, v, M, B, 0.0, f_ext + f_act, DT)
    commanded = f0 - c_act * v1 - k_act * x1
    if abs(f_act) < f_max:
        # Unsaturated: the actuator rendered its impedance command at the end-of-period state.
        assert f_act == pytest.approx(commanded, rel=1e-9, abs=1e-9)
        assert x1 == pytest.approx(xr, rel=1e-9, abs=1e-12)
        assert v1 == pytest.approx(vr, rel=1e-9, abs=1e-12)
    else:
        # Saturated: the state is exactly that of a constant +-f_max, and the command at that state
        # still asks for more than the limit in the same direction (consistent clipping).
        assert (x1, v1) == device_step(x, v, M, B, 0.0, f_ext + f_act, DT)
        assert commanded * math.copysign(1.0, f_act) >= f_max * (1 - 1e-9)


def test_force_limit_bounds_the_slave_force_in_a_run(scenario_factory):
    sc = scenario_factory(delay_s=0.0, duration_s=1.5, walls=[cfg.Wall(position_m=0.004)])
    limit = 0.2  # N, well below the ~1 N the wall contact asks for
    sc = sc.model_copy(update={"slave": cfg.Device(force_limit_N=limit)})
    tr = simulate(sc, "direct")
    f_s = tr["f_s"]
    assert np.max(np.abs(f_s)) <= limit
    assert np.sum(np.abs(f_s) == limit) > 100  # the limit is actually reached (>= 0.1 s)
    free = simulate(scenario_factory(delay_s=0.0, duration_s=1.5, walls=[cfg.Wall(position_m=0.004)]), "direct")
    assert np.max(np.abs(free["f_s"])) > 3 * limit


@given(x=st.floats(-0.1, 0.1, allow_subnormal=False), v=st.floats(-1, 1, allow_subnormal=False), c_act=st.floats(0, 100, allow_subnormal=False), k_act=st.floats(0, 1e4, allow_subnormal=False),
       f_ext=st.floats(-10, 10, allow_subnormal=False), f0=st.floats(-100, 100, allow_subnormal=False))
def test_impedance_response_predicts_the_rendered_force(x, v, c_act, k_act, f_ext, f0):
    rho, f_free = impedance_response(x, v, M, B, c_act, k_act, f_ext, DT)
    _, _, f_act = actuated_step(x, v, M, B, 0.0, 0.0, f_ext, f0, c_act, k_act, math.inf, DT)
    # F is affine in f0 with 0 < rho <= 1 (the servo's own gains only absorb part of f0).
    assert 0.0 < rho <= 1.0 + 1e-12
    assert f_act == pytest.approx(rho * f0 + f_free, rel=1e-9, abs=1e-9)


def test_r_passivity_margin_is_b_plus_B_minus_lambda_m():
    # Section II-C: b + B >= lambda m. 10 + 0 - 2 * 0.01 = 9.98 N s/m.
    assert r_passivity_margin(0.01, 10.0, 0.0, 2.0) == pytest.approx(9.98, abs=1e-12)
    assert r_passivity_margin(1.0, 0.5, 0.2, 1.0) < 0
