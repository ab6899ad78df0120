"""Metrics (analysis/metrics.py): contract keys and each definition, checked on hand-built traces."""

import json
import math

import numpy as np
import pytest

from passivelink.analysis.metrics import METRIC_NAMES, metrics
from passivelink.core.layout import N_COLUMNS, TRACE_COLUMNS
from passivelink.engine.simulate import simulate
from passivelink.scenario import config as cfg
from passivelink.trace import Trace

DT = 1e-3
CONTRACT_KEYS = ("rms_position_error_m final_position_error_m max_position_error_m force_tracking_rmse_N "
                 "peak_free_motion_feedback_N peak_feedback_rate_N_per_s min_energy_master_J "
                 "min_energy_slave_J passivity_violations diverged diverged_at_s").split()


def synthetic(controller="direct", n=1000, diverged=False, **cols):
    """A Trace of n rows: t = n dt, given columns, zeros for positions/forces, NaN elsewhere."""
    arr = np.full((n, N_COLUMNS), np.nan)
    arr[:, TRACE_COLUMNS.index("t")] = np.arange(n) * DT
    for c in ("x_m", "x_s", "f_fb", "f_e"):
        arr[:, TRACE_COLUMNS.index(c)] = 0.0
    for c, v in cols.items():
        arr[:, TRACE_COLUMNS.index(c)] = v
    return Trace(array=arr, scenario=SYNTHETIC_SCENARIO, controller=controller, diverged=diverged)


SYNTHETIC_SCENARIO = cfg.Scenario(simulation=cfg.Simulation(dt_s=DT))  # the synthetic rows' period


def test_metrics_have_the_contract_keys_and_are_strict_json(scenario_factory):
    for c in ("direct", "wave", "tdpa"):
        m = metrics(simulate(scenario_factory(duration_s=0.5), c))
        assert set(CONTRACT_KEYS) <= set(m) and list(m) == list(METRIC_NAMES)
        json.dumps(m, allow_nan=False)  # NaN/inf become null, never invalid JSON
        assert isinstance(m["diverged"], bool)
        # an int where the controller has a passivity check; null for direct (nothing observed)
        assert isinstance(m["passivity_violations"], int) if c != "direct" else m["passivity_violations"] is None


def test_position_error_metrics():
    e = np.concatenate([np.full(500, 0.001), np.full(500, -0.003)])
    m = metrics(synthetic(x_m=e, x_s=0.0))
    assert m["rms_position_error_m"] == pytest.approx(math.sqrt((0.001**2 + 0.003**2) / 2), rel=1e-12)
    assert m["max_position_error_m"] == pytest.approx(0.003, rel=1e-12)
    assert m["final_position_error_m"] == pytest.approx(0.003, rel=1e-12)


def test_force_tracking_compares_felt_force_with_the_delay_aligned_environment_force():
    # f_e is a pulse of 1 N over rows 200..399; the packet in use is 50 ms old (T2 = 0.05 s), so a
    # perfect reflection is f_fb[n] = f_e[n - 50]. Error only where the aligned f_e is in contact.
    n = 1000
    f_e = np.zeros(n)
    f_e[200:400] = 1.0
    aligned = np.zeros(n)
    aligned[250:450] = 1.0
    m = metrics(synthetic(n=n, f_e=f_e, f_fb=aligned, T2=0.05))
    assert m["force_tracking_rmse_N"] == pytest.approx(0.0, abs=1e-15)
    m = metrics(synthetic(n=n, f_e=f_e, f_fb=aligned * 0.8, T2=0.05))
    assert m["force_tracking_rmse_N"] == pytest.approx(0.2, rel=1e-12)
    # Unaligned (T2 = 0) the same felt force is 1 N off on 50 of 200 contact rows: sqrt(50/200).
    m = metrics(synthetic(n=n, f_e=f_e, f_fb=aligned, T2=0.0))
    assert m["force_tracking_rmse_N"] == pytest.approx(math.sqrt(50 / 200), rel=1e-12)
    assert metrics(synthetic(n=n))["force_tracking_rmse_N"] is None  # never in contact


