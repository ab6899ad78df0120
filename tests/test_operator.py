"""Operator model: scripted force, or a hand (PD spring-damper) tracking a reference.

The hand force over step n is f_h = f_script + K_h (x_ref - x_m') + B_h (v_ref - v_m'), rendered
implicitly (primed: end of the period, step 5 of engine/period.py); the trace logs it in row n.
"""

from pathlib import Path

import numpy as np
import pytest

from passivelink.channel.models import ChannelInputError
from passivelink.engine.prepare import prepare, reference_trajectory
from passivelink.engine.simulate import simulate
from passivelink.scenario import config as cfg

DATA = Path(__file__).parent / "data"


def with_operator(sc, op):
    return sc.model_copy(update={"operator": op})


def test_scripted_force_is_applied_exactly_in_its_window(scenario_factory):
    op = cfg.Operator(kind="force", forces=[cfg.ForceStep(start_s=0.2, stop_s=0.5, force_N=0.3),
                                            cfg.ForceStep(start_s=0.4, stop_s=0.6, force_N=-0.1)])
    tr = simulate(with_operator(scenario_factory(duration_s=1.0), op), "direct")
    t, f_h = tr.t, tr["f_h"]
    # Half-open windows [start, stop), superposed; no hand: nothing else acts on the master.
    expected = np.where((t >= 0.2) & (t < 0.5), 0.3, 0.0) + np.where((t >= 0.4) & (t < 0.6), -0.1, 0.0)
    np.testing.assert_allclose(f_h, expected, rtol=0, atol=1e-15)
    assert np.all(np.isnan(tr["x_ref"]))  # no reference without a hand
    # The master moves only once pushed.
    assert np.all(tr["x_m"][t <= 0.2] == 0.0) and tr["x_m"][-1] > 0.0


def test_hand_force_is_the_pd_on_the_end_of_period_state(scenario_factory):
    # One physics step per period, so the end of the step is the end of the period (with n
    # sub-steps the logged f_h is the mean of the PD over each sub-step's end state).
    sc = scenario_factory(delay_s=0.02, duration_s=1.0)
    sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(update={"physics_substeps": 1})})
    tr = simulate(sc, "wave")
    inp = prepare(sc, "wave")
    op = sc.operator
    x1, v1 = tr["x_m"][1:], tr["v_m"][1:]
    expected = op.stiffness_N_per_m * (inp.x_ref[:-1] - x1) + op.damping_Ns_per_m * (inp.v_ref[:-1] - v1)
    # Same arithmetic as the loop, different association order: 1e-12 N.
    np.testing.assert_allclose(tr["f_h"][:-1], expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(tr["x_ref"], inp.x_ref)


def test_hand_tracks_a_sinusoid_in_free_motion(scenario_factory):
    # 10 mm at 0.5 Hz (peak 31 mm/s). The 300 N/m hand spring drags the master's 10 N s/m and the
    # slave's 10 N s/m reflected through the coupling: lag ~ 20 N s/m * 31 mm/s / 300 N/m = 2.1 mm
    # (measured 2.0 mm). Bound: 2.5 mm, 25 % of the amplitude.
    sc = scenario_factory(delay_s=0.0, duration_s=3.0)
    tr = simulate(sc, "direct")
    t = tr.t
    x_ref = 0.01 * np.sin(2 * np.pi * 0.5 * t)
    np.testing.assert_allclose(tr["x_ref"], x_ref, rtol=0, atol=1e-15)
    assert np.max(np.abs(tr["x_m"][t > 1.0] - x_ref[t > 1.0])) < 0.25 * 0.01


def test_sinusoid_reference_honours_offset_and_phase():
    t = np.linspace(0, 2, 201)
    ref = cfg.Sinusoid(amplitude_m=0.002, frequency_hz=1.5, offset_m=0.001, phase_rad=0.3)
    np.testing.assert_allclose(reference_trajectory(ref, t),
                               0.001 + 0.002 * np.sin(2 * np.pi * 1.5 * t + 0.3), rtol=0, atol=1e-18)


def test_moves_reach_each_target_smoothly_and_hold():
    ref = cfg.Moves(segments=[cfg.Move(duration_s=0.5), cfg.Move(duration_s=1.0, to_m=0.01),
                              cfg.Move(duration_s=0.5), cfg.Move(duration_s=1.0, to_m=-0.005)])
    dt = 1e-3
    t = np.arange(int(3.5 / dt)) * dt
    x = reference_trajectory(ref, t)
    assert np.all(x[t < 0.5] == 0.0)  # initial hold at 0
    assert x[np.searchsorted(t, 1.5)] == pytest.approx(0.01, abs=1e-15)
    assert np.all(x[(t >= 1.5) & (t < 2.0)] == pytest.approx(0.01, abs=1e-15))
    assert np.all(x[t >= 3.0] == pytest.approx(-0.005, abs=1e-15))  # holds after the last segment
    # Min-jerk: monotone within a move, continuous (max step = peak speed 1.875 * 10 mm/1 s * dt).
    move = x[(t >= 0.5) & (t < 1.5)]
    assert np.all(np.diff(move) >= 0)
    assert np.max(np.abs(np.diff(x))) <= 1.875 * 0.015 / 1.0 * dt * 1.01
    # Zero velocity at both ends of a move (smooth start and stop): first step tiny.
    assert x[np.searchsorted(t, 0.5) + 1] < 1e-8


def test_csv_reference_is_interpolated_linearly_and_held_at_the_ends(tmp_path):
    ref = cfg.CsvReference(path=DATA / "reference.csv")
    t = np.array([0.0, 0.25, 0.5, 1.25, 1.5, 3.0])
    np.testing.assert_allclose(reference_trajectory(ref, t),
                               [0.0, 0.0025, 0.005, 0.0025, 0.0, 0.0], rtol=0, atol=1e-15)


def test_csv_reference_drives_a_run(scenario_factory):
    op = cfg.Operator(reference=cfg.CsvReference(path=DATA / "reference.csv"))
    tr = simulate(with_operator(scenario_factory(duration_s=1.5), op), "direct")
    assert tr["x_ref"][np.searchsorted(tr.t, 0.5)] == pytest.approx(0.005, abs=1e-12)
    assert np.max(tr["x_m"]) > 0.004  # the master follows the 5 mm plateau


@pytest.mark.parametrize("name, message", [
    ("missing.csv", "cannot read"),
    ("reference_bad_header.csv", "needs a header with columns 't' and 'x'"),
])
def test_bad_reference_csv_is_a_clean_error_naming_the_field(scenario_factory, name, message):
    op = cfg.Operator(reference=cfg.CsvReference(path=DATA / name))
    with pytest.raises(ChannelInputError) as exc:
        prepare(with_operator(scenario_factory(duration_s=0.1), op))
    assert str(exc.value).startswith("operator.reference.path")
    assert message in str(exc.value)
    assert "\n" not in str(exc.value)
