"""Remote environment (blocks/environment.py): free space, unilateral Kelvin-Voigt / Hunt-Crossley walls.

Sign: f_e is the force the slave applies to the environment along +x; the wall pushes back with
-f_e. A wall occupying x > position (side +1) can only have f_e >= 0, one on side -1 only f_e <= 0.
"""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from passivelink.blocks.environment import environment_force as _environment_force, wall_force
from passivelink.engine.prepare import pack_params
from passivelink.engine.simulate import simulate
from passivelink.scenario import config as cfg

KV, HC = 0.0, 1.0


def environment_force(p, x, v):
    """The 1-DOF total wall force [N] of environment_force (which takes arrays of axes)."""
    f = np.zeros(1)
    _environment_force(p, np.array([x]), np.array([v]), 1, f)
    return f[0]

xs = st.floats(-0.1, 0.1, allow_subnormal=False)
vs = st.floats(-10.0, 10.0, allow_subnormal=False)
walls = st.builds(
    cfg.Wall,
    position_m=st.floats(-0.05, 0.05, allow_subnormal=False),
    side=st.sampled_from([1, -1]),
    stiffness_N_per_m=st.floats(0.0, 1e6, allow_subnormal=False),
    damping_Ns_per_m=st.floats(0.0, 1e3, allow_subnormal=False),
    model=st.sampled_from(["kelvin-voigt", "hunt-crossley"]),
    exponent=st.floats(1.0, 3.0, allow_subnormal=False),
)


def force_of(w: cfg.Wall, x, v):
    return wall_force(x, v, w.position_m, float(w.side), w.stiffness_N_per_m, w.damping_Ns_per_m,
                      HC if w.model == "hunt-crossley" else KV, w.exponent)


@given(w=walls, x=xs, v=vs)
def test_walls_only_push(w, x, v):
    f = force_of(w, x, v)
    # The slave presses on the wall in the wall's direction or not at all: the wall never pulls.
    assert f * w.side >= 0.0
    penetration = w.side * (x - w.position_m)
    if penetration <= 0.0:
        assert f == 0.0  # out of contact: no force at all


@given(ws=st.lists(walls, max_size=4), x=xs, v=vs)
def test_environment_force_is_the_sum_of_its_walls(ws, x, v):
    sc = cfg.Scenario(environment=cfg.Environment(walls=ws))
    p = pack_params(sc)
    expected = sum(force_of(w, x, v) for w in ws)
    assert environment_force(p, x, v) == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_free_space_has_no_force():
    p = pack_params(cfg.Scenario())
    assert environment_force(p, 0.5, 3.0) == 0.0


def test_kelvin_voigt_is_spring_plus_damper_in_penetration():
    # Wall at 10 mm on side +1, 2 kN/m and 2 N s/m; 1 mm in, pressing at 0.1 m/s: 2 + 0.2 N.
    assert wall_force(0.011, 0.1, 0.01, 1.0, 2000.0, 2.0, KV, 1.5) == pytest.approx(2.2, rel=1e-12)
    # Leaving at 0.1 m/s: 2 - 0.2 N (still pushing).
    assert wall_force(0.011, -0.1, 0.01, 1.0, 2000.0, 2.0, KV, 1.5) == pytest.approx(1.8, rel=1e-12)
    # Leaving fast enough, the damper would pull: clipped to zero.
    assert wall_force(0.011, -2.0, 0.01, 1.0, 2000.0, 2.0, KV, 1.5) == 0.0


def test_kelvin_voigt_side_minus_one_mirrors_side_plus_one():
    f_plus = wall_force(0.011, 0.1, 0.01, 1.0, 2000.0, 2.0, KV, 1.5)
    f_minus = wall_force(-0.011, -0.1, -0.01, -1.0, 2000.0, 2.0, KV, 1.5)
    assert f_minus == -f_plus


def test_hunt_crossley_force_is_k_d_pow_n_times_one_plus_damping_ratio_rate():
    # f = k d^n + c d^n d' : 1 mm in, n = 1.5, k = 1e6 N/m^1.5, c = 1e3, d' = 0.1 m/s.
    d = 0.001
    f = wall_force(0.01 + d, 0.1, 0.01, 1.0, 1e6, 1e3, HC, 1.5)
    assert f == pytest.approx(1e6 * d**1.5 + 1e3 * d**1.5 * 0.1, rel=1e-12)


@given(v=vs)
def test_hunt_crossley_force_is_continuous_at_first_contact(v):
    # The damping term vanishes with the penetration: no force jump at contact, unlike
    # Kelvin-Voigt, whose c v term jumps on at d = 0+.
    x = 0.01 + 1e-9
    d = x - 0.01  # the penetration as the wall computes it
    f_hc = wall_force(x, v, 0.01, 1.0, 1e4, 50.0, HC, 1.5)
    assert abs(f_hc) <= 1e4 * d**1.5 + 50.0 * d**1.5 * abs(v) + 1e-15
    if v > 0:
        f_kv = wall_force(x, v, 0.01, 1.0, 1e4, 50.0, KV, 1.5)
        assert f_kv == pytest.approx(1e4 * d + 50.0 * v, rel=1e-9)


def test_slave_pressed_into_a_wall_reads_the_wall_force(scenario_factory):
    # Direct coupling, no delay, hand pushing the master 4 mm past a 2 kN/m wall at 6 mm.
    # One physics step per period: the wall's implicit step is then the period (with sub-steps the
    # logged f_e is the mean over them, and contact can begin inside a period).
    sc = scenario_factory(delay_s=0.0, duration_s=2.0, walls=[cfg.Wall(position_m=0.006)])
    sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(update={"physics_substeps": 1})})
    tr = simulate(sc, "direct")
    f_e, x_s = tr["f_e"], tr["x_s"]
    contact = x_s > 0.006  # in contact at the start of the period
    assert contact.any() and (~contact).any()
    assert np.all(f_e[~contact] == 0.0)
    assert np.all(f_e >= 0.0)  # wall on side +1: only pushes
    # In contact the wall is integrated implicitly (plants.builtin.slave_contact_step): f_e of row n is
    # the wall law at the end-of-period state, row n+1 (unless the slave left, f_e = 0 then).
    w = sc.environment.walls[0]
    rows = np.flatnonzero(contact[:-1] & (f_e[:-1] > 0))
    expected = np.array([force_of(w, x_s[i + 1], tr["v_s"][i + 1]) for i in rows])
    np.testing.assert_allclose(f_e[rows], expected, rtol=1e-12, atol=1e-15)
    # The slave actually stops near the wall: penetration under 1 mm for forces around 1 N.
    assert np.max(x_s) < 0.007