def test_free_motion_excludes_rows_near_contact():
    # Contact over rows 400..599; guard 0.3 s = 300 rows, so free motion is rows < 100 and > 899.
    n = 1000
    f_e = np.zeros(n)
    f_e[400:600] = 2.0
    f_fb = np.zeros(n)
    f_fb[50] = 0.5  # free motion
    f_fb[150] = 3.0  # within the guard of the contact: not free motion
    f_fb[950] = -0.7  # free motion
    m = metrics(synthetic(n=n, f_e=f_e, f_fb=f_fb))
    assert m["peak_free_motion_feedback_N"] == pytest.approx(0.7, rel=1e-12)
    # The peak rate counts every row: the 3 N spike gives 3 N per 1 ms.
    assert m["peak_feedback_rate_N_per_s"] == pytest.approx(3.0 / DT, rel=1e-12)
    assert m["peak_free_motion_feedback_rate_N_per_s"] == pytest.approx(0.7 / DT, rel=1e-12)
    always = metrics(synthetic(n=n, f_e=np.full(n, 1.0)))
    assert always["peak_free_motion_feedback_N"] is None  # no free motion at all


def test_min_energies_and_passivity_violations_per_architecture():
    e_m = np.linspace(1e-3, -2e-9, 1000)  # the last few rows dip below -1e-9 J
    e_s = np.full(1000, 5e-4)
    m = metrics(synthetic("tdpa", E_m=e_m, E_s=e_s))
    assert m["min_energy_master_J"] == pytest.approx(-2e-9, rel=1e-12)
    assert m["min_energy_slave_J"] == pytest.approx(5e-4, rel=1e-12)
    assert m["passivity_violations"] == int(np.sum(e_m < -1e-9))
    # wave: the channel energy E_m - E_s is what must stay >= 0.
    m = metrics(synthetic("wave", E_m=np.full(1000, 1.0), E_s=np.r_[np.full(990, 0.5), np.full(10, 1.1)]))
    assert m["passivity_violations"] == 10
    # r-passivity family: post-PC powers P_m, P_s.
    p = np.zeros(1000)
    p[::100] = -1e-6
    m = metrics(synthetic("proposed", P_m=p, P_s=np.zeros(1000), E_m=0.0, E_s=0.0))
    assert m["passivity_violations"] == 10
    m = metrics(synthetic("direct"))
    assert m["passivity_violations"] is None  # nothing observed: does not apply (the vector keeps -1)
    assert m["min_energy_master_J"] is None and m["min_energy_slave_J"] is None


def test_divergence_time_is_one_period_after_the_last_valid_row():
    m = metrics(synthetic(n=1234, diverged=True))
    assert m["diverged"] is True
    assert m["diverged_at_s"] == pytest.approx(1234 * DT, abs=1e-12)
    m = metrics(synthetic(n=1234))
    assert m["diverged"] is False and m["diverged_at_s"] is None


def test_empty_trace_gives_null_metrics_not_an_error():
    m = metrics(synthetic(n=0, diverged=True))
    assert m["diverged"] is True
    assert m["rms_position_error_m"] is None and m["passivity_violations"] is None


def test_damping_energy_is_the_final_integral_of_b_act_v_squared():
    e = np.linspace(0.0, 0.02, 1000)
    assert metrics(synthetic("proposed", E_Bact=e, E_m=0.0, E_s=0.0, P_m=0.0, P_s=0.0))["damping_energy_J"] == 0.02
    assert metrics(synthetic("wave"))["damping_energy_J"] is None


def test_metrics_of_a_run_match_a_numpy_recomputation(scenario_factory):
    sc = scenario_factory(delay_s=0.05, duration_s=2.0, walls=[cfg.Wall(position_m=0.005)])
    tr = simulate(sc, "wave")
    m = metrics(tr)
    e = tr["x_m"] - tr["x_s"]
    assert m["rms_position_error_m"] == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-12)
    assert m["max_position_error_m"] == pytest.approx(np.max(np.abs(e)), rel=1e-12)
    assert m["final_position_error_m"] == pytest.approx(abs(e[-1]), rel=1e-12)
    assert m["peak_feedback_rate_N_per_s"] == pytest.approx(np.max(np.abs(np.diff(tr["f_fb"]))) / sc.simulation.dt_s,
                                                            rel=1e-12)
    assert m["min_energy_master_J"] == pytest.approx(np.min(tr["E_m"]), rel=1e-12)


