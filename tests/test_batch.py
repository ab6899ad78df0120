"""The compiled batch engine runs the same loop and metrics as the single-run engines.

Tolerance: none. Traces and metrics are compared bit for bit (same loop, same IEEE operations;
metric_vector sums in one explicit in-order loop, interpreted or compiled).
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from passivelink.analysis.metrics import METRIC_NAMES, metrics, metrics_from_vector, trace_metric_vector
from passivelink.core import layout as L
from passivelink.controllers import CONTROLLERS
from passivelink.channel.batch import kernel_channel, kernel_run_channel, seeded_channel
from passivelink.channel.schedule import held_sequence
from passivelink.engine.batch import BLOCK_ROWS, WINDOW_ROWS, ChunkSpec, ensure_schedules, prepare_chunk, run_channel, run_chunk, simulate_batch
from passivelink.engine.compiled import run_loop_jit
from passivelink.engine.prepare import prepare
from passivelink.engine.simulate import simulate
from passivelink.scenario import config as cfg
from passivelink.scenario.loader import load_scenario
# imported here, not in the test: importing a module of @given tests inside a running @given test
# is hypothesis's nested-given error (it failed whenever this file ran without that one collected)
from test_channel_held import oracle as held_oracle


def with_seed(sc, seed):
    return sc.model_copy(update={"simulation": sc.simulation.model_copy(update={"seed": seed})})


def assert_metrics_equal(expected: dict, got: dict):
    for k in METRIC_NAMES:
        assert expected[k] == got[k], k


@pytest.fixture(scope="module")
def trace_link(tmp_path_factory):
    path = tmp_path_factory.mktemp("delays") / "delays.csv"
    t = np.arange(0, 1.2, 0.01)
    path.write_text("t,delay_s\n" + "".join(f"{a:.3f},{0.05 + 0.04 * math.sin(7 * a):.6f}\n" for a in t))
    return cfg.Link(delay=cfg.TraceDelay(path=path), loss=cfg.BernoulliLoss(probability=0.05))


@pytest.mark.slow  # every controller x every channel family; test_batch_equals_reference_engine_for_every_architecture is the fast tier's
def test_batch_traces_and_metrics_equal_single_runs_for_every_architecture_and_channel(scenario_factory, channels,
                                                                                       trace_link):
    links = dict(channels, trace=trace_link)
    scs, ctrls = [], []
    for name, link in links.items():
        for c in CONTROLLERS:
            scs.append(scenario_factory(duration_s=0.6, walls=[cfg.Wall(position_m=0.004)], fwd=link,
                                        bwd=link, seed=len(scs)))
            ctrls.append(c)
    res = simulate_batch(scs, ctrls, keep=tuple(range(len(scs))))
    assert res.metrics.shape == (len(scs), len(METRIC_NAMES))
    for i, (sc, c) in enumerate(zip(scs, ctrls)):
        tr = simulate(sc, c, engine="compiled")
        assert np.array_equal(res.traces[i], tr.array, equal_nan=True), (c, i)
        assert res.rows[i] == tr.array.shape[0]
        assert_metrics_equal(metrics(tr), metrics_from_vector(res.metrics[i]))


def test_batch_equals_reference_engine_for_every_architecture(scenario_factory, channels):
    """Directly against the oracle (not only through the compiled single-run engine)."""
    link = channels["uniform+bernoulli"]
    sc = scenario_factory(duration_s=0.3, walls=[cfg.Wall(position_m=0.004)], fwd=link, bwd=link, seed=7)
    names = list(CONTROLLERS)
    res = simulate_batch([sc] * len(names), names, keep=tuple(range(len(names))))
    for i, c in enumerate(names):
        ref = simulate(sc, c, engine="reference")
        assert np.array_equal(res.traces[i], ref.array, equal_nan=True), c
        assert_metrics_equal(metrics(ref), metrics_from_vector(res.metrics[i]))


def test_diverging_and_different_length_runs_share_a_chunk(scenario_factory):
    # direct coupling on the 10 kN/m wall with 200 ms delay diverges; the others are shorter/longer
    stiff = load_scenario("stiff-wall-200ms", ["simulation.duration_s=12"])
    short = scenario_factory(duration_s=0.3)
    fine = short.model_copy(update={"simulation": short.simulation.model_copy(update={"dt_s": 0.0005, "duration_s": 0.4})})
    scs, ctrls = [stiff, short, fine, stiff], ["direct", "wave", "tdpa", "proposed"]
    res = simulate_batch(scs, ctrls, keep=(0, 2))
    for i, (sc, c) in enumerate(zip(scs, ctrls)):
        tr = simulate(sc, c)
        assert res.rows[i] == tr.array.shape[0]
        assert_metrics_equal(metrics(tr), metrics_from_vector(res.metrics[i]))
    assert metrics_from_vector(res.metrics[0])["diverged"]
    assert res.rows[0] < stiff.n_steps
    assert np.array_equal(res.traces[2], simulate(fine, "tdpa").array, equal_nan=True)
    assert set(res.traces) == {0, 2}  # only the traces asked for are kept


def test_runs_longer_than_the_kernels_window_keep_their_metrics_kept_or_not():
    """A 1-DOF run whose trace is not kept is simulated into a window of rows that slides (engine/
    batch.py, BLOCK_ROWS, WINDOW_ROWS) with its metrics folded block by block; kept, into its whole
    trace. Both give simulate()'s metrics, including a run that diverges after the window slid."""
    lossy = load_scenario("random-delay-loss", ["simulation.duration_s=6", "simulation.dt_s=0.001"])
    stiff = load_scenario("stiff-wall-200ms", ["simulation.duration_s=12"])
    window = WINDOW_ROWS + 2 * BLOCK_ROWS + round(lossy.metrics.free_motion_guard_s / lossy.simulation.dt_s)
    assert lossy.n_steps > 2 * window
    scs = [with_seed(lossy, 5), with_seed(lossy, 5), with_seed(lossy, 6), stiff, stiff]
    ctrls = ["proposed", "proposed", "tdpa", "direct", "direct"]
    res = simulate_batch(scs, ctrls, keep=(1, 4))
    for i, (sc, c) in enumerate(zip(scs, ctrls)):
        tr = simulate(sc, c)
        assert res.rows[i] == tr.array.shape[0]
        assert_metrics_equal(metrics(tr), metrics_from_vector(res.metrics[i]))
        assert np.array_equal(res.metrics[i], trace_metric_vector(tr), equal_nan=True), i
    assert window < res.rows[3] < stiff.n_steps  # diverged, after the window slid
    assert np.array_equal(res.traces[4], simulate(stiff, "direct").array, equal_nan=True)


