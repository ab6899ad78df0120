"""trace.parquet's bytes from its parts, with no scenario model or controller imported.

Trace.to_parquet (trace/trace.py) computes the parts (Trace.parquet_parts: the column names, each
column's unit and description, the run facts as JSON) and writes them, with the numbers, here: a
process holding only the parts writes the same file without loading the pydantic scenario models
or the controller registry.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.io import footer_digest, write_parquet
from .arrow import numeric_array

META_KEY = b"passivelink"
DIGEST_KEY = b"passivelink.sha256"


def digest(meta: bytes, table) -> str:
    """sha256 of a trace file's metadata, column names and types, and row count (core/io.footer_digest)."""
    return footer_digest(meta, table.schema, table.num_rows)


def write_trace_parquet(path: str | Path, array: np.ndarray, columns, info: dict[str, tuple[str, str]],
                        meta: bytes) -> Path:
    """Write a trace as Parquet, atomically: `array`'s columns (float64) under `columns`, each with
    its (unit, description) from `info` as field metadata, and `meta` (the run facts, JSON) with its
    digest as schema metadata; returns the path."""
    # lazy: pyarrow (~0.1-0.3 s) is paid when a trace is written or read, not by every import
    # of this module (each simulation, each live node's start-up)
    import pyarrow as pa

    # each column's unit and description as Parquet field metadata (read by pyarrow, pandas, polars...);
    # arrays built from their buffers (trace/arrow.py: pa.array would import pandas, more than the
    # rest of `run`'s writing). float64, no nulls: NaN stays NaN.
    schema = pa.schema([pa.field(c, pa.float64(), metadata={b"unit": info[c][0].encode(),
                                                              b"description": info[c][1].encode()})
                        for c in columns])
    table = pa.table({c: numeric_array(pa, array[:, i].astype(np.float64)) for i, c in enumerate(columns)},
                     schema=schema)
    # page checksums (write_parquet) cover the numbers; this digest covers what the footer says
    # about them (the embedded scenario and facts, column names and types, the row count)
    table = table.replace_schema_metadata({META_KEY: meta, DIGEST_KEY: digest(meta, table).encode()})
    return write_parquet(path, table)  # read_trace verifies both