# --- the felt-force and port-energy metrics (definitions in analysis/metrics.py) -----------------
def test_chatter_counts_steps_one_way_and_back_in_free_motion_only():
    n = 1000
    f = np.zeros(n)
    f[100:110:2] = 0.05  # rows 100, 102, ..., 108 at 50 mN, the others 0
    f_e = np.zeros(n)
    f_e[800:] = 1.0  # contact from row 800: free motion ends 0.3 s (300 rows) before it
    f[850:860:2] = 0.05  # chatter in contact does not count
    m = metrics(synthetic(f_fb=f, f_e=f_e))
    # steps d_99 .. d_108 (d_i = f[i+1] - f[i]) alternate +, -, +, ...: 10 steps, 9 reversals
    assert m["free_motion_chatter_steps"] == 9
    m2 = metrics(synthetic(f_fb=f * 0.1, f_e=f_e))  # 5 mN steps: below the 10 mN threshold
    assert m2["free_motion_chatter_steps"] == 0
    # total variation: 10 steps of 0.05 N in free motion over the free rows' duration
    free_rows = 500 - 1  # rows 0..499 free (contact at 800 - 300 guard), pairs inside: 499
    assert m["free_motion_feedback_total_variation_N_per_s"] == pytest.approx(10 * 0.05 / (free_rows * DT))


def test_high_pass_rms_of_a_sinusoid_matches_the_one_pole_gain():
    n = 20000
    t = np.arange(n) * DT
    for fc in (10.0, 200.0):
        for f_sig in (2.0, 100.0):
            sc = cfg.Scenario(simulation=cfg.Simulation(dt_s=DT), metrics=cfg.Metrics(hf_cutoff_hz=fc))
            tr = synthetic(n=n, f_fb=np.sin(2 * np.pi * f_sig * t))
            tr.scenario = sc
            got = metrics(tr)["free_motion_feedback_hf_rms_N"]
            # one-pole high-pass y_i = a (y_{i-1} + x_i - x_{i-1}): |H| at the signal frequency
            a = 1.0 / (1.0 + 2 * np.pi * fc * DT)
            z = np.exp(1j * 2 * np.pi * f_sig * DT)
            gain = abs(a * (1 - 1 / z) / (1 - a / z))
            assert got == pytest.approx(gain / np.sqrt(2), rel=0.02), (fc, f_sig)


def test_operator_and_actuator_energies_are_force_times_displacement():
    n = 100
    x = np.concatenate([np.linspace(0, 0.01, 50), np.linspace(0.01, 0.0, 50)])  # out and back
    f_h = np.where(np.arange(n) < 50, 1.0, 2.0)  # pushes out with 1 N, then 2 N while it returns
    m = metrics(synthetic(n=n, x_m=x, f_h=f_h, f_fb=-f_h, f_s=np.zeros(n), x_s=np.zeros(n)))
    # out: +1 N x 10 mm = +0.01 J (over 49 steps, the 50th step is the turn at 0 displacement);
    # back: 2 N x -10 mm = -0.02 J: the operator ends at -0.01 J, the minimum
    assert m["operator_energy_min_J"] == pytest.approx(-0.01, rel=1e-9)
    # the actuator force is -f_fb = f_h: the same work
    assert m["actuator_net_energy_J"] == pytest.approx(-0.01, rel=1e-9)


def test_contact_onsets_count_the_rising_edges():
    f_e = np.zeros(1000)
    for a in (100, 300, 301, 600):
        f_e[a:a + 50] = 0.5  # 300 and 301 overlap: one contact
    f_e[0] = 0.5  # the first row in contact counts
    assert metrics(synthetic(f_e=f_e))["contact_onsets"] == 4


def test_channel_energy_min_integrates_the_two_port_powers():
    # 0.2 W into the channel for 100 steps (+0.02 J), then 0.5 W out for 100 steps (-0.05 J):
    # E_ch ends at -0.03 J, its minimum; without declared port powers (NaN) the metric is null.
    n = 1000
    p_m = np.zeros(n)
    p_s = np.zeros(n)
    p_m[100:200] = 0.2
    p_s[300:400] = 0.5
    m = metrics(synthetic(n=n, P_ch_m=p_m, P_ch_s=p_s))
    assert m["channel_energy_min_J"] == pytest.approx(-0.03, rel=1e-9)
    assert metrics(synthetic(n=n))["channel_energy_min_J"] is None
