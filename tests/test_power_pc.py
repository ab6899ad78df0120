"""power-pc (controllers/power_pc.py): the master impedance PC on v_m (default) or on r_m
(gains.power_pc_port = "r"), and its sampled-rendering damping cap, against analytic oracles.

The tests parametrised over every registered controller (engines bit-identical, batch = simulate,
live lockstep, declarations, NaN columns) cover it as well; these check its own maths.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from passivelink.controllers import get_controller, pack_controller_params
from passivelink.blocks.device import zoh_damping_limit
from passivelink.controllers import power_pc as V
from passivelink.core.layout import D_LOC_B, D_LOC_K, DEVICE
from passivelink.engine.simulate import simulate
from passivelink.scenario import config as cfg
from strategies import R_FAMILY, r_family_scenario
from passivelink.scenario.loader import load_scenario

LAM = 2.0  # lambda [1/s]
B_OBS = 100.0  # observer impedance b [N s/m]
LOCAL_B, LOCAL_K = 0.5, 5.0  # eq 24 local gains of the master [N s/m], [N/m]


def master_once(f_m, x, v, alpha_max=math.inf, tdot=0.0, port="velocity", rendering="ideal-servo"):
    """One call of the master half from a fresh state: (command, state view, payload sent). The
    default ideal-servo rendering leaves alpha uncapped (the ZOH cap is tested on its own)."""
    sc = cfg.Scenario(gains=cfg.Gains(lambda_per_s=LAM, observer_impedance_Ns_per_m=B_OBS,
                                      alpha_max_Ns_per_m=alpha_max, power_pc_port=port),
                      simulation=cfg.Simulation(dt_s=1e-3, physics_substeps=10),
                      control=cfg.Control(rendering=rendering))
    pc = pack_controller_params(V.CONTROLLER, sc)
    dev = np.zeros(DEVICE.width)
    dev[D_LOC_B] = LOCAL_B
    dev[D_LOC_K] = LOCAL_K
    state = np.zeros(V.MASTER_STATE.width)
    tx = np.zeros(V.CONTROLLER.forward.width)
    cmd = V.master_step(1e-3, pc, dev, state, np.array([f_m]), tdot, x, v, tx)
    return cmd, V.MASTER_STATE.view(state), tx


def eq27(f_m, r_m, tdot, b):
    """Eq 27 written out: P_m^o = f_m^2/b - (f_m - b r_m)^2/(2b) - Tdot2 f_m^2/(2b)."""
    return f_m ** 2 / b - (f_m - b * r_m) ** 2 / (2 * b) - tdot * f_m ** 2 / (2 * b)


def test_registered_with_the_power_check():
    ctrl = get_controller("power-pc")
    assert ctrl is V.CONTROLLER and ctrl.rank == 4
    assert ctrl.passivity == "power" and ctrl.r_passive_devices
    assert ctrl.master_signals["alpha"] == "alpha"


def test_master_step_deficit_is_absorbed_exactly_by_damping_on_v():
    f_m, x, v = 1.0, 0.01, 0.03  # r_m = 0.03 + 2 * 0.01 = 0.05 m/s
    (f0, c, k), s, tx = master_once(f_m, x, v)
    r_m = v + LAM * x
    p = eq27(f_m, r_m, 0.0, B_OBS)
    assert p == pytest.approx(1 / 100 - (1 - 5) ** 2 / 200, rel=1e-12)  # = -0.07 W, by hand
    assert tx[0] == s["r"] == pytest.approx(r_m, rel=1e-15)  # r_m is what goes on the channel (eq 21)
    assert s["p_obs"] == pytest.approx(p, rel=1e-12)
    assert s["alpha"] == pytest.approx(-p / v ** 2, rel=1e-12)  # -P/v_m^2, not -P/r_m^2
    assert s["alpha"] == pytest.approx(0.07 / 0.0009, rel=1e-12)
    assert abs(s["p"]) <= 1e-12 * abs(p)  # post-PC power P_m^o + alpha v_m^2 = 0
    # felt force f_m + alpha v_m as actuator damping: no alpha lambda stiffness
    assert (f0, c, k) == (-f_m, LOCAL_B + s["alpha"], LOCAL_K)


def test_master_step_on_r_is_the_fig5_reading_with_a_spring():
    f_m, x, v = 1.0, 0.01, 0.03
    (f0, c, k), s, _ = master_once(f_m, x, v, port="r")
    r_m = v + LAM * x
    p = eq27(f_m, r_m, 0.0, B_OBS)
    assert s["alpha"] == pytest.approx(-p / r_m ** 2, rel=1e-12)  # -P/r_m^2 = 28 N s/m
    assert abs(s["p"]) <= 1e-12 * abs(p)
    assert (f0, c, k) == (-f_m, LOCAL_B + s["alpha"], LOCAL_K + s["alpha"] * LAM)  # alpha lambda x_m


def test_sampled_rendering_caps_the_total_damping_below_the_zoh_limit():
    """alpha = 77.8 N s/m is asked for; a 10 g, 10 N s/m master at 1 kHz renders at most 21.64 N s/m
    through a ZOH, so B + alpha = 0.5 x 21.64 N s/m and the rest of the deficit is booked."""
    f_m, x, v = 1.0, 0.01, 0.03
    (f0, c, k), s, _ = master_once(f_m, x, v, rendering="sampled")
    cap = 0.5 * zoh_damping_limit(0.01, 10.0, 1e-3)
    assert cap == pytest.approx(10.82, abs=0.01)
    assert c == pytest.approx(cap, rel=1e-15) and s["alpha"] == pytest.approx(cap - LOCAL_B, rel=1e-15)
    assert s["p"] == pytest.approx(-0.07 + s["alpha"] * v ** 2, rel=1e-12)


def test_master_step_pc_is_off_when_the_observer_power_is_nonnegative():
    f_m, x, v = 1.0, 0.0, 0.01  # f_m = b r_m: P_m^o = f_m^2/b = 0.01 W
    (f0, c, k), s, _ = master_once(f_m, x, v)
    assert s["p_obs"] == pytest.approx(0.01, rel=1e-12)
    assert s["alpha"] == 0.0
    assert s["p"] == s["p_obs"]
    assert (f0, c, k) == (-f_m, LOCAL_B, LOCAL_K)


def test_master_step_saturates_at_alpha_max_and_books_the_rest():
    f_m, x, v = 1.0, 0.01, 0.03  # alpha would be 77.8 N s/m
    (f0, c, k), s, _ = master_once(f_m, x, v, alpha_max=10.0)
    assert s["alpha"] == 10.0
    assert s["p"] == pytest.approx(-0.07 + 10.0 * v ** 2, rel=1e-12)  # deficit left: -0.061 W
    assert (c, k) == (LOCAL_B + 10.0, LOCAL_K)


def test_master_step_pc_is_off_below_the_velocity_eps():
    (f0, c, k), s, _ = master_once(1.0, 0.025, 0.0)  # v_m = 0, r_m = 0.05: the same -0.07 W deficit
    assert s["p_obs"] == pytest.approx(-0.07, rel=1e-12)
    assert s["alpha"] == 0.0 and s["p"] == s["p_obs"]  # it cannot damp a master at rest
    assert (c, k) == (LOCAL_B, LOCAL_K)


def test_master_step_uses_the_delay_rate_in_the_observer():
    f_m, x, v, tdot = -0.4, -0.002, 0.02, 0.3
    _, s, _ = master_once(f_m, x, v, tdot=tdot)
    p = eq27(f_m, v + LAM * x, tdot, B_OBS)
    assert s["p_obs"] == pytest.approx(p, rel=1e-12)
    assert s["alpha"] == (pytest.approx(-p / v ** 2, rel=1e-12) if p < 0 else 0.0)


def free_motion(tr):
    """Rows with no contact within +- metrics.free_motion_guard_s (as analysis/metrics.py)."""
    sc = tr.scenario
    contact = np.abs(tr["f_e"]) > sc.metrics.contact_threshold_N
    g = int(round(sc.metrics.free_motion_guard_s / sc.simulation.dt_s))
    cs = np.concatenate([[0], np.cumsum(contact)])
    n = len(contact)
    i = np.arange(n)
    return (cs[np.minimum(n, i + g + 1)] - cs[np.maximum(0, i - g)]) == 0


def felt_force_residual(tr):
    """f_fb(n) - f_m(n) - (B + alpha(n)) v_m(n) - K x_m(n) over rows n with a packet.

    The sampled actuator holds F = f0 - c v_n - k x_n over the period, (x_n, v_n) the state measured
    at the sample instant (ideal sensing here: the trace's), so for c = B + alpha, k = K (port
    velocity) this is 0; for port r (k = K + alpha lambda) it is alpha lambda x_m(n). f_m(n) is the
    slave force of the packet in use, sent T2(n) earlier.
    """
    sc = tr.scenario
    dt = sc.simulation.dt_s
    t2 = tr["T2"][:-1]
    n = np.flatnonzero(np.isfinite(t2))
    sent = n - np.round(t2[n] / dt).astype(int)
    f_m = tr["f_s"][sent]
    b, k = sc.master.local_damping_Ns_per_m, sc.master.local_stiffness_N_per_m
    assert sc.control.rendering == "sampled"
    res = tr["f_fb"][n] - f_m - (b + tr["alpha"][n]) * tr["v_m"][n] - k * tr["x_m"][n]
    return n, res


def test_free_motion_felt_force_has_no_position_proportional_part():
    """paper-simulation (the Fig. 5 scenario: sampled at 5 kHz), measured on this branch:

    port r:        peak free-motion f_fb 1.198 N; alpha lambda x_m (the spring towards the origin)
                   reaches 1.02 N over free motion;
    port velocity: peak free-motion f_fb 0.702 N, all of it f_m + alpha v_m, with alpha capped at
                   0.5 x the master's ZOH damping limit (without the cap it diverges).

    Both facts are asserted, the peaks pinned so that a change that moves them is noticed.
    """
    sc = load_scenario("paper-simulation")
    lam = sc.gains.lambda_per_s
    vel = simulate(sc, "power-pc")
    pow_ = simulate(load_scenario("paper-simulation", ["gains.power_pc_port=r"]), "power-pc")
    free_v = free_motion(vel)
    free_p = free_motion(pow_)

    n, res = felt_force_residual(vel)
    assert np.max(np.abs(res[free_v[n]])) <= 1e-12  # f_fb = f_m + alpha v_m' exactly (B = K = 0 here)

    n, res = felt_force_residual(pow_)
    spring = pow_["alpha"][n] * lam * pow_["x_m"][n]
    assert np.max(np.abs(res - spring)[free_p[n]]) <= 1e-12  # power-pc: the rest is alpha lambda x_m'
    assert np.max(np.abs(spring[free_p[n]])) > 0.9  # measured 1.02 N

    peak_v = np.max(np.abs(vel["f_fb"][free_v]))
    peak_p = np.max(np.abs(pow_["f_fb"][free_p]))
    assert peak_v == pytest.approx(0.702, abs=0.01) and peak_p == pytest.approx(1.198, abs=0.01)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(alpha_max=st.one_of(st.just(math.inf), st.floats(1.0, 500.0)), **R_FAMILY)
def test_post_pc_master_power_is_nonnegative_wherever_the_pc_can_act(alpha_max, **drawn):
    """P_m >= -1e-9 W (metrics.power_eps_W) at every row where alpha is not saturated and
    |v_m| >= velocity_eps (ideal sensing: the trace's v_m is the measured one). The other rows --
    a deficit with the master at rest, or alpha at alpha_max -- are the only violations.

    Checked on the rows a run recorded: under sampled control the velocity-port PC is not stable
    for every draw (found: K_pr 40, lambda 1, b 246, zero delay diverges with alpha capped at 0.5
    x the ZOH limit, and is bounded at 0.3; pinned below), so boundedness is not asserted here."""
    from passivelink.controllers.base import master_damping_cap

    sc = r_family_scenario(**drawn, alpha_max_Ns_per_m=alpha_max)
    tr = simulate(sc, "power-pc")
    bound = min(alpha_max, master_damping_cap(sc) - sc.master.local_damping_Ns_per_m)
    acting = (np.abs(tr["v_m"]) >= sc.gains.velocity_eps_m_per_s) & (tr["alpha"] < bound)
    assert np.all(tr["P_m"][acting] >= -1e-9)
    assert np.all(tr["alpha"] >= 0.0) and np.all(tr["alpha"] <= bound)
    assert np.min(tr["P_s"]) >= -1e-9  # the slave half is power-pc's (claim 5)


def test_the_velocity_port_pc_can_diverge_under_sampled_control_where_a_lower_cap_holds():
    """A finding, pinned: the r-family draw below diverges with power-pc's default cap (0.5 x the
    master's ZOH damping limit) and stays bounded at 0.3, while r-passivity and proposed stay
    bounded on it. The cap bounds the master's own velocity loop, not the loop through the slave."""
    drawn = dict(low=0.0, spread=0.0, loss=0.0, k_pr=40.0, lam=1.0, b=246.0, wall_k=0.0, seed=0)
    assert simulate(r_family_scenario(**drawn), "power-pc").diverged
    assert not simulate(r_family_scenario(**drawn, alpha_zoh_fraction=0.3), "power-pc").diverged
    for c in ("r-passivity", "proposed"):
        assert not simulate(r_family_scenario(**drawn), c).diverged
