"""`tdpa`: energy-based two-port TDPA (observers at both ports, impedance PC at the master,
admittance PC at the slave). It transmits velocity and its slave PC changes it, so position drifts."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from passivelink.analysis.metrics import metrics
from passivelink.blocks.passivity import tdpa_master_pc, tdpa_slave_pc
from passivelink.engine.prepare import prepare
from passivelink.engine.simulate import simulate
from passivelink.scenario import config as cfg
from passivelink.scenario.loader import load_scenario

EPS_J = 1e-9  # energy tolerance of the passivity checks [J] (scenario metrics.energy_eps_J)

# Physically bounded finite inputs: |f| <= 1 kN, |v| <= 100 m/s, |E| <= 1 kJ, 10 us <= dt <= 0.1 s.
force = st.floats(-1e3, 1e3, allow_subnormal=False)
velocity = st.floats(-1e2, 1e2, allow_subnormal=False)
energy = st.floats(-1e3, 1e3, allow_subnormal=False)
period = st.floats(1e-5, 0.1, allow_subnormal=False)


@given(f_m=force, v_m=velocity, e_avail=energy, dt=period)
def test_master_pc_limits_the_outflow_to_the_available_energy(f_m, v_m, e_avail, dt):
    v_eps = 1e-9
    alpha = tdpa_master_pc(f_m * v_m, v_m * v_m, e_avail, dt, v_eps, math.inf)
    assert math.isfinite(alpha) and alpha >= 0.0  # a damping: never injects energy
    out = -f_m * v_m * dt  # energy leaving the channel at the master port this period
    out_after = -(f_m + alpha * v_m) * v_m * dt
    if abs(v_m) >= v_eps:
        # After the PC the outflow is at most what is available (exactly equal when it acts);
        # tolerance: rounding of the terms that cancel.
        assert out_after <= max(e_avail, out if out <= e_avail else e_avail) + 1e-9 * (abs(out) + abs(e_avail) + 1e-300)
    if out <= e_avail:
        assert alpha == 0.0  # passive already: the PC stays off


@given(f_m=force, v_m=velocity, e_avail=energy, dt=period, a_max=st.floats(0.0, 1e3, allow_subnormal=False))
def test_master_pc_respects_its_bound(f_m, v_m, e_avail, dt, a_max):
    alpha = tdpa_master_pc(f_m * v_m, v_m * v_m, e_avail, dt, 1e-9, a_max)
    assert 0.0 <= alpha <= a_max


@given(f_s=force, v_sd=velocity, e_avail=energy, dt=period)
def test_slave_pc_limits_the_outflow_and_only_slows_the_velocity(f_s, v_sd, e_avail, dt):
    f_eps = 1e-9
    v = tdpa_slave_pc(f_s, v_sd, e_avail, dt, f_eps)
    assert math.isfinite(v)
    # Never reverses or speeds up the desired velocity: v in [0, v_sd] (or [v_sd, 0]).
    assert v * v_sd >= 0.0 and abs(v) <= abs(v_sd)
    if abs(f_s) >= f_eps:
        out_after = f_s * v * dt
        assert out_after <= max(e_avail, 0.0) + 1e-9 * (abs(f_s * v_sd * dt) + abs(e_avail) + 1e-300)
    if f_s * v_sd * dt <= max(e_avail, 0.0):
        assert v == v_sd


# --- runs --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def stiff_wall_tdpa():
    return simulate(load_scenario("stiff-wall-200ms"), "tdpa")


def test_tdpa_stays_bounded_at_a_stiff_wall_with_200ms_delay(stiff_wall_tdpa):
    tr = stiff_wall_tdpa
    assert not tr.diverged
    assert np.max(np.abs(tr["x_s"])) < 0.0085  # held at the 8 mm wall, < 0.5 mm penetration
    assert np.max(np.abs(tr["f_e"])) < 5.0  # measured 1.8 N (sampled, 5 kHz); direct diverges


def master_pc_cap(sc):
    """The largest alpha the sampled master may add (controllers/base.master_damping_cap - B)."""
    from passivelink.controllers.base import master_damping_cap

    return master_damping_cap(sc) - sc.master.local_damping_Ns_per_m


def assert_master_energy_falls_only_while_the_pc_is_capped(tr):
    """TDPA's guarantee (E_m >= 0) needs whatever alpha the deficit asks for. A sampled actuator
    renders at most its ZOH damping limit, so alpha is capped (gains.alpha_zoh_fraction): the
    master energy may then go negative, but only in rows where alpha sits at the cap."""
    e, alpha = tr["E_m"], tr["alpha"]
    falls = np.flatnonzero((e[1:] < -EPS_J) & (e[1:] < e[:-1] - 1e-15)) + 1
    np.testing.assert_allclose(alpha[falls], master_pc_cap(tr.scenario), rtol=1e-12)


def test_tdpa_observed_energies_stay_nonnegative_after_the_pc(stiff_wall_tdpa):
    tr = stiff_wall_tdpa
    m = metrics(tr)
    # Measured: min E_s = 0 (rounding of the energy bookkeeping); min E_m = -1.0 mJ (sampled,
    # 5 kHz) from rows where the capped PC could not absorb the deficit.
    assert m["min_energy_slave_J"] >= -EPS_J
    assert_master_energy_falls_only_while_the_pc_is_capped(tr)
    assert np.nanmax(tr["alpha"]) > 0.0  # the master PC did act ...
    assert np.any(tr["r_sm"] != tr["r_sd"])  # ... and so did the slave PC


def test_tdpa_energies_stay_nonnegative_with_an_ideal_servo():
    """With the ideal-servo idealisation alpha is not capped and E_m, E_s >= 0 to rounding
    (measured: min E_m = -1.6e-12 J at 1 kHz)."""
    tr = simulate(load_scenario("stiff-wall-200ms", ["control.rendering=ideal-servo"]), "tdpa")
    m = metrics(tr)
    assert m["min_energy_master_J"] >= -EPS_J and m["min_energy_slave_J"] >= -EPS_J
    assert m["passivity_violations"] == 0


def test_tdpa_energies_stay_nonnegative_under_random_delay_and_loss(scenario_factory):
    link = cfg.Link(delay=cfg.UniformDelay(low_s=0.05, high_s=0.15), loss=cfg.BernoulliLoss(probability=0.1))
    sc = scenario_factory(duration_s=3.0, walls=[cfg.Wall(position_m=0.006, stiffness_N_per_m=1e4)],
                          fwd=link, bwd=link, seed=3)
    tr = simulate(sc, "tdpa")
    assert not tr.diverged
    assert np.min(tr["E_s"]) >= -EPS_J
    assert_master_energy_falls_only_while_the_pc_is_capped(tr)


def test_tdpa_energy_exchange_is_consistent_across_the_channel(scenario_factory):
    # What the slave may still take out (E_s) is what the master has put in (as of the packet
    # in use) minus what the slave took, and vice versa. With a constant 50 ms delay:
    # E_s[n] = E0 + E_in,master[n - 50] - E_out,slave[n]; after the master stops putting energy
    # in, neither side can take more than was put in: E_m, E_s >= 0.
    sc = scenario_factory(delay_s=0.05, duration_s=2.0, walls=[cfg.Wall(position_m=0.005)])
    tr = simulate(sc, "tdpa")
    p_m = tr["P_m"]  # post-PC power into the channel at the master
    p_s = tr["P_s"]  # post-PC power out of the channel at the slave
    dt = sc.simulation.dt_s
    e_in_m = np.cumsum(np.where(p_m > 0, p_m, 0.0)) * dt
    e_out_s = np.cumsum(np.where(p_s > 0, p_s, 0.0)) * dt
    hops = int(round(0.05 / dt))
    np.testing.assert_allclose(tr["E_s"][hops:], e_in_m[:-hops] - e_out_s[hops:], rtol=0, atol=1e-12)


def test_tdpa_sends_velocity_and_integrates_the_pc_output(scenario_factory):
    sc = scenario_factory(delay_s=0.03, duration_s=1.0)
    tr = simulate(sc, "tdpa")
    dt = sc.simulation.dt_s
    hops = int(round(0.03 / dt))
    np.testing.assert_array_equal(tr["r_sd"][hops:], tr["v_m"][:-hops])  # velocity, 30 ms late
    # The desired slave position is the integral of the PC output (not of the master's motion).
    np.testing.assert_allclose(tr["x_sd"], np.cumsum(tr["r_sm"]) * dt, rtol=0, atol=1e-12)


# --- drift ---------------------------------------------------------------------------------------
def drift_scenario(seed):
    """40 s of reach-hold-return moves in free space, 50-150 ms uniform delay and 5 % loss each way."""
    cycle = [cfg.Move(duration_s=1.5, to_m=0.01), cfg.Move(duration_s=1.0), cfg.Move(duration_s=1.5, to_m=0.0),
             cfg.Move(duration_s=3.0), cfg.Move(duration_s=1.5, to_m=-0.008), cfg.Move(duration_s=1.0),
             cfg.Move(duration_s=1.5, to_m=0.0), cfg.Move(duration_s=3.0)]
    link = cfg.Link(delay=cfg.UniformDelay(low_s=0.05, high_s=0.15), loss=cfg.BernoulliLoss(probability=0.05))
    return cfg.Scenario(
        name="tdpa-drift-test",
        simulation=cfg.Simulation(duration_s=40.5, seed=seed),
        operator=cfg.Operator(reference=cfg.Moves(segments=[cfg.Move(duration_s=0.5)] + cycle * 3)),
        channel=cfg.Channel(forward=link, backward=link),
    )


def rest_hold_end_errors(tr):
    """x_m - x_s [m] at the end of every hold at x_ref = 0 after the first move, and the times."""
    xr, t = tr["x_ref"], tr.t
    rest = (np.abs(np.gradient(xr)) < 1e-12) & (np.abs(xr) < 1e-12) & (t > 1.0)
    ends = np.flatnonzero(np.diff(rest.astype(np.int8)) == -1)
    ends = np.append(ends, len(t) - 1) if rest[-1] else ends
    return t[ends], (tr["x_m"] - tr["x_s"])[ends]


DRIFT_SEEDS = 40


@pytest.fixture(scope="module")
def drift_ensemble():
    # 40 seeds: one tdpa run is chaotic in its last bits (docs/tdpa-drift.md), so over 12 seeds the
    # exponent below moved 0.49 -> 0.37 with a rounding-level change of the arithmetic
    rows = []
    for seed in range(DRIFT_SEEDS):
        tr = simulate(drift_scenario(seed), "tdpa")
        assert not tr.diverged
        t, e = rest_hold_end_errors(tr)
        rows.append(e)
    return t, np.array(rows)


def test_tdpa_position_drift_grows_with_time_under_random_delay(drift_ensemble):
    # At rest (x_ref = 0, after 3 s holds) x_m - x_s is whatever the velocity channel and the
    # slave PC have lost so far; nothing restores it, so it random-walks: its RMS over the seeds
    # grows ~ sqrt(t). Measured over 40 seeds: 0.81 mm at 7.5 s -> 1.71 mm at 40.5 s (x2.1;
    # sqrt(40.5/7.5) = 2.3), fitted exponent 0.44; before the reciprocal arithmetic (the last bits)
    # x2.9 and 0.63: even 40 runs of a chaotic walk leave the exponent loose, hence the bounds.
    t, e = drift_ensemble
    rms = np.sqrt(np.mean(e**2, axis=0))
    assert len(t) == 6 and t[0] == pytest.approx(7.5, abs=0.01)
    assert rms[-1] > 1.6 * rms[0]
    assert rms[-1] > 1e-3  # millimetres, not numerical noise
    # Fit rms ~ t^p: a random walk has p = 1/2; bounded error would give p ~ 0.
    p = np.polyfit(np.log(t), np.log(rms), 1)[0]
    assert p > 0.3


def test_tdpa_drift_is_not_corrected_while_at_rest():
    # Over a 3 s hold at rest the offset stays: no position information reaches the slave.
    tr = simulate(drift_scenario(1), "tdpa")
    t, e = tr.t, tr["x_m"] - tr["x_s"]
    start, end = np.searchsorted(t, [33.0, 35.4])  # inside the rest hold 32.5..35.5 s
    assert abs(e[start]) > 5e-5  # an offset of more than 50 micrometres (measured 0.098 mm) ...
    # ... that is not corrected: it does not decay over 2.4 s (measured 0.098 -> 0.151 mm, the
    # slave still settling under sampled control; a position-correcting channel would pull it to 0).
    assert np.sign(e[end]) == np.sign(e[start]) and abs(e[end]) >= 0.9 * abs(e[start])
