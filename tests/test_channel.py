"""Channel: delay and loss models, the arrival schedule, the newest-packet receiver.

Statistical checks use n = 200,000 packets and bounds of >= 5 standard errors, so with the fixed
seeds they are deterministic and far from flaky if the seeding ever changes.
"""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from passivelink.core.layout import RX_SEQ, RX_TDOT
from passivelink.channel.models import (
    ChannelInputError, gilbert_elliott_states, link_delays, read_delay_trace, sample_delays, sample_losses,
)
from passivelink.channel.receiver import TDOT_DELAY_DERIVATIVE, TDOT_RATE_FILTER, accept, delay_rate, delay_rate_update
from passivelink.channel.schedule import arrival_steps, held_sequence, ring_size
from passivelink.engine.loop import new_receiver
from passivelink.engine.prepare import prepare
from passivelink.engine.simulate import simulate
from passivelink.scenario import config as cfg

DATA = Path(__file__).parent / "data"
DT = 1e-3
N = 200_000


def rng(seed=0):
    return np.random.default_rng(seed)


def send_times(n=N):
    return np.arange(n) * DT


# --- delay models ------------------------------------------------------------------------------
def test_constant_delay_is_constant():
    d = sample_delays(cfg.ConstantDelay(value_s=0.2), rng(), send_times(1000))
    assert np.all(d == 0.2)


def test_sinusoidal_delay_follows_its_formula():
    m = cfg.SinusoidalDelay(mean_s=0.1, amplitude_s=0.05, frequency_hz=2.0)
    t = send_times(2000)
    np.testing.assert_allclose(sample_delays(m, rng(), t), 0.1 + 0.05 * np.sin(2 * np.pi * 2.0 * t),
                               rtol=0, atol=1e-15)


def test_uniform_delay_stays_in_range_with_the_right_mean():
    d = sample_delays(cfg.UniformDelay(low_s=0.05, high_s=0.15), rng(), send_times())
    assert d.min() >= 0.05 and d.max() <= 0.15
    se = 0.1 / np.sqrt(12 * N)  # standard error of the mean of U(0.05, 0.15)
    assert abs(d.mean() - 0.1) < 5 * se


def test_normal_delay_is_truncated_to_its_bounds():
    m = cfg.NormalDelay(mean_s=0.1, std_s=0.05, low_s=0.05, high_s=0.15)
    d = sample_delays(m, rng(), send_times())
    assert d.min() >= 0.05 and d.max() <= 0.15
    # Symmetric truncation keeps the mean; the std shrinks (to 0.0270 s for +-1 sigma).
    assert abs(d.mean() - 0.1) < 5 * 0.05 / np.sqrt(N)
    assert d.std() == pytest.approx(0.05 * 0.5396, rel=0.01)


def test_normal_delay_with_zero_spread_is_the_clipped_mean():
    d = sample_delays(cfg.NormalDelay(mean_s=0.3, std_s=0.0, low_s=0.0, high_s=0.2), rng(), send_times(10))
    assert np.all(d == 0.2)


def test_exponential_delay_is_shifted_and_truncated():
    m = cfg.ExponentialDelay(shift_s=0.05, scale_s=0.02, max_s=0.08)
    d = sample_delays(m, rng(), send_times())
    assert d.min() >= 0.05 and d.max() <= 0.08
    # Mean of shift + Exp(scale) truncated at span = max - shift:
    # shift + scale - span e^(-span/scale) / (1 - e^(-span/scale)).
    span, s = 0.03, 0.02
    mean = 0.05 + s - span * np.exp(-span / s) / (1 - np.exp(-span / s))
    assert abs(d.mean() - mean) < 5 * s / np.sqrt(N)


def test_delay_trace_without_time_column_is_replayed_per_packet_and_cycled():
    m = cfg.TraceDelay(path=DATA / "delay_per_packet.csv")
    d = sample_delays(m, rng(), send_times(10))
    np.testing.assert_array_equal(d, [0.01, 0.03, 0.002, 0.02] * 2 + [0.01, 0.03])