def test_prepare_chunk_gives_prepares_arrays_run_by_run(scenario_factory, channels):
    link = channels["normal+gilbert"]
    const = scenario_factory(duration_s=0.4)
    rand = scenario_factory(duration_s=0.5, fwd=link, bwd=channels["exponential"])
    stiffer = scenario_factory(duration_s=0.4, walls=[cfg.Wall(stiffness_N_per_m=5e4)], k_pr_Ns_per_m=50.0)
    # drawn in the kernel: uniform + Bernoulli, and a seed-independent delay under Bernoulli loss
    drawn = scenario_factory(duration_s=0.45, fwd=channels["uniform+bernoulli"],
                             bwd=cfg.Link(delay=cfg.SinusoidalDelay(mean_s=0.1, amplitude_s=0.05, frequency_hz=1.0),
                                          loss=cfg.BernoulliLoss(probability=0.3)))
    spec = ChunkSpec(points=(const, rand, stiffer, drawn),
                     runs=((0, "wave", 3), (1, "proposed", 0), (1, "tdpa", 5), (0, "direct", 9),
                           (1, "proposed", 5), (2, "power-pc", 4), (3, "proposed", 2), (3, "tdpa", 2**40 + 3)))
    inp = prepare_chunk(spec)
    ensure_schedules(inp)
    for i, (p, c, seed) in enumerate(spec.runs):
        ref = prepare(with_seed(spec.points[p], seed), c)
        j, n = inp.pidx[i], ref.n_steps
        o = inp.oidx[j]
        assert inp.controllers[i] == ref.controller.name and inp.n_steps[j] == n and inp.ring_n[j] == ref.ring_n
        assert np.array_equal(inp.params[j], ref.params)
        assert np.array_equal(inp.pcs[inp.groups[i]][j], ref.controller_params)
        for name in ("x_ref", "v_ref", "f_script"):
            assert np.array_equal(getattr(inp, name)[o, :n], getattr(ref, name))
        got = run_channel(inp, spec, i)
        for name, arr in zip(("held_fwd", "held_bwd", "delay_fwd", "delay_bwd"), got):
            assert np.array_equal(arr, getattr(ref, name), equal_nan=True), (i, name)
    # a deterministic channel is stored once per point, a random one once per seed, a drawn one not at all
    assert inp.cidx[0] == inp.cidx[3]
    assert inp.cidx[2] == inp.cidx[4] != inp.cidx[1]
    assert inp.cidx[6] == inp.cidx[7] == -1 and inp.held_fwd.shape[0] == 4
    # points that differ only outside the operator share the operator arrays
    assert inp.oidx[inp.pidx[0]] == inp.oidx[inp.pidx[5]] != inp.oidx[inp.pidx[1]]


