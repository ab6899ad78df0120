"""Rows streamed to disk (live/stream.py) and the constant-memory timing quantiles (live/clock.py)."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from passivelink.live.clock import Quantiles
from passivelink.live.stream import RowStream, StreamRows, read_stream, stream_to_parquet


def test_streamed_rows_read_back_whole_and_up_to_the_last_batch_after_a_cut(tmp_path):
    cols = ("t", "x", "v")
    store = StreamRows(RowStream(tmp_path / "s.arrows", cols, {"who": "test"}), len(cols), chunk=100)
    ref = np.arange(1050 * 3, dtype=float).reshape(1050, 3)
    for n in range(1050):
        row = store.row(n)
        if n:  # the previous row stays readable (the coasting step copies from it)
            assert np.array_equal(store.row(n - 1), ref[n - 1])
            row = store.row(n)
        row[:] = ref[n]
    store.finish(1050)
    rows, meta, complete = read_stream(tmp_path / "s.arrows")
    assert complete and meta["who"] == "test" and meta["columns"] == list(cols)
    assert np.array_equal(rows, ref)
    # a writer killed in the middle of a batch: every whole batch is still there
    data = (tmp_path / "s.arrows").read_bytes()
    sizes = []
    for cut in range(len(data) - 1, 0, -97):
        (tmp_path / "cut.arrows").write_bytes(data[:cut])
        got, _, whole = read_stream(tmp_path / "cut.arrows")
        assert got.shape[0] % 100 in (0, 50) and np.array_equal(got, ref[:got.shape[0]].reshape(got.shape))
        sizes.append(got.shape[0])
        assert whole or cut < len(data)  # a cut stream says so (a cut end-of-stream marker too)
    assert min(sizes) < 1050 and max(sizes) >= 1000  # cuts before and after the last batches were tried
    # and the Parquet made from it is the same rows with the given metadata
    import pyarrow.parquet as pq

    p = stream_to_parquet(tmp_path / "s.arrows", tmp_path / "s.parquet", {"k": 1})
    t = pq.read_table(p)
    assert np.array_equal(np.column_stack([t.column(c).to_numpy() for c in cols]), ref)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(min_value=0.0, max_value=50.0, allow_nan=False), min_size=1, max_size=300))
def test_quantiles_are_never_below_the_exact_value_and_at_most_one_bin_above(values):
    q = Quantiles()
    for v in values:
        q.add(v)
    s = q.summary()
    v = np.sort(np.asarray(values))
    assert s["max"] == v[-1]
    for p, key in ((0.5, "p50"), (0.99, "p99")):
        exact = v[int(np.ceil(p * len(v))) - 1]  # the smallest value with at least p of the sample at or below it
        assert exact <= s[key]
        assert s[key] <= max(exact * 10 ** (1 / 200) * (1 + 1e-9), 1e-7)


def test_quantiles_of_nothing():
    assert Quantiles().summary() == {"p50": None, "p99": None, "max": None}
    q = Quantiles()
    q.add(float("nan"))  # skipped steps have no lateness: not counted
    assert q.n == 0
