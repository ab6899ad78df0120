"""Integrity of trace.parquet: page checksums (CRC-32 of every page) plus a sha256 of the footer's facts.

A single flipped bit anywhere in a trace file must either read back identical (the bit was in
bytes the reader does not use, e.g. column statistics) or be a clean TraceError -- never different
numbers, a different scenario, or another exception.
"""

import random

import numpy as np
import pytest

from passivelink.cli.main import main
from passivelink.engine.simulate import simulate
from passivelink.scenario.loader import load_scenario
from passivelink.trace.trace import TraceError, read_trace

N_FLIPS = 200


@pytest.fixture(scope="module")
def trace_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("integrity")
    tr = simulate(load_scenario("wall-contact", ["simulation.duration_s=0.5"]))
    return tr.to_parquet(d / "trace.parquet")


def _same(a, b) -> bool:
    return (a.columns == b.columns and a.array.shape == b.array.shape
            and np.array_equal(a.array, b.array, equal_nan=True) and a.meta() == b.meta())


def test_single_bit_flips_read_back_identical_or_fail_cleanly(trace_file, tmp_path):
    ref = read_trace(trace_file)
    raw = trace_file.read_bytes()
    rng = random.Random(0)
    outcome = {"identical": 0, "error": 0}
    different = []
    for _ in range(N_FLIPS):
        pos, bit = rng.randrange(len(raw)), rng.randrange(8)
        flipped = bytearray(raw)
        flipped[pos] ^= 1 << bit
        p = tmp_path / "flipped.parquet"
        p.write_bytes(bytes(flipped))
        try:
            tr = read_trace(p)
        except TraceError as exc:
            assert len(str(exc).splitlines()) == 1
            outcome["error"] += 1
            continue
        if _same(tr, ref):
            outcome["identical"] += 1
        else:
            different.append((pos, bit))
    print(f"\n{N_FLIPS} single-bit flips of a {len(raw)}-byte trace.parquet: {outcome}, different {len(different)}")
    assert different == []
    assert outcome["error"] > N_FLIPS // 3  # most bytes of the file are covered by a checksum


def test_a_flip_in_the_numbers_is_caught_by_the_page_checksum(trace_file, tmp_path):
    import pyarrow.parquet as pq

    rg = pq.ParquetFile(trace_file).metadata.row_group(0)
    # the float column with the most bytes: its numbers vary (a constant one compresses to a few
    # copy instructions, which a flip breaks rather than changes)
    i = max(range(rg.num_columns), key=lambda c: rg.column(c).total_compressed_size)
    col = rg.column(i)
    start = col.data_page_offset
    clean = pq.read_table(trace_file).column(i).to_numpy()
    raw0 = trace_file.read_bytes()
    p = tmp_path / "flipped.parquet"
    # a flip inside the page body (past its header) that a reader without verification takes for
    # other numbers (some flips break the compressed stream instead: those fail either way)
    for back in range(5, col.total_compressed_size // 2):
        raw = bytearray(raw0)
        raw[start + col.total_compressed_size - back] ^= 0x01
        p.write_bytes(bytes(raw))
        try:
            wrong = pq.read_table(p, page_checksum_verification=False).column(i).to_numpy()
        except OSError:
            continue
        if not np.array_equal(wrong, clean, equal_nan=True):
            break
    else:
        pytest.fail("no flip in the page body reads back as other numbers")
    with pytest.raises(TraceError, match="cannot read as Parquet"):
        read_trace(p)


def test_a_corrupt_trace_is_a_one_line_error_of_export(trace_file, tmp_path, capsys):
    import pyarrow.parquet as pq

    # a flip inside a data page of column 2 (some bytes, e.g. page statistics, are not covered by
    # any checksum and read back identical: tests/test_parquet_integrity counts those above)
    col = pq.ParquetFile(trace_file).metadata.row_group(0).column(2)
    raw = bytearray(trace_file.read_bytes())
    raw[col.data_page_offset + col.total_compressed_size // 2] ^= 0x04
    p = tmp_path / "corrupt.parquet"
    p.write_bytes(bytes(raw))
    with pytest.raises(SystemExit) as exc:
        main(["export", str(p), "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and len(err.splitlines()) == 1 and err.startswith("error: ")
    assert not (tmp_path / "x").exists()
