"""Sweep results streamed to disk chunk by chunk (issue 14): the same files as the in-memory table,
in run order whatever order the chunks finish in, and memory that does not grow with the runs."""

import json
import tracemalloc

import numpy as np
import pyarrow.parquet as pq

from passivelink.analysis.metrics import N_METRICS
from passivelink.core.io import read_parquet
from passivelink.scenario.loader import load_raw
from passivelink.sweep.grid import parse_grids
from passivelink.sweep.plots import cell_values, seeds_note
from passivelink.sweep.results import ResultsWriter, summary, write_results
from passivelink.sweep.runner import RunOrder, plan_sweep, run_sweep


def _raw(duration=0.05):
    raw = load_raw("random-delay-loss")
    raw["simulation"]["duration_s"] = duration
    return raw


def _plan(seeds=3):
    return plan_sweep(_raw(), parse_grids(["channel.forward.loss.probability=0,0.2", "gains.k_pr_Ns_per_m=20,40"]),
                      ["tdpa", "proposed"], seeds)


def _same_files(a, b):
    ta, tb = read_parquet(a / "results.parquet"), read_parquet(b / "results.parquet")
    assert ta.schema == tb.schema
    assert ta.equals(tb)
    assert (a / "results.csv").read_bytes() == (b / "results.csv").read_bytes()


def test_run_order_is_the_nested_loops_it_replaces():
    ro = RunOrder(["a", "b"], [5, 1, 9], 4)
    listed = [(p, c, base + s) for c in ("a", "b") for p, base in enumerate((5, 1, 9)) for s in range(4)]
    assert list(ro) == listed and len(ro) == len(listed)
    assert [ro[i] for i in range(len(ro))] == listed and ro[-1] == listed[-1]
    assert ro[3:17] == listed[3:17] and ro[::5] == listed[::5]
    assert list(ro.controller_index(np.arange(len(ro)))) == [["a", "b"].index(c) for _, c, _ in listed]


def test_streamed_files_equal_the_in_memory_table_and_summary(tmp_path):
    plan = _plan()
    mem = run_sweep(plan, chunk_runs=5)
    write_results(mem, tmp_path / "mem")
    with ResultsWriter(plan, tmp_path / "st") as w:
        st = run_sweep(plan, chunk_runs=5, sink=w)
        w.close(st)
    write_results(st, tmp_path / "st")
    assert st.streamed and st.metrics is None and st.steps == int(mem.rows.sum())
    _same_files(tmp_path / "mem", tmp_path / "st")
    # the 5 chunks' rows gathered into one row group (ResultsWriter's ROW_GROUP_ROWS)
    assert pq.ParquetFile(tmp_path / "st" / "results.parquet").metadata.num_row_groups == 1
    sm = json.loads((tmp_path / "mem" / "summary.json").read_text())
    ss = json.loads((tmp_path / "st" / "summary.json").read_text())
    sm.pop("wall_s"), ss.pop("wall_s")
    assert sm == ss
    # the figures' aggregates read the same numbers back from the file
    for metric, how in (("diverged", "fraction"), ("rms_position_error_m", "median")):
        assert np.array_equal(cell_values(mem, "proposed", metric, how), cell_values(st, "proposed", metric, how),
                              equal_nan=True)
    assert seeds_note(mem) == seeds_note(st)
    assert not list((tmp_path / "st").glob(".*partial"))  # no temporary file left


def test_row_groups_gather_chunks_so_their_count_does_not_follow_the_chunks(tmp_path):
    # The writer holds every row group's metadata until close (and a reader parses all of it): a
    # row group per chunk grew a 100,000-run sweep's memory by tens of MB. Rows of consecutive
    # chunks fill row groups of at least row_group_rows; the table is the same.
    plan = _plan(seeds=4)  # 32 runs
    mem = run_sweep(plan, chunk_runs=3)
    write_results(mem, tmp_path / "mem")
    for group, chunk, sizes in ((7, 3, [9, 9, 9, 5]), (5, 5, [5] * 6 + [2]), (1000, 1, [32])):
        out = tmp_path / f"g{group}-{chunk}"
        with ResultsWriter(plan, out, row_group_rows=group) as w:
            st = run_sweep(plan, chunk_runs=chunk, sink=w)
            w.close(st)
        write_results(st, out)
        meta = pq.ParquetFile(out / "results.parquet").metadata
        assert [meta.row_group(k).num_rows for k in range(meta.num_row_groups)] == sizes
        _same_files(tmp_path / "mem", out)
        assert json.loads((out / "summary.json").read_text())["controllers"] == \
            json.loads((tmp_path / "mem" / "summary.json").read_text())["controllers"]


def test_chunks_finishing_out_of_order_are_written_in_run_order(tmp_path):
    plan = _plan(seeds=2)
    mem = run_sweep(plan, chunk_runs=4)
    write_results(mem, tmp_path / "mem")
    bounds = [(a, min(a + 3, plan.n_runs)) for a in range(0, plan.n_runs, 3)]
    with ResultsWriter(plan, tmp_path / "st") as w:
        for a, b in reversed(bounds):  # as a Dask cluster may return them
            w.add(a, b, mem.metrics[a:b], mem.rows[a:b])
        w.close()
    _same_files(tmp_path / "mem", tmp_path / "st")


def test_an_interrupted_sweep_keeps_its_finished_chunks_around_a_gap(tmp_path):
    plan = _plan(seeds=2)
    full = run_sweep(plan, chunk_runs=4)
    with ResultsWriter(plan, tmp_path) as w:
        w.add(8, 12, full.metrics[8:12], full.rows[8:12])  # chunk 4..8 never finished
        w.add(0, 4, full.metrics[0:4], full.rows[0:4])
        w.close()
    t = read_parquet(tmp_path / "results.parquet").to_pylist()
    assert [r["run"] for r in t] == [0, 1, 2, 3, 8, 9, 10, 11]
    assert len((tmp_path / "results.csv").read_text().splitlines()) == 9