def test_delay_trace_with_time_column_is_interpolated_at_send_times():
    m = cfg.TraceDelay(path=DATA / "delay_trace.csv")
    d = sample_delays(m, rng(), np.array([0.0, 0.5, 1.0, 1.5, 2.0, 5.0]))
    np.testing.assert_allclose(d, [0.05, 0.10, 0.15, 0.10, 0.05, 0.05], rtol=0, atol=1e-15)


@pytest.mark.parametrize("name, message", [
    ("missing.csv", "cannot read"),
    ("delay_non_numeric.csv", "non-numeric"),
    ("reference.csv", "column 'delay_s'"),
])
def test_bad_delay_trace_is_a_one_line_error(name, message):
    with pytest.raises(ChannelInputError) as exc:
        read_delay_trace(DATA / name)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_negative_delay_in_a_trace_is_rejected(tmp_path):
    p = tmp_path / "neg.csv"
    p.write_text("delay_s\n0.01\n-0.02\n")
    with pytest.raises(ChannelInputError, match="finite and >= 0"):
        read_delay_trace(p)


# --- loss models ---------------------------------------------------------------------------------
def test_no_loss_loses_nothing():
    assert not sample_losses(cfg.NoLoss(), rng(), 1000).any()


@pytest.mark.parametrize("p", [0.0, 0.05, 0.3, 1.0])
def test_bernoulli_loss_rate_is_its_probability(p):
    lost = sample_losses(cfg.BernoulliLoss(probability=p), rng(), N)
    assert abs(lost.mean() - p) <= 5 * np.sqrt(p * (1 - p) / N)


def test_gilbert_elliott_loss_comes_in_bursts_of_the_expected_length():
    p_gb, p_bg = 0.01, 0.2
    bad = gilbert_elliott_states(rng(), N, p_gb, p_bg)
    assert not bad[0]  # starts good
    # Stationary share of bad: p_gb / (p_gb + p_bg) = 0.0476; mean bad run 1/p_bg = 5 packets.
    assert bad.mean() == pytest.approx(p_gb / (p_gb + p_bg), rel=0.1)
    edges = np.flatnonzero(np.diff(bad.astype(np.int8)))
    runs = np.diff(np.concatenate([[-1], edges]))[1::2]  # lengths of the bad runs
    assert runs.mean() == pytest.approx(1 / p_bg, rel=0.1)
    lost = sample_losses(cfg.GilbertElliottLoss(p_good_to_bad=p_gb, p_bad_to_good=p_bg), rng(), N)
    # Burstiness: P(lost | previous lost) = 1 - p_bg = 0.8, far above the marginal 0.048.
    cond = lost[1:][lost[:-1]].mean()
    assert cond == pytest.approx(1 - p_bg, abs=0.03)
    assert lost.mean() == pytest.approx(p_gb / (p_gb + p_bg), rel=0.1)


def test_gilbert_elliott_without_transitions_never_goes_bad():
    assert not gilbert_elliott_states(rng(), 1000, 0.0, 0.5).any()


# --- seeding -------------------------------------------------------------------------------------
LINK = cfg.Link(delay=cfg.UniformDelay(low_s=0.01, high_s=0.1), loss=cfg.BernoulliLoss(probability=0.2))


def test_link_is_seeded_and_lost_packets_are_nan():
    a = link_delays(LINK, seed=3, stream=1, n=5000, dt=DT)
    b = link_delays(LINK, seed=3, stream=1, n=5000, dt=DT)
    np.testing.assert_array_equal(a, b)
    assert np.isnan(a).mean() == pytest.approx(0.2, abs=5 * np.sqrt(0.16 / 5000))
    assert not np.array_equal(a, link_delays(LINK, seed=4, stream=1, n=5000, dt=DT), equal_nan=True)
    # Forward and backward directions are independent streams of the same seed.
    assert not np.array_equal(a, link_delays(LINK, seed=3, stream=2, n=5000, dt=DT), equal_nan=True)


def test_loss_draws_do_not_shift_the_delay_draws():
    # Delay and loss use separate generators: adding loss only blanks packets.
    a = link_delays(LINK, 0, 1, 3000, DT)
    b = link_delays(cfg.Link(delay=LINK.delay), 0, 1, 3000, DT)
    ok = np.isfinite(a)
    np.testing.assert_array_equal(a[ok], b[ok])


