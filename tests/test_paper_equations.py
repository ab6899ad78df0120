"""Each of eq 25, 27, 28, 30, 31, 32 on hand-computed cases, and the exact split of eq 16."""

import math

import numpy as np
import pytest

from passivelink.core import layout as L
from passivelink.controllers import get_controller, pack_controller_params
from passivelink.blocks.device import device_step
from passivelink.blocks.observers import dissipated_power, power_observer_master, power_observer_slave
from passivelink.blocks.passivity import adaptive_damping, slave_admittance_pc
from passivelink.engine.prepare import pack_params
from passivelink.engine.simulate import simulate


def test_eq27_master_observer_hand_computed():
    # f^2/b - (f - b r)^2/(2b) - Tdot f^2/(2b) = 0.0009 - 0.01445 - 0.000045
    assert power_observer_master(0.3, 0.02, 0.1, 100.0) == pytest.approx(-0.013595, abs=1e-15)


def test_eq28_slave_observer_hand_computed():
    # b r^2 - (f + b r)^2/(2b) - (b/2) Tdot r^2 = 0.04 - 0.02645 - 0.002
    assert power_observer_slave(0.3, 0.02, 0.1, 100.0) == pytest.approx(0.01155, abs=1e-15)


def test_eq16_is_exactly_eq27_plus_eq28():
    rng = np.random.default_rng(0)
    for f_m, v_m, f_s, v_sd, t1, t2, b in rng.normal(size=(200, 7)):
        b = abs(b) + 0.1
        split = power_observer_master(f_m, v_m, t2, b) + power_observer_slave(f_s, v_sd, t1, b)
        assert dissipated_power(f_m, v_m, f_s, v_sd, t1, t2, b) == pytest.approx(split, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("p_m, expected", [(-0.02, 2.0), (0.01, 0.5), (0.0, 0.5), (-1.0, 20.0)])
def test_eq30_adaptive_damping_dissipates_and_is_bounded(p_m, expected):
    # sign corrected: B_act = -P/zeta for P < 0; constant branch 0.5; bound 20 N s/m
    assert adaptive_damping(p_m, 0.01, 0.5, 20.0) == pytest.approx(expected, abs=1e-15)


def test_eq31_32_pc_idle_when_observer_positive():
    # P(f0) = b r^2/2 - f r - f^2/(2b) with r = 0.02, f0 = 0.1, b = 100: 0.02 - 0.002 - 0.00005 > 0
    f, beta, p = slave_admittance_pc(0.1, 0.02, 10.0, 0.0, 100.0, 1e-9)
    assert (f, beta) == (0.1, 0.0) and p > 0


def test_eq31_32_pc_dissipates_exactly_the_deficit_hand_computed():
    # K = 10, b = 100, r_sd = 0.01, f0 = 2: P(f0) = 0.005 - 0.02 - 0.02 < 0.
    # (1 + K/2b) f^2 + (K r - f0) f - K c = 0, c = 0.005 -> f = (1.9 + sqrt(3.82))/2.1
    f, beta, p = slave_admittance_pc(2.0, 0.01, 10.0, 0.0, 100.0, 1e-9)
    f_hand = (1.9 + math.sqrt(3.82)) / 2.1
    assert f == pytest.approx(f_hand, rel=1e-14)
    assert beta == pytest.approx((f_hand - 2.0) / (10.0 * f_hand), rel=1e-12)
    assert beta < 0 and abs(f) < 2.0
    r_sm = 0.01 + beta * f  # eq 31
    assert 10.0 * (r_sm - 0.0) + (2.0 - 10.0 * 0.01) == pytest.approx(f, rel=1e-12)  # f = f0 + K beta f
    assert p == pytest.approx(beta * f * f, rel=1e-12)  # eq 32: beta = P/f^2, post-PC power 0


def _slave_once(name, r_sd, x_s, v_s, dt, rendering="ideal-servo"):
    """(force sent, force the ideal servo renders over the period, params) of one slave step."""
    from passivelink.scenario import config as cfg

    ctrl = get_controller(name)
    # max_delay_s sizes the channel's buffers (max_delay_s / dt_s packets, capped): one step's worth here
    sc = cfg.Scenario(simulation=cfg.Simulation(dt_s=dt, duration_s=100 * dt), channel=cfg.Channel(max_delay_s=10 * dt),
                      control=cfg.Control(rendering=rendering))
    p = pack_params(sc)
    dev = p[L.P_SLAVE:L.P_SLAVE + L.DEVICE.width]
    pc = pack_controller_params(ctrl, sc)
    st = np.zeros(ctrl.slave_state.width)
    rx = np.zeros(ctrl.forward.width)
    rx[ctrl.forward.offset("r")] = r_sd
    tx = np.zeros(ctrl.backward.width)
    f0, c, k = ctrl.slave_step(dt, pc, dev, st, rx, 0.0, x_s, v_s, 0.0, 0.0, 0.0, tx)
    x1, v1 = device_step(x_s, v_s, dev[L.D_MASS], dev[L.D_VISC] + c, k, f0, dt)
    return tx[ctrl.backward.offset("f")], f0 - c * v1 - k * x1, p


def test_eq25_slave_r_controller_sends_the_force_it_renders():
    # ideal servo: the half predicts the force rendered on the end-of-period state
    f_sent, f_applied, p = _slave_once("r-passivity", 0.01, 0.001, 0.002, 1e-3)
    assert f_sent == pytest.approx(f_applied, rel=1e-12)
    # sampled (the default): eq 25 at the sample instant, K_pr (r_sd - v_s - lambda x_s)
    # = 32 (0.01 - 0.002 - 0.002) = 0.192 N, held over the period
    f_sent, _, _ = _slave_once("r-passivity", 0.01, 0.001, 0.002, 1e-3, rendering="sampled")
    assert f_sent == pytest.approx(0.192, rel=1e-12)


def test_eq25_slave_r_controller_tends_to_the_sampled_law_as_dt_shrinks():
    # the ideal servo's force tends to eq 25 at the sample as dt -> 0
    f_sent, _, _ = _slave_once("r-passivity", 0.01, 0.001, 0.002, 1e-8)
    assert f_sent == pytest.approx(0.192, rel=1e-4)


def test_eq14_energy_balance_with_constant_delay(scenario_factory):
    """sum(f_m r_m - f_s r_sd) dt = sum(P_m^o + P_s^o) dt + energy stored in the channel (eq 15).

    With a constant delay of N steps, Tdot is estimated as exactly 0 and the stored energy is the
    sum over the packets in flight of f_s^2/(2b) dt and b r_m^2/2 dt (telescoping sums).
    Tolerance 1e-12 J (float64 sums over 2000 steps).
    """
    delay = 0.05
    sc = scenario_factory(delay_s=delay, duration_s=2.0)
    tr = simulate(sc, "r-passivity")
    dt = sc.simulation.dt_s
    b = sc.gains.observer_impedance_Ns_per_m
    n_hop = round(delay / dt)
    # Tdot is 0 up to rounding of the timestamps k*dt (|Tdot| < 1e-12)
    assert np.max(np.abs(tr["Tdot1"])) < 1e-12 and np.max(np.abs(tr["Tdot2"])) < 1e-12
    f_m, r_m, r_sd = tr["f_fb"], tr["r_m"], tr["r_sd"]
    f_s = np.zeros_like(f_m)
    f_s[:-n_hop] = f_m[n_hop:]  # the force the slave sent at step k is the one the master uses at k+N
    n = len(f_m) - n_hop
    power_in = np.sum(f_m[:n] * r_m[:n] - f_s[:n] * r_sd[:n]) * dt
    observed = np.sum(tr["P_m_obs"][:n] + tr["P_s_obs"][:n]) * dt
    stored = (np.sum(f_s[n - n_hop:n] ** 2) / (2 * b) + b * np.sum(r_m[n - n_hop:n] ** 2) / 2) * dt
    assert power_in == pytest.approx(observed + stored, abs=1e-12)


R_FAMILY = ("r-passivity", "power-pc", "proposed")


@pytest.mark.parametrize("controller", R_FAMILY)
def test_observers_sum_to_the_channel_two_port_energy_with_a_constant_delay(controller):
    """eq 27 + eq 28 = eq 16: with a constant delay (Tdot = 0) the observers' sum is the channel's
    two-port energy sum (P_ch_m - P_ch_s) dt minus the energy in transit, which is back to zero
    once the operator has come to rest (wall-contact ends at rest). Exact up to rounding."""
    from passivelink.scenario.loader import load_scenario

    tr = simulate(load_scenario("wall-contact"), controller)
    e_ch = np.sum((tr["P_ch_m"] - tr["P_ch_s"]) * tr.scenario.simulation.dt_s)
    assert abs(tr["E_m_obs"][-1] + tr["E_s_obs"][-1] - e_ch) <= 1e-9
    assert abs(e_ch) > 1e-4  # not trivially zero


@pytest.mark.parametrize("controller", R_FAMILY)
def test_observers_track_the_channel_energy_under_random_delay(controller):
    """Random delay (paper-simulation): the Tdot terms make the observers' sum differ from the
    channel's two-port energy; with the default, unbiased estimator by at most 5 mJ at the end
    (measured up to 4.1 mJ at the presets' 5 kHz); the biased 0.1.0 estimator credits more (> 5 mJ)."""
    from passivelink.scenario.loader import load_scenario

    for est, bound in (("delay-derivative", 0.005),):
        tr = simulate(load_scenario("paper-simulation", [f"gains.tdot_estimator={est}"]), controller)
        e_ch = np.sum((tr["P_ch_m"] - tr["P_ch_s"]) * tr.scenario.simulation.dt_s)
        assert abs(tr["E_m_obs"][-1] + tr["E_s_obs"][-1] - e_ch) <= bound
    if controller == "proposed":
        tr = simulate(load_scenario("paper-simulation", ["gains.tdot_estimator=rate-filter"]), controller)
        e_ch = np.sum((tr["P_ch_m"] - tr["P_ch_s"]) * tr.scenario.simulation.dt_s)
        assert tr["E_m_obs"][-1] + tr["E_s_obs"][-1] - e_ch > 0.005