def test_batch_with_channels_drawn_in_the_kernel_equals_single_runs(scenario_factory, channels):
    """The kernel's own channel draws (uniform / fixed delay, Bernoulli loss, seeds past 2^32) give
    simulate()'s traces and metrics."""
    fixed_lossy = cfg.Link(delay=cfg.ConstantDelay(value_s=0.04), loss=cfg.BernoulliLoss(probability=0.25))
    a = scenario_factory(duration_s=0.4, walls=[cfg.Wall(position_m=0.004)], fwd=channels["uniform+bernoulli"],
                         bwd=fixed_lossy)
    b = scenario_factory(duration_s=0.3, fwd=cfg.Link(delay=cfg.UniformDelay(low_s=0.01, high_s=0.2)),
                         bwd=channels["uniform+bernoulli"])
    b = b.model_copy(update={"channel": b.channel.model_copy(update={"max_delay_s": 0.12})})  # some dropped
    assert kernel_channel(a) is not None and kernel_channel(b) is not None
    scs = [with_seed(a, 3), with_seed(a, 2**33 + 1), with_seed(b, 0), with_seed(b, 12345)]
    ctrls = ["proposed", "tdpa", "wave", "proposed"]
    res = simulate_batch(scs, ctrls, keep=tuple(range(len(scs))))
    for i, (sc, c) in enumerate(zip(scs, ctrls)):
        tr = simulate(sc, c, engine="compiled")
        assert np.array_equal(res.traces[i], tr.array, equal_nan=True), i
        assert_metrics_equal(metrics(tr), metrics_from_vector(res.metrics[i]))


def test_channels_drawn_in_the_kernel_or_prepared_in_numpy_give_the_same_runs(channels):
    from conftest import make_scenario

    link = channels["uniform+bernoulli"]
    sc = make_scenario(duration_s=0.3, walls=[cfg.Wall(position_m=0.004)], fwd=link, bwd=link)
    runs = tuple((0, c, s) for c in ("proposed", "tdpa") for s in (0, 1, 2**35))
    drawn = run_chunk(ChunkSpec(points=(sc,), runs=runs, keep=(1, 5)))
    numpy_ = run_chunk(ChunkSpec(points=(sc,), runs=runs, keep=(1, 5), draw_in_kernel=False))
    assert np.array_equal(drawn.metrics, numpy_.metrics, equal_nan=True)
    assert np.array_equal(drawn.rows, numpy_.rows)
    for k in (1, 5):
        assert np.array_equal(drawn.traces[k], numpy_.traces[k], equal_nan=True)


_DELAY = st.one_of(
    st.tuples(st.floats(0.0, 0.2), st.floats(0.0, 0.3)).map(
        lambda lh: cfg.UniformDelay(low_s=min(lh), high_s=max(lh))),
    st.floats(0.0, 0.3).map(lambda v: cfg.ConstantDelay(value_s=v)),
    st.floats(0.0, 0.1).map(lambda a: cfg.SinusoidalDelay(mean_s=0.15, amplitude_s=a, frequency_hz=2.0)))
_LOSS = st.one_of(st.just(cfg.NoLoss()), st.floats(0.0, 1.0).map(lambda p: cfg.BernoulliLoss(probability=p)))