# --- schedule ------------------------------------------------------------------------------------
def test_arrival_step_is_send_step_plus_ceil_delay_over_dt_at_least_one():
    d = np.array([0.0, 0.0004, 0.001, 0.0011, 0.05, np.nan, 2.5])
    ring = ring_size(2.0, DT)
    a = arrival_steps(d, DT, ring)
    # 0 s and 0.4 ms still take one period; exactly 1 ms is one period; 1.1 ms two; 50 ms is 50;
    # lost -> -1; beyond max_delay_s (2 s) -> dropped (-1).
    np.testing.assert_array_equal(a, [1, 2, 3, 5, 54, -1, -1])


delays = st.lists(st.one_of(st.floats(0.0, 0.3, allow_subnormal=False), st.just(float("nan"))), min_size=1, max_size=300)


@given(d=delays)
def test_receiver_never_goes_back_in_sequence(d):
    d = np.array(d)
    ring = ring_size(0.3, DT)
    held = held_sequence(d, DT, ring)
    a = arrival_steps(d, DT, ring)
    assert np.all(np.diff(held) >= 0)  # newest by sequence: monotone
    for n, k in enumerate(held):
        arrived = np.flatnonzero((a >= 0) & (a <= n))
        if k < 0:
            assert arrived.size == 0
        else:
            assert k == arrived.max()  # the newest of what has arrived...
            assert k < n  # ...never a packet sent in the same step


@given(seqs=st.lists(st.integers(0, 50), max_size=100))
def test_live_receiver_accepts_only_newer_packets(seqs):
    rx = new_receiver()
    newest = -1
    for i, k in enumerate(seqs):
        ok = accept(rx, float(k), k * DT, (i + 60) * DT, 0.05, 0.5, TDOT_RATE_FILTER)
        assert ok == (k > newest)
        newest = max(newest, k)
        assert rx[RX_SEQ] == newest
        assert abs(rx[RX_TDOT]) <= 0.5


def test_reordered_packets_are_overtaken_and_the_older_one_ignored():
    # Per-packet delays cycle 10, 30, 2, 20 ms: packet 2 (sent at 2 ms, 2 ms late) arrives at
    # step 4 before packet 0 (step 10) and packet 1 (step 31); when those arrive they are older
    # than what the receiver holds and are dropped.
    d = np.resize([0.010, 0.030, 0.002, 0.020], 40)
    held = held_sequence(d, DT, ring_size(0.1, DT))
    assert list(held[:4]) == [-1, -1, -1, -1]
    assert held[4] == 2 and held[7] == 2
    assert held[8] == 6  # packet 6 (2 ms) arrives at 8
    assert held[10] == 6  # packet 0 arrives at 10: older, ignored


def test_reordering_through_a_delay_trace_scenario(scenario_factory):
    link = cfg.Link(delay=cfg.TraceDelay(path=DATA / "delay_per_packet.csv"))
    sc = scenario_factory(duration_s=0.2, fwd=link, bwd=link)
    inp = prepare(sc, "direct")
    dt = sc.simulation.dt_s
    np.testing.assert_array_equal(inp.held_fwd, held_sequence(inp.delay_fwd, dt, inp.ring_n))
    tr = simulate(sc, "direct")
    # T1 = age of the packet in use: row n holds packet held[n] sent at held[n] dt.
    ok = inp.held_fwd >= 0
    np.testing.assert_allclose(tr["T1"][ok], (np.arange(len(ok))[ok] - inp.held_fwd[ok]) * dt, rtol=0, atol=1e-12)
    assert np.all(np.isnan(tr["T1"][~ok]))


# --- delay-rate estimate -------------------------------------------------------------------------
def estimate_tdot(delays_s, tau=0.05, bound=0.5, mode=TDOT_DELAY_DERIVATIVE, offset_s=0.0):
    """Tdot per control period of a receiver fed by the channel schedule of per-packet delays
    (one packet per period, arrival at the first period at or after it lands), as in the period."""
    ring = ring_size(float(np.nanmax(delays_s)) + 0.01, DT)
    held = held_sequence(delays_s, DT, ring)
    rx = new_receiver()
    out = np.zeros(len(delays_s))
    for n, k in enumerate(held):
        t = n * DT + offset_s  # receiver clock
        if k >= 0:
            accept(rx, k, k * DT, t, tau, bound, mode)
        out[n] = delay_rate(rx, t, tau, bound, mode)
    return out, held


