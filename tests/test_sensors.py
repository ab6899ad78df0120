"""Encoder quantization and filtered velocity (blocks/sensors.py)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from passivelink.core.layout import SE_WIDTH
from passivelink.blocks.sensors import encoder_resolution, lowpass_alpha, quantize, sense
from passivelink.engine.prepare import pack_params, prepare
from passivelink.engine.simulate import simulate
from passivelink.core import layout as L
from passivelink.scenario import config as cfg

RES = encoder_resolution(32000, 0.013)
DT = 1e-3


def test_paper_encoder_resolution_is_2_55_um():
    # 2 pi * 13 mm / 32,000 counts = 2.5525 um.
    assert RES == pytest.approx(2.5525440310417e-6, rel=1e-12)
    assert round(RES * 1e6, 2) == 2.55


@given(x=st.floats(-1.0, 1.0, allow_subnormal=False))
def test_quantization_error_is_at_most_half_a_count(x):
    q = quantize(x, RES)
    assert abs(q - x) <= RES / 2 * (1 + 1e-9)
    assert abs(q / RES - round(q / RES)) < 1e-6  # an integer number of counts
    assert quantize(q, RES) == pytest.approx(q, abs=1e-15)  # idempotent


@given(x=st.floats(-1.0, 1.0, allow_subnormal=False), v=st.floats(-1.0, 1.0, allow_subnormal=False))
def test_zero_resolution_means_ideal_sensing(x, v):
    se = np.zeros(SE_WIDTH)
    assert sense(se, x, v, 0.0, 0.5, DT) == (x, v)
    assert quantize(x, 0.0) == x


def test_lowpass_alpha_is_the_first_order_discretisation():
    # alpha = wc dt / (1 + wc dt), wc = 2 pi fc; infinite cutoff = raw difference.
    wc = 2 * math.pi * 100.0 * DT
    assert lowpass_alpha(100.0, DT) == pytest.approx(wc / (1 + wc), rel=1e-15)
    assert lowpass_alpha(math.inf, DT) == 1.0


def test_filtered_velocity_converges_to_a_constant_ramp_speed():
    # A ramp at 20 mm/s moves 7.8 counts per period. The backward difference of the quantized
    # position is off by up to one count/dt = 2.55 mm/s per sample; the 100 Hz low-pass (alpha =
    # 0.386) leaves a ripple below alpha * count/dt = 0.98 mm/s (measured 0.62 mm/s) after 50 ms
    # (31 filter time constants), and its mean is the true speed to 0.5 %.
    se = np.zeros(SE_WIDTH)
    alpha = lowpass_alpha(100.0, DT)
    v_true = 0.02
    est = []
    for n in range(200):
        q, v_est = sense(se, 0.001 + v_true * n * DT, v_true, RES, alpha, DT)
        assert abs(q - (0.001 + v_true * n * DT)) <= RES / 2 * (1 + 1e-9)
        est.append(v_est)
    est = np.array(est)
    assert est[0] == 0.0  # first reading: no difference yet
    assert np.all(np.abs(est[50:] - v_true) <= alpha * RES / DT)
    assert np.mean(est[50:]) == pytest.approx(v_true, rel=5e-3)


def test_raw_difference_of_slow_motion_is_quantised_to_counts_per_period():
    # Without filtering, a speed of 0.3 counts/period reads as 0 or 1 count per period.
    se = np.zeros(SE_WIDTH)
    v_true = 0.3 * RES / DT
    readings = {round(sense(se, v_true * n * DT, v_true, RES, 1.0, DT)[1] / (RES / DT), 9)
                for n in range(100)}
    assert readings <= {0.0, 1.0} and readings == {0.0, 1.0}


def test_encoder_settings_reach_the_parameter_vector():
    dev = cfg.Device(encoder=cfg.Encoder(enabled=True, velocity_cutoff_hz=50.0))
    sc = cfg.Scenario(master=dev)
    p = pack_params(sc)
    assert p[L.P_MASTER + L.D_ENC_RES] == pytest.approx(RES, rel=1e-15)
    assert p[L.P_MASTER + L.D_VEL_ALPHA] == pytest.approx(lowpass_alpha(50.0, sc.simulation.dt_s), rel=1e-15)
    assert p[L.P_SLAVE + L.D_ENC_RES] == 0.0  # slave encoder disabled: ideal sensing


def test_direct_slave_receives_the_quantized_master_position(scenario_factory):
    # For `direct` the forward packet carries the master's *measured* position; the slave logs it
    # as x_sd. With the paper encoder it is an integer number of counts and within half a count
    # of the true master position at the send time (constant 20 ms delay = 20 ms / dt steps).
    sc = scenario_factory(delay_s=0.02, duration_s=1.0)
    sc = sc.model_copy(update={"master": cfg.Device(encoder=cfg.Encoder(enabled=True))})
    tr = simulate(sc, "direct")
    hops = int(round(0.02 / sc.simulation.dt_s))
    x_sd = tr["x_sd"][hops:]
    counts = x_sd / RES
    assert np.max(np.abs(counts - np.round(counts))) < 1e-6
    assert np.max(np.abs(x_sd - tr["x_m"][:-hops])) <= RES / 2 * (1 + 1e-9)
    ideal = simulate(scenario_factory(delay_s=0.02, duration_s=1.0), "direct")
    assert not np.array_equal(ideal["x_s"], tr["x_s"])  # sensing changes the run
    # ... but only at the resolution scale: the slave path differs by far less than 1 mm.
    assert np.max(np.abs(ideal["x_s"] - tr["x_s"])) < 1e-4


def test_encoder_with_filtered_velocity_keeps_every_controller_bounded(scenario_factory):
    enc = cfg.Device(encoder=cfg.Encoder(enabled=True))
    sc = scenario_factory(delay_s=0.05, duration_s=1.0, walls=[cfg.Wall(position_m=0.006)])
    sc = sc.model_copy(update={"master": enc, "slave": enc})
    for c in ("direct", "wave", "tdpa"):
        tr = simulate(sc, c)
        assert not tr.diverged, c
        assert np.all(np.isfinite(tr["x_s"])), c
    assert prepare(sc, "wave").params[L.P_SLAVE + L.D_ENC_RES] == pytest.approx(RES)
