"""The paper's claims on the presets (docs/results.md states the same numbers, from the same code).

Where a claim does not hold in our model, the test asserts what does hold and pins the failing part,
so a change that flips it forces docs/results.md to be regenerated and re-read.
"""

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from passivelink.engine.prepare import RPassivityWarning, prepare
from passivelink.engine.simulate import simulate
from passivelink.paper import claims as C
from passivelink.scenario import config as cfg
from strategies import R_FAMILY, r_family_scenario


def test_claim1_proposed_lowers_the_free_motion_force_but_not_5x_and_not_the_force_rate():
    c = C.spikes()
    n = c.numbers
    # With the benchmark's PC on v_m and capped at half the ZOH limit (sampled, 5 kHz) its felt
    # force is 4.3x proposed's, not 5x: the magnitude part fails too (pinned: measured 4.27)
    assert 3.5 < n["force_ratio"] < 5.0
    # The rate part does not hold (docs/results.md explains why): pinned so that a change is noticed.
    assert n["rate_ratio"] < 5.0 and not c.holds
    # ...and the fastest changes of proposed's felt force come from the received force, not B_act:
    assert n["peak_free_rate_proposed_received_force_N_per_s"] >= 0.9 * n["peak_free_rate_proposed_N_per_s"]


def test_claim2_proposed_resynchronises_within_3_s_and_does_not_drift_while_tdpa_drifts():
    c = C.synchronisation()
    n = c.numbers
    assert n["holds"] >= 10
    assert n["max_settle_time_s"] <= 3.0  # below 0.5 mm within 3 s of every hold
    assert n["proposed_drift_growth_m"] <= 1e-4  # no growth (tolerance 0.1 mm)
    assert n["tdpa_hold_end_error_max_m"] >= 5 * n["proposed_hold_end_error_max_m"]
    # Not asserted: the sign of tdpa's growth on this one run. tdpa's offset is a random walk
    # (docs/tdpa-drift.md: over 100 seeds its RMS grows ~ t^0.44, interval 0.32-0.55), and a single
    # run is chaotic in its last bits: writing the period's divisions as products with reciprocals
    # (2026-12-17) turned this run's growth from +1.15 mm to -0.12 mm and its largest hold-end
    # error from 6.4 to 5.1 mm, while proposed's numbers did not move.
    assert c.holds


def test_claim3_felt_force_tracks_contact_force_within_10_percent():
    c = C.force_tracking()
    assert all(v <= 0.10 for k, v in c.numbers.items() if k.endswith("_relative"))
    assert c.holds


def test_claim4_protected_controllers_stay_bounded_unprotected_fail_on_stiff_wall():
    c = C.stability(delays=(0.2, 1.0), duration_s=15.0)
    table = c.numbers["table"]
    for (scen, chan, ctrl), stable in table.items():
        if ctrl in ("power-pc", "proposed"):
            assert stable, (scen, chan, ctrl)
    assert not table[("stiff-wall-200ms", "constant 0.2 s", "direct")]
    assert not table[("stiff-wall-200ms", "constant 0.2 s", "r-passivity")]
    assert c.holds


def test_claim5_slave_observer_nonnegative_after_pc_on_presets():
    n = C.passivity().numbers
    presets = ("paper-simulation", "paper-experiment", "random-delay-loss")
    for name in presets:
        for c in ("power-pc", "proposed"):
            # Post-PC slave power never negative; tolerance 1e-9 W (the PC makes P_s exactly 0 when
            # it acts, rounding aside).
            assert n[f"{name}/{c}_min_P_s_W"] >= -1e-9, (name, c)
            assert n[f"{name}/{c}_all_finite"] is True, (name, c)  # no NaN/inf in a physical column
    assert len(n) == 2 * 2 * len(presets)  # every preset and controller was run


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(controller=st.sampled_from(["power-pc", "proposed"]), **R_FAMILY)
def test_slave_observer_power_is_nonnegative_after_pc_for_any_scenario(controller, **drawn):
    """Claim 5 as an invariant: post-PC slave power >= -1e-9 W at every step; physical columns finite."""
    sc = r_family_scenario(**drawn)
    tr = simulate(sc, controller)
    assert np.min(tr["P_s"]) >= -1e-9
    cols = [tr.columns.index(k) for k in C.PHYSICAL]
    assert np.all(np.isfinite(tr.array[:, cols]))


def test_r_passivity_condition_violation_warns_with_the_values():
    sc = cfg.Scenario(slave=cfg.Device(mass_kg=0.01, viscosity_Ns_per_m=0.01),
                      gains=cfg.Gains(lambda_per_s=2.0))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        prepare(sc, "r-passivity")
        prepare(sc, "tdpa")  # not an r-passivity controller: no warning
    msgs = [str(w.message) for w in caught if issubclass(w.category, RPassivityWarning)]
    assert len(msgs) == 1
    assert "slave" in msgs[0] and "0.01" in msgs[0] and "0.02" in msgs[0]


def test_claim6_proposed_returns_energy_to_the_operator_on_low_viscosity_devices():
    """The measured failure of docs/results.md, claim 6: with 1 N s/m devices proposed gives the
    operator back a few mJ (measured -2.85 mJ) where power-pc gives none."""
    c = C.operator_passivity(scenarios=("paper-simulation",), viscosities=(1.0,))
    t = c.numbers["table"]
    assert not c.holds
    assert t[(1.0, "paper-simulation", "proposed")]["operator_energy_min_J"] < -1e-3
    assert t[(1.0, "paper-simulation", "power-pc")]["operator_energy_min_J"] >= -1e-9


def test_pareto_front_keeps_only_undominated_points():
    from passivelink.paper.damping_map import pareto

    def row(onsets, ratio, diverged=False):
        return {"contact_onsets": onsets, "force_ratio": ratio, "diverged": diverged}

    rows = [row(3, 4.0), row(3, 9.0), row(10, 9.5), row(20, 9.5), row(2, 1.0), row(1, 50.0, diverged=True)]
    assert pareto(rows) == [row(2, 1.0), row(3, 9.0), row(10, 9.5)]


def test_a_softer_k_pr_gives_proposed_steady_contact_and_the_claimed_force_ratio():
    """docs/results.md, "Choosing ζ and K_pr": with K_pr = 16 N s/m and ζ = 0.03 m²/s² proposed
    makes the 3 intended contacts and its free-motion force is > 5x below power-pc's."""
    from passivelink.paper.damping_map import zeta_kpr_map

    (r,) = zeta_kpr_map(zetas=(0.03,), kprs=(16.0,))
    assert r["contact_onsets"] == 3 and r["force_ratio"] > 5 and not r["diverged"]