@settings(max_examples=40, deadline=None)
@given(_DELAY, _LOSS, _DELAY, _LOSS, st.integers(0, 2**63 - 1), st.sampled_from([0.001, 0.0005]),
       st.floats(0.05, 0.5))
def test_kernel_channel_draws_are_prepares_for_any_seed_and_link(df, lf, db, lb, seed, dt, max_delay):
    from conftest import make_scenario

    sc = make_scenario(duration_s=0.05, fwd=cfg.Link(delay=df, loss=lf), bwd=cfg.Link(delay=db, loss=lb), seed=seed)
    sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(update={"dt_s": dt}),
                               "channel": sc.channel.model_copy(update={"max_delay_s": max_delay})})
    if kernel_channel(sc) is None:  # nothing random: a deterministic channel is shared per point instead
        assert isinstance(lf, cfg.NoLoss) and isinstance(lb, cfg.NoLoss)
        return
    ref = prepare(sc, "proposed")
    got = kernel_run_channel(sc, seed, ref.ring_n, ref.n_steps)
    for name, arr in zip(("held_fwd", "held_bwd", "delay_fwd", "delay_bwd"), got):
        assert np.array_equal(arr, getattr(ref, name), equal_nan=True), name


@settings(max_examples=60, deadline=None)
@given(st.lists(st.one_of(st.floats(0.0, 0.05), st.just(math.nan), st.floats(0.05, 1e6)), min_size=1, max_size=300),
       st.sampled_from([0.001, 0.0005, 0.002]), st.integers(3, 60))
def test_compiled_held_sequence_equals_a_vectorised_oracle(delays, dt, ring_n):
    # the independent construction of tests/test_channel_held.py (arrival = k + max(1, ceil(d/dt)),
    # dropped when lost or when the hop count reaches ring_n - 1; held = running max)
    d = np.array(delays)
    assert np.array_equal(held_sequence(d, dt, ring_n), held_oracle(d, dt, ring_n))


def test_seeded_channel_matches_prepare_for_every_random_model(scenario_factory, channels):
    for name, link in channels.items():
        sc = scenario_factory(duration_s=0.3, fwd=link, bwd=link)
        for seed in (0, 11):
            ref = prepare(with_seed(sc, seed), "proposed")
            n = ref.n_steps
            hf, hb = np.empty(n, np.int64), np.empty(n, np.int64)
            df, db = np.empty(n), np.empty(n)
            seeded_channel(sc, seed, ref.ring_n, n, hf, hb, df, db)
            assert np.array_equal(hf, ref.held_fwd) and np.array_equal(hb, ref.held_bwd), name
            assert np.array_equal(df, ref.delay_fwd, equal_nan=True), name
            assert np.array_equal(db, ref.delay_bwd, equal_nan=True), name


def test_packets_beyond_max_delay_are_lost_in_the_batch_as_in_prepare(scenario_factory):
    link = cfg.Link(delay=cfg.ExponentialDelay(shift_s=0.02, scale_s=0.05, max_s=0.6))
    sc = scenario_factory(duration_s=0.4, fwd=link, bwd=link)
    sc = sc.model_copy(update={"channel": sc.channel.model_copy(update={"max_delay_s": 0.08})})
    ref = prepare(sc, "tdpa")
    assert np.isnan(ref.delay_fwd).any()  # some packets are dropped
    res = simulate_batch([sc], ["tdpa"], keep=(0,))
    assert np.array_equal(res.traces[0], simulate(sc, "tdpa").array, equal_nan=True)


def test_run_chunk_without_keep_returns_metrics_only(scenario_factory):
    sc = scenario_factory(duration_s=0.2)
    res = run_chunk(ChunkSpec(points=(sc,), runs=tuple((0, "proposed", s) for s in range(4))))
    assert res.traces == {} and res.metrics.shape == (4, len(METRIC_NAMES))
    assert res.steps == 4 * sc.n_steps


