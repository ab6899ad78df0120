"""`direct`: slave PD on the delayed master position/velocity, slave force reflected, no passivity measure."""

import numpy as np
import pytest

from passivelink.analysis.metrics import metrics
from passivelink.engine.simulate import simulate
from passivelink.scenario import config as cfg
from passivelink.scenario.loader import load_scenario


def test_zero_delay_slave_tracks_the_master_as_the_linear_pd_predicts(scenario_factory):
    # "Zero" delay is one control period each way (a packet never arrives in the step it is sent,
    # channel/schedule.py). The remaining error is the slave PD (K = 250 N/m, B = 31 N s/m)
    # dragging a 10 g, 10 N s/m slave: e/x_m = (m s^2 + b s)/(m s^2 + (B + b) s + K) at 0.5 Hz,
    # |.| = 0.111, i.e. 1.08 mm for the 9.7 mm master motion. Measured 1.13 mm (the extra is the
    # 1 ms transport and the discretisation). Tolerance: 10 % of the prediction.
    sc = scenario_factory(delay_s=0.0, duration_s=4.0)
    tr = simulate(sc, "direct")
    t = tr.t
    steady = t > 2.0  # after the start transient (slowest pole ~ 0.16 s)
    m, b, B, K = 0.01, 10.0, 31.0, 250.0
    s = 1j * np.pi
    gain = abs((m * s**2 + b * s) / (m * s**2 + (B + b) * s + K))
    predicted = gain * np.max(np.abs(tr["x_m"][steady]))
    err = np.max(np.abs(tr["x_m"] - tr["x_s"])[steady])
    assert err == pytest.approx(predicted, rel=0.10)
    assert err < 0.12 * 0.01  # under 12 % of the 10 mm operator amplitude


def test_zero_delay_with_an_inviscid_slave_tracks_to_tens_of_micrometres(scenario_factory):
    # Without slave viscosity the PD only has to accelerate 10 g: e ~ m w^2 x / K = 0.004 mm,
    # plus one period of transport, v dt = 0.03 mm. Bound: 0.1 mm (1 % of the amplitude).
    sc = scenario_factory(delay_s=0.0, duration_s=3.0)
    sc = sc.model_copy(update={"slave": cfg.Device(viscosity_Ns_per_m=0.0)})
    tr = simulate(sc, "direct")
    e = (tr["x_m"] - tr["x_s"])[tr.t > 1.0]
    assert np.max(np.abs(e)) < 1e-4


@pytest.mark.parametrize("delay_s", [0.0, 0.05])
def test_direct_sends_master_state_and_reflects_the_slave_force(scenario_factory, delay_s):
    sc = scenario_factory(delay_s=delay_s, duration_s=1.0, walls=[cfg.Wall(position_m=0.004)])
    hops = max(1, int(round(delay_s / sc.simulation.dt_s)))  # a packet is delivered the period after it is sent at 0 delay
    tr = simulate(sc, "direct")
    # The slave's desired state is the master's state `hops` periods earlier (bit for bit) ...
    np.testing.assert_array_equal(tr["x_sd"][hops:], tr["x_m"][:-hops])
    np.testing.assert_array_equal(tr["r_sd"][hops:], tr["v_m"][:-hops])
    # ... and the operator feels the force the slave applied, `hops` periods late: under sampled
    # control the slave's command is evaluated at the sample instant and held, so the force it
    # reports is the force its actuator renders over the period, in free motion and in contact.
    d = tr["f_fb"][hops:] - tr["f_s"][:-hops]
    contact = (tr["f_e"] != 0.0)[:-hops]
    assert 0.1 < contact.mean() < 0.9  # both regimes are exercised
    np.testing.assert_allclose(d, 0.0, rtol=0, atol=1e-12)
    assert np.all(tr["f_fb"][:hops] == 0.0)  # nothing felt before the first packet