def test_delay_derivative_of_a_stationary_random_delay_has_zero_mean():
    # 20 s of i.i.d. delays 50 +- 20 ms (uniform) with 10 % loss: the true mean rate is 0. The
    # delay-derivative estimator telescopes (mean = (y_end - y_start)/duration); the first
    # estimator ("rate-filter") is biased, as docs/paper.md reports.
    rng = np.random.default_rng(3)
    d = rng.uniform(0.03, 0.07, 20000)
    d[rng.random(d.size) < 0.1] = np.nan
    tdot, held = estimate_tdot(d)
    live = held >= 0
    assert abs(tdot[live].mean()) <= 0.005
    biased, _ = estimate_tdot(d, mode=TDOT_RATE_FILTER)
    assert biased[live].mean() < -0.02


def test_delay_derivative_tracks_a_sinusoidal_delay():
    # T(s) = 0.1 + A sin(w s) by send time s; in receive time t = s + T(s) its rate is
    # T'(s)/(1 + T'(s)). The estimate is that rate through the first-order low-pass (tau), plus
    # the quantisation of arrivals to control periods: a packet is seen up to dt late, and a jump
    # of q <= dt in the delay seen moves the estimate by at most q/tau. So |error| <= dt/tau
    # = 0.02 (the rate itself peaks at 0.067), and its rms is stated below.
    a, w, tau = 0.02, 2 * np.pi * 0.5, 0.05
    n = 10000
    s = np.arange(n) * DT
    tdot, held = estimate_tdot(0.1 + a * np.sin(w * s), tau=tau)
    # reference: the same low-pass applied to the exact rate in receive time, finely integrated
    sf = np.linspace(0, n * DT, 20 * n)
    tf = sf + 0.1 + a * np.sin(w * sf)
    ratef = a * w * np.cos(w * sf) / (1 + a * w * np.cos(w * sf))
    yf = np.zeros_like(ratef)
    for i in range(1, len(sf)):
        h = tf[i] - tf[i - 1]
        yf[i] = yf[i - 1] + h / (tau + h) * (ratef[i] - yf[i - 1])
    t = np.arange(n) * DT
    ref = np.interp(t, tf, yf)
    settled = t > 0.1 + 6 * tau
    assert np.max(np.abs(ratef)) == pytest.approx(a * w / (1 - a * w), rel=1e-3)
    err = tdot[settled] - ref[settled]
    assert np.max(np.abs(err)) <= DT / tau
    assert np.sqrt(np.mean(err ** 2)) <= 0.007  # measured 0.0056


def test_delay_derivative_ignores_a_clock_offset_and_is_bounded():
    d = np.full(3000, 0.08)
    for offset in (0.0, 123.456):
        tdot, _ = estimate_tdot(d, offset_s=offset)
        assert np.max(np.abs(tdot)) < 1e-9
    step = np.where(np.arange(3000) < 1500, 0.08, 0.5)  # a 420 ms jump with tau = 0: one huge rate
    tdot, _ = estimate_tdot(step, tau=0.0, bound=0.3)
    assert np.max(np.abs(tdot)) == 0.3


def test_delay_rate_of_a_constant_delay_is_zero_whatever_the_clock_offset():
    for offset in (0.0, 123.456):  # receiver clock offset [s]: cancels in the differences
        tdot = 0.0
        for k in range(1, 100):
            tdot = delay_rate_update(tdot, (k - 1) * DT, (k - 1) * DT + 0.1 + offset,
                                     k * DT, k * DT + 0.1 + offset, 0.05, 0.5)
        assert tdot == pytest.approx(0.0, abs=1e-9)