def test_compiled_single_loop_is_the_batch_loop(scenario_factory, channels):
    """run_loop_jit (engine/compiled.py) and the batch kernel inline the same run_loop."""
    sc = scenario_factory(duration_s=0.3, fwd=channels["sinusoidal"], bwd=channels["sinusoidal"])
    inp = prepare(sc, "power-pc")
    out = np.full((inp.n_steps, L.N_COLUMNS), np.nan)
    rows, div = run_loop_jit("power-pc")(inp.params, inp.controller_params, inp.x_ref, inp.v_ref, inp.f_script, inp.held_fwd,
                             inp.held_bwd, inp.delay_fwd, inp.delay_bwd, inp.ring_n, out)
    res = simulate_batch([sc], ["power-pc"], keep=(0,))
    assert np.array_equal(res.traces[0], out[:rows], equal_nan=True)


def test_python_control_benchmark_model_is_the_same_model(scenario_factory, channels, monkeypatch):
    """benchmarks/pycontrol_model.py must mirror the loop, or its steps/s compares unlike things."""
    pytest.importorskip("control")
    from pathlib import Path

    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parent.parent / "benchmarks"))  # undone after the test
    import pycontrol_model

    from passivelink.engine.reference import simulate_arrays

    link = channels["uniform+bernoulli"]
    sc = scenario_factory(duration_s=0.15, walls=[cfg.Wall(position_m=0.0005)], fwd=link, bwd=link)
    inp = prepare(sc, "proposed")
    ref, _ = simulate_arrays(inp)
    assert pycontrol_model.check_against_reference(inp, ref)


def _mixed_chunk():
    """24 runs on threads: two controllers, different lengths, a random channel drawn in the kernel
    and one prepared in NumPy (its held sequences by fill_schedules), runs that diverge, two kept."""
    lossy = load_scenario("random-delay-loss", ["simulation.duration_s=0.4"])
    normal = lossy.with_({"channel.forward.delay": {"kind": "normal", "mean_s": 0.05, "std_s": 0.01}})
    stiff = load_scenario("stiff-wall-200ms", ["simulation.duration_s=12"])  # direct diverges on it
    points = (lossy, normal, stiff)
    runs = tuple((i % 3, ("proposed", "direct")[i % 2], 100 + i) for i in range(24))
    return ChunkSpec(points=points, runs=runs, keep=(4, 21))


def test_a_chunk_dealt_out_to_threads_equals_one_thread_and_single_runs():
    """run_inputs cuts each kernel's runs into ranges taken by numba.get_num_threads() threads
    (engine/threads.py): metrics, rows and kept traces do not depend on the threads, bit for bit,
    and are simulate()'s."""
    import numba

    from passivelink.engine import batch

    spec = _mixed_chunk()
    inp = prepare_chunk(spec)
    assert len(batch.split_ranges(inp.n_steps[inp.pidx], 2, batch.RANGE_STEPS)) > 2  # several ranges per thread
    assert (inp.cidx < 0).any() and inp.crow.shape[0] > 1  # drawn in the kernel, and rows for fill_schedules
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = batch.run_inputs(prepare_chunk(spec))
    finally:
        numba.set_num_threads(before)
    two = batch.run_inputs(inp)
    assert np.array_equal(one.metrics, two.metrics, equal_nan=True) and np.array_equal(one.rows, two.rows)
    assert set(two.traces) == {4, 21}
    for i in (4, 21):
        assert np.array_equal(one.traces[i], two.traces[i], equal_nan=True)
    for i in (0, 1, 2, 4, 21):
        p, c, seed = spec.runs[i]
        tr = simulate(with_seed(spec.points[p], seed), c)
        assert two.rows[i] == tr.array.shape[0]
        assert np.array_equal(two.metrics[i], trace_metric_vector(tr), equal_nan=True), i
        if i in two.traces:
            assert np.array_equal(two.traces[i], tr.array, equal_nan=True)
    assert any(metrics_from_vector(two.metrics[i])["diverged"] for i in range(2, 24, 3))