def test_no_finished_run_gives_the_header_only_and_an_error_leaves_no_file(tmp_path):
    plan = _plan(seeds=1)
    with ResultsWriter(plan, tmp_path / "empty") as w:
        w.close()
    assert read_parquet(tmp_path / "empty" / "results.parquet").num_rows == 0
    assert (tmp_path / "empty" / "results.csv").read_text().count("\n") == 1
    try:
        with ResultsWriter(plan, tmp_path / "failed") as w:
            w.add(0, 1, np.zeros((1, N_METRICS)), np.ones(1, dtype=np.int64))
            raise RuntimeError("the sweep failed")
    except RuntimeError:
        pass
    assert list((tmp_path / "failed").iterdir()) == []


def _sweep(plan, out, stream: bool):
    # chunks and row groups of the same size in both sweeps: what they hold is bounded by those
    # sizes (MAX_CHUNK_RUNS, ROW_GROUP_ROWS; see the test above), what is left is what grows per run
    if not stream:
        res = run_sweep(plan, chunk_runs=500)
    else:
        with ResultsWriter(plan, out, row_group_rows=1000) as w:
            res = run_sweep(plan, sink=w, chunk_runs=500)
            w.close(res)
    summary(res)


def _traced_peak(n_runs: int, out, stream: bool) -> int:
    """Peak bytes allocated through Python's and NumPy's allocators while a sweep of `n_runs`
    two-step runs runs and writes its results (the compiled kernel's own buffers are not traced:
    they do not depend on the number of runs)."""
    raw = _raw(duration=0.002)
    plan = plan_sweep(raw, [], ["direct"], n_runs)
    # the kernel, pyarrow's writers and readers loaded before tracing
    _sweep(plan_sweep(raw, [], ["direct"], 2), out / "warm", stream)
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        _sweep(plan, out / "sweep", stream)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_streamed_sweep_memory_does_not_grow_with_its_runs(tmp_path):
    small = _traced_peak(2_000, tmp_path / "s", stream=True)
    big = _traced_peak(20_000, tmp_path / "b", stream=True)
    # what is left per run: a done flag (1 B) and, while the summary reads one column back, 8 B
    # (measured: +0.02 MB for 18,000 more runs)
    assert big - small < 18_000 * 9 + 256_000, (small, big)
    # the check can fail: the in-memory table grows by N_METRICS doubles and a row count per run
    # (measured: +3.1 MB); half of that is the bound
    mem_small = _traced_peak(2_000, tmp_path, stream=False)
    mem_big = _traced_peak(20_000, tmp_path, stream=False)
    assert mem_big - mem_small > 18_000 * (N_METRICS + 1) * 8 / 2, (mem_small, mem_big)


def test_float_values_is_arrows_own_conversion_without_pandas():
    # float64 / int64 / bool columns with nulls, in several chunks, one of them a slice (an offset
    # into its buffers): the values pyarrow's cast + to_numpy give, null -> NaN
    import sys

    import pyarrow as pa

    from passivelink.sweep.results import float_values
    from passivelink.trace.arrow import numeric_array

    rng = np.random.default_rng(3)
    v = rng.normal(size=37)
    null = rng.random(37) < 0.3
    cols = [numeric_array(pa, v, null=null), numeric_array(pa, np.arange(37, dtype=np.int64) - 5, null=null),
            numeric_array(pa, v > 0), numeric_array(pa, v > 0, null=null)]
    for a in cols:
        chunked = pa.chunked_array([a.slice(3, 11), a.slice(0, 0), a.slice(14)])
        expected = np.array([np.nan if x is None else float(x) for x in chunked.to_pylist()])
        assert np.array_equal(float_values(chunked), expected, equal_nan=True)
        assert np.array_equal(float_values(a), np.array([np.nan if x is None else float(x) for x in a.to_pylist()]),
                              equal_nan=True)
    if "pandas" not in sys.modules:  # (another test may have imported it)
        float_values(cols[0])
        assert "pandas" not in sys.modules


def test_summary_is_the_statistics_of_each_controllers_rows(tmp_path):
    # one controller (summary skips the per-run index arrays) and two, in memory and streamed
    for controllers in (["proposed"], ["tdpa", "proposed"]):
        plan = plan_sweep(_raw(), parse_grids(["channel.forward.loss.probability=0,0.2"]), controllers, 3)
        mem = run_sweep(plan, chunk_runs=4)
        with ResultsWriter(plan, tmp_path / "-".join(controllers)) as w:
            st = run_sweep(plan, chunk_runs=4, sink=w)
            w.close(st)
        per_run = plan.controller_index(np.arange(plan.n_runs))
        for res in (mem, st):
            s = summary(res)
            for k, c in enumerate(controllers):
                rows = mem.metrics[per_run == k]
                e = s["controllers"][c]
                assert e["runs"] == rows.shape[0] == 6
                div = rows[:, plan.metric_names.index("diverged")] > 0.5
                assert e["diverged_fraction"] == float(div.mean())
                x = rows[:, plan.metric_names.index("rms_position_error_m")]
                assert e["rms_position_error_m"] == {"n": 6, "mean": float(np.mean(x)), "median": float(np.median(x)),
                                                     "p95": float(np.percentile(x, 95)), "min": float(x.min()),
                                                     "max": float(x.max())}