def test_ideal_servo_slave_reports_a_predicted_force_in_contact(scenario_factory):
    """With ideal-servo rendering the half knows only its nominal device and the force sensor's
    reading at the sample instant (plants/builtin.slave_contact), so in contact its reported force
    misses the applied one by a fraction of how much the wall force changed over the period:
    |F_pred - F_applied| = (c dt + k dt^2) / (m + dt (b + c) + dt^2 k) |df_e| < |df_e|."""
    sc = scenario_factory(delay_s=0.0, duration_s=1.0, walls=[cfg.Wall(position_m=0.004)])
    # (one implicit physics step per period: the half's port model is that step, at 1 kHz)
    sc = sc.model_copy(update={"control": cfg.Control(rendering="ideal-servo"),
                               "simulation": cfg.Simulation(dt_s=1e-3, duration_s=1.0, physics_substeps=1)})
    tr = simulate(sc, "direct")
    d = tr["f_fb"][1:] - tr["f_s"][:-1]
    f_e = tr["f_e"]
    change = np.abs(np.diff(f_e, prepend=0.0))[:-1]
    free = ((f_e == 0.0) & (np.roll(f_e, 1) == 0.0))[:-1]
    np.testing.assert_allclose(d[free], 0.0, rtol=0, atol=1e-12)
    assert np.all(np.abs(d) <= change + 1e-12)
    assert np.max(np.abs(d)) > 1e-4  # the mismatch in contact is real


@pytest.fixture(scope="module")
def stiff_wall_direct():
    return simulate(load_scenario("stiff-wall-200ms"), "direct")


def test_direct_diverges_at_a_stiff_wall_with_200ms_delay(stiff_wall_direct):
    tr = stiff_wall_direct
    m = metrics(tr)
    assert tr.diverged and m["diverged"]
    # Measured: 9.93 s (the scenario is 15 s long; docs/architectures.md quotes it, tests/test_doc_numbers.py checks).
    assert 5.0 < m["diverged_at_s"] < 15.0


def test_direct_energy_grows_without_bound_before_it_diverges(stiff_wall_direct):
    # Peak wall force per 1 s window: 2 N in the first second, then ~1.9x per second (4 N in
    # second 2, 416 N in second 9; > 600 N just before the bound is hit). Required: > 50x.
    tr = stiff_wall_direct
    t, f_e = tr.t, np.abs(tr["f_e"])
    peaks = np.array([f_e[(t >= a) & (t < a + 1)].max() for a in range(int(t[-1]))])
    assert peaks[-1] > 50 * peaks[1]
    # Growth, not a one-off spike: each 3 s block peaks higher than the one before.
    blocks = [peaks[i:i + 3].max() for i in range(0, len(peaks) - 2, 3)]
    assert all(b > a for a, b in zip(blocks, blocks[1:]))


def test_divergence_is_a_result_not_a_crash(stiff_wall_direct):
    tr = stiff_wall_direct
    sc = tr.scenario
    dt = sc.simulation.dt_s
    rows = tr.array.shape[0]
    assert rows < sc.n_steps  # the run stopped early...
    assert np.all(np.isfinite(tr["x_m"])) and np.all(np.isfinite(tr["x_s"]))  # ...with valid rows
    m = metrics(tr)
    # diverged_at_s is the time of the state that left the bounds: one period after the last row.
    assert m["diverged_at_s"] == pytest.approx(tr.t[-1] + dt, abs=1e-12)
    assert m["passivity_violations"] is None  # direct observes nothing: does not apply
    assert m["rms_position_error_m"] is not None


def test_divergence_is_reported_by_the_cli_with_exit_code_zero(tmp_path):
    import json

    from passivelink.cli.main import main

    out = tmp_path / "d"
    with pytest.raises(SystemExit) as exc:
        main(["run", "stiff-wall-200ms", "-c", "direct", "--out", str(out), "--json"])
    assert exc.value.code == 0
    m = json.loads((out / "metrics.json").read_text())["metrics"]
    assert m["diverged"] is True and 5.0 < m["diverged_at_s"] < 15.0
    assert (out / "figure.png").stat().st_size > 0 and (out / "trace.parquet").exists()


def test_reflected_force_is_the_force_a_saturated_slave_applies(scenario_factory):
    sc = scenario_factory(delay_s=0.0, duration_s=1.5, walls=[cfg.Wall(position_m=0.004)])
    sc = sc.model_copy(update={"slave": cfg.Device(force_limit_N=0.2)})
    tr = simulate(sc, "direct")
    assert np.max(np.abs(tr["f_s"])) <= 0.2  # the slave does saturate
    # A saturated actuator applies exactly its limit, which is what the half sends back; otherwise
    # the prediction has the contact error bounded in the test above.
    saturated = (np.abs(tr["f_s"]) == 0.2)[:-1]
    assert saturated.sum() > 50
    np.testing.assert_array_equal(tr["f_fb"][1:][saturated], tr["f_s"][:-1][saturated])
    change = np.abs(np.diff(tr["f_e"], prepend=0.0))[:-1]
    assert np.all(np.abs(tr["f_fb"][1:] - tr["f_s"][:-1]) <= change + 1e-12)