def test_delay_rate_estimate_converges_to_a_ramp_slope_and_is_bounded():
    # T(t) = 0.05 + 0.2 t: packets sent every 1 ms arrive every 1.2 ms, raw 1 - 1/1.2 = 1/6.
    slope = 0.2
    tdot = 0.0
    for k in range(1, 2000):
        s0, s1 = (k - 1) * DT, k * DT
        tdot = delay_rate_update(tdot, s0, s0 + 0.05 + slope * s0, s1, s1 + 0.05 + slope * s1, 0.05, 0.5)
    assert tdot == pytest.approx(1 - 1 / (1 + slope), rel=1e-6)
    # A tiny bound clips it.
    assert delay_rate_update(0.0, 0.0, 0.0, DT, 10 * DT, 0.0, 0.1) == 0.1


# --- in the trace ----------------------------------------------------------------------------------
def test_trace_records_the_realised_per_packet_delays(scenario_factory):
    sc = scenario_factory(duration_s=1.0, seed=7, fwd=LINK,
                          bwd=cfg.Link(delay=cfg.ExponentialDelay(), loss=cfg.GilbertElliottLoss()))
    tr = simulate(sc, "tdpa")
    n, dt = len(tr.t), sc.simulation.dt_s
    np.testing.assert_array_equal(tr["delay_fwd"], link_delays(sc.channel.forward, 7, 1, n, dt))
    np.testing.assert_array_equal(tr["delay_bwd"], link_delays(sc.channel.backward, 7, 2, n, dt))
    assert np.isnan(tr["delay_fwd"]).any()  # lost packets are NaN
    # The packet in use is never younger than its own realised delay.
    inp = prepare(sc, "tdpa")
    ok = inp.held_fwd >= 0
    assert np.all(tr["T1"][ok] + 1e-12 >= tr["delay_fwd"][inp.held_fwd[ok]])


def test_constant_delay_packet_age_is_the_delay(scenario_factory):
    tr = simulate(scenario_factory(delay_s=0.08, duration_s=0.5), "wave")
    t = tr.t
    np.testing.assert_allclose(tr["T1"][t >= 0.08], 0.08, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tr["T2"][t >= 0.08], 0.08, rtol=0, atol=1e-12)
    assert np.all(np.isnan(tr["T1"][t < 0.08 - 1e-9]))
    assert np.max(np.abs(tr["Tdot1"])) < 1e-12  # 1 - dt/dt up to rounding of k dt


def test_packets_beyond_max_delay_never_arrive(scenario_factory):
    link = cfg.Link(delay=cfg.ConstantDelay(value_s=0.3))
    sc = scenario_factory(duration_s=1.0, fwd=link, bwd=link)
    sc = sc.model_copy(update={"channel": sc.channel.model_copy(update={"max_delay_s": 0.2})})
    inp = prepare(sc, "direct")
    assert np.all(inp.held_fwd == -1) and np.all(inp.held_bwd == -1)
    tr = simulate(sc, "direct")
    assert np.all(np.isnan(tr["T1"])) and np.all(tr["x_s"] == 0.0)


def test_delay_rate_on_the_random_delay_presets_is_unbiased():
    # Stationary random delay (uniform 50-150 ms per packet): the true mean rate is 0. With the
    # default estimator the mean is within 0.005 (measured ~1e-4); the observers' energy sum then
    # lies within 2 mJ of the Tdot = 0 sum (measured 0.4 mJ on paper-simulation), where the biased
    # 0.1.0 estimator credited the observers with about +20 mJ at 1 kHz and +9 mJ at the presets'
    # 5 kHz (docs/results.md, "Delay-rate estimate").
    from passivelink.scenario.loader import load_scenario

    ends = {}
    for est in ("delay-derivative", "zero", "rate-filter"):
        tr = simulate(load_scenario("paper-simulation", [f"gains.tdot_estimator={est}"]), "proposed")
        if est == "delay-derivative":
            for side in ("1", "2"):
                live = np.isfinite(tr["T" + side])
                assert abs(np.mean(tr["Tdot" + side][live])) <= 0.005
        ends[est] = tr["E_m_obs"][-1] + tr["E_s_obs"][-1]
    assert abs(ends["delay-derivative"] - ends["zero"]) <= 0.002
    assert ends["rate-filter"] - ends["zero"] > 0.005