def test_ctrl_c_during_a_chunk_ends_it_with_no_thread_left_running(monkeypatch):
    """A real SIGINT while the threads run a chunk's kernel: run_inputs raises KeyboardInterrupt
    once every kernel call in flight has returned, no batch thread is left, and the same inputs
    then run whole to the uninterrupted result (nothing was left half-written in shared state)."""
    import os
    import signal
    import threading

    from passivelink.engine import batch

    spec = _mixed_chunk()
    expected = run_chunk(spec)
    real = batch.batch_kernel
    calls, interrupt_at = [], [0]

    def interrupting_kernel(*key):
        kernel = real(*key)

        def call(lo, hi, *args):
            calls.append((lo, hi))
            if len(calls) == interrupt_at[0]:
                os.kill(os.getpid(), signal.SIGINT)
            return kernel(lo, hi, *args)
        return call

    monkeypatch.setattr(batch, "batch_kernel", interrupting_kernel)
    inp = prepare_chunk(spec)
    batch.run_inputs(inp)  # counting the calls of a whole chunk
    whole = len(calls)
    calls.clear()
    interrupt_at[0] = 3
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            batch.run_inputs(inp)
    finally:
        signal.signal(signal.SIGINT, before)
    assert [t for t in threading.enumerate() if t.name.startswith("passivelink-batch")] == []
    assert 3 <= len(calls) < whole
    n_calls = len(calls)
    monkeypatch.setattr(batch, "batch_kernel", real)
    again = batch.run_inputs(inp)
    assert len(calls) == n_calls  # no call of the interrupted chunk ran on
    assert np.array_equal(again.metrics, expected.metrics, equal_nan=True)
    assert np.array_equal(again.rows, expected.rows)


def test_the_metric_columns_are_the_ones_the_metric_pass_reads():
    """analysis.metrics.METRIC_COLUMNS (what a run whose trace is not kept writes) names exactly the
    columns metric_columns, metric_rows and metric_finish index (their source, read as text)."""
    import inspect
    import re

    from passivelink.analysis import metrics as M

    src = "".join(inspect.getsource(f) for f in (M.metric_columns, M.metric_rows, M.metric_finish))
    read = {L.TRACE_COLUMNS[getattr(L, c)] for c in re.findall(r"\bL\.(C_\w+)", src)}
    assert read == set(M.METRIC_COLUMNS)


def test_the_metric_rows_variant_writes_the_metric_columns_only_and_the_same_values(scenario_factory, channels):
    """engine/period.py rows="metrics", interpreted: every column of METRIC_COLUMNS as the full loop
    writes it, every other column untouched -- for every architecture, in contact, on a lossy link."""
    from passivelink.analysis.metrics import METRIC_COLUMNS
    from passivelink.controllers import get_controller
    from passivelink.engine.loop import make_run_loop

    link = channels["uniform+bernoulli"]
    sc = scenario_factory(duration_s=0.25, walls=[cfg.Wall(position_m=0.004)], fwd=link, bwd=link, seed=11)
    for name in CONTROLLERS:
        inp = prepare(sc, name)
        ctrl = get_controller(name).for_mode(sc.passivity.mode)
        outs = {}
        for rows in ("full", "metrics"):
            out = np.full((inp.n_steps, len(inp.columns)), 123.0)
            n, _ = make_run_loop(ctrl, 1, rows)(inp.params, inp.controller_params, inp.x_ref, inp.v_ref,
                                                inp.f_script, inp.held_fwd, inp.held_bwd, inp.delay_fwd,
                                                inp.delay_bwd, inp.ring_n, out)
            outs[rows] = out[:n]
        for j, col in enumerate(inp.columns):
            if col in METRIC_COLUMNS:
                assert np.array_equal(outs["metrics"][:, j], outs["full"][:, j], equal_nan=True), (name, col)
            else:
                assert (outs["metrics"][:, j] == 123.0).all(), (name, col)


def test_runs_not_kept_give_the_metrics_of_kept_ones_for_every_architecture(scenario_factory, channels):
    """A 1-DOF run whose trace is not kept runs on the kernel of rows="metrics" (engine/batch.py);
    kept, on the full one: the same metric vector, and simulate()'s."""
    link = channels["uniform+bernoulli"]
    sc = scenario_factory(duration_s=0.6, walls=[cfg.Wall(position_m=0.004)], fwd=link, bwd=link, seed=3)
    names = list(CONTROLLERS)
    n = len(names)
    res = simulate_batch([sc] * (2 * n), names * 2, keep=tuple(range(n)))  # the first n kept
    assert set(res.traces) == set(range(n))
    for i, c in enumerate(names):
        assert np.array_equal(res.metrics[n + i], res.metrics[i], equal_nan=True), c
        assert np.array_equal(res.metrics[n + i], trace_metric_vector(simulate(sc, c)), equal_nan=True), c
