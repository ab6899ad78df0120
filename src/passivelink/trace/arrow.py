"""NumPy and Python columns to Arrow arrays without importing pandas.

Every `pyarrow.array(...)` call asks pyarrow's pandas shim whether its input is a pandas object,
and that imports pandas (~0.25 s CPU and ~55 MB resident here) in a process that never uses it.
Building the arrays from their buffers gives the same arrays (same type, values and nulls), so the
same Parquet and CSV files, without that import.

Caller imports pyarrow (lazily, as the trace and sweep writers do) and passes it in.
"""

from __future__ import annotations

import numpy as np


def _validity(pa, valid: np.ndarray | None):
    """(validity buffer or None, null count) for a boolean 'value present' mask."""
    if valid is None or bool(valid.all()):
        return None, 0
    return pa.py_buffer(np.packbits(valid, bitorder="little")), int((~valid).sum())


def numeric_array(pa, values: np.ndarray, null: np.ndarray | None = None):
    """float64 / int64 / bool column; `null` marks entries stored as null (NaN otherwise kept)."""
    values = np.ascontiguousarray(values)
    n = values.shape[0]
    validity, nulls = _validity(pa, None if null is None else ~np.asarray(null, dtype=bool))
    if values.dtype == np.bool_:
        data = pa.py_buffer(np.packbits(values, bitorder="little"))
        return pa.Array.from_buffers(pa.bool_(), n, [validity, data], null_count=nulls)
    kinds = {np.dtype(np.float64): pa.float64(), np.dtype(np.int64): pa.int64()}
    if values.dtype not in kinds:
        raise TypeError(f"numeric_array: dtype {values.dtype} (float64, int64 or bool)")
    return pa.Array.from_buffers(kinds[values.dtype], n, [validity, pa.py_buffer(values)], null_count=nulls)


def string_array(pa, values: list[str]):
    """utf8 column of Python strings (no nulls)."""
    encoded = [v.encode() for v in values]
    offsets = np.zeros(len(encoded) + 1, dtype=np.int32)
    np.cumsum([len(b) for b in encoded], out=offsets[1:])
    return pa.Array.from_buffers(pa.utf8(), len(encoded), [None, pa.py_buffer(offsets),
                                                           pa.py_buffer(b"".join(encoded))])


def column_array(pa, values):
    """A results-table column: NumPy numbers/bools as numeric_array, lists of str/bool/float."""
    if isinstance(values, np.ndarray):
        return numeric_array(pa, values)
    if all(isinstance(v, str) for v in values):
        return string_array(pa, values)
    if all(isinstance(v, bool) for v in values):
        return numeric_array(pa, np.array(values, dtype=bool))
    if all(isinstance(v, float) for v in values):
        return numeric_array(pa, np.array(values, dtype=np.float64))
    raise TypeError("column_array: a column of str, bool or float values")
