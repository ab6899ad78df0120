"""Wave variables (blocks/wave.py, controllers/wave.py): algebra, eq 15 energy in transit, passivity."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from passivelink.analysis.metrics import metrics
from passivelink.blocks.wave import wave_master, wave_slave
from passivelink.channel.schedule import arrival_steps
from passivelink.engine.prepare import prepare
from passivelink.engine.simulate import simulate
from passivelink.scenario import config as cfg
from passivelink.scenario.loader import load_scenario

real = st.floats(-1e3, 1e3, allow_subnormal=False)
impedance = st.floats(1e-2, 1e3, allow_subnormal=False)


@given(v=real, w=real, b=impedance)
def test_master_port_power_is_half_the_wave_power_difference(v, w, b):
    # F v = (u^2 - w^2)/2 with u = (b v + F)/sqrt(2b) the wave sent and w the wave received.
    f, u = wave_master(v, w, b)
    assert u == pytest.approx((b * v + f) / math.sqrt(2 * b), rel=1e-9, abs=1e-9)
    scale = max(u * u, w * w, 1e-300)
    assert abs(f * v - (u * u - w * w) / 2) <= 1e-9 * scale


@given(u=real, gain=st.floats(0.0, 1e3, allow_subnormal=False), offset=real, b=impedance)
def test_slave_port_is_consistent_with_its_pd_and_the_wave(u, gain, offset, b):
    v, f, w = wave_slave(u, gain, offset, b)
    s = math.sqrt(2 * b)
    # The force the PD renders at the commanded velocity is the wave's force ...
    # (Tolerances: 1e-9 of the largest term, floored at 1e-300 for inputs that are exactly 0.)
    tol_f = 1e-9 * (abs(offset) + s * abs(u)) + 1e-300
    tol_w = 1e-9 * (abs(u) + abs(offset) / s) + 1e-300
    assert f == pytest.approx(gain * v + offset, rel=1e-9, abs=tol_f)
    # ... the incoming wave is u = (b v + F)/sqrt(2b), the returned one w = (b v - F)/sqrt(2b) ...
    assert (b * v + f) / s == pytest.approx(u, rel=1e-9, abs=tol_w)
    assert w == pytest.approx((b * v - f) / s, rel=1e-9, abs=tol_w)
    # ... so the power out of the channel is (u^2 - w^2)/2.
    assert abs(f * v - (u * u - w * w) / 2) <= 1e-9 * max(u * u, w * w, offset * offset / b, 1e-300)


def stored_wave_energy(tr, hops, dt):
    """Energy in transit at row n: dt * sum over the packets in flight of (u^2 + w^2)/2.

    With a constant delay of `hops` periods, packet k arrives at step k + hops (channel/schedule.py)
    and row n logs quantities computed in step n after delivery. So after step n the packets sent
    at steps n-hops+1 .. n (hops of them, the one sent in step n included) have left and not been
    consumed, in each direction. E_m (sum of F_m v_m dt, master) and E_s (sum of F_s v_sd dt,
    slave) at row n include step n.
    """
    u, w = tr["wave_u"], tr["wave_v"]
    c = np.concatenate([[0.0], np.cumsum(dt * (u * u + w * w) / 2)])
    n = np.arange(len(u))
    return c[n + 1] - c[np.maximum(n + 1 - hops, 0)]


@pytest.mark.parametrize("delay_s", [0.0, 0.0123, 0.05, 0.2])
def test_wave_channel_stores_exactly_the_energy_in_transit(scenario_factory, delay_s):
    # Eq 15: energy in minus energy out = energy in transit. Stated tolerance 1e-12 J against
    # energies of ~1e-2 J (measured worst error 4e-17 J: the identity is algebraic, only sums
    # of doubles in different order differ).
    sc = scenario_factory(delay_s=delay_s, duration_s=3.0, walls=[cfg.Wall(position_m=0.006)])
    tr = simulate(sc, "wave")
    dt = sc.simulation.dt_s
    hops = int(arrival_steps(np.array([delay_s]), dt, prepare(sc, "wave").ring_n)[0])
    assert hops == max(1, math.ceil(round(delay_s / dt, 9)))
    stored = stored_wave_energy(tr, hops, dt)
    channel = tr["E_m"] - tr["E_s"]
    assert np.max(np.abs(channel - stored)) <= 1e-12
    assert np.max(np.abs(tr["E_m"])) > 1e-3  # the identity is not trivially 0 = 0
    assert np.max(stored) > 1e-6


def test_wave_channel_energy_is_never_negative_with_constant_delay(scenario_factory):
    sc = scenario_factory(delay_s=0.1, duration_s=3.0, walls=[cfg.Wall(position_m=0.004, stiffness_N_per_m=1e4)])
    tr = simulate(sc, "wave")
    assert np.min(tr["E_m"] - tr["E_s"]) >= -1e-12
    assert metrics(tr)["passivity_violations"] == 0


def test_wave_logs_its_waves_and_no_pc_quantities(scenario_factory):
    tr = simulate(scenario_factory(delay_s=0.05, duration_s=0.5), "wave")
    assert np.all(np.isfinite(tr["wave_u"])) and np.all(np.isfinite(tr["wave_v"]))
    for col in ("alpha", "beta", "B_act", "E_Bact"):
        assert np.all(np.isnan(tr[col])), col
    # P_m and P_s are the port powers F v whose sums are E_m and E_s.
    dt = tr.scenario.simulation.dt_s
    np.testing.assert_allclose(np.cumsum(tr["P_m"]) * dt, tr["E_m"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.cumsum(tr["P_s"]) * dt, tr["E_s"], rtol=0, atol=1e-12)


def test_wave_stays_bounded_at_a_stiff_wall_with_200ms_delay():
    tr = simulate(load_scenario("stiff-wall-200ms"), "wave")
    m = metrics(tr)
    assert not tr.diverged and m["diverged_at_s"] is None
    assert np.max(np.abs(tr["x_s"])) < 0.0085  # held at the 8 mm wall, < 0.5 mm penetration
    assert np.max(np.abs(tr["f_e"])) < 1.0  # vs > 600 N for direct
    assert m["passivity_violations"] == 0  # E_m - E_s >= -1e-9 J throughout
