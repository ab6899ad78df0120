"""trace/arrow.py builds the arrays pyarrow.array would (type, values, nulls), without pandas."""

import numpy as np
import pyarrow as pa
from hypothesis import given
from hypothesis import strategies as st

from passivelink.trace.arrow import column_array, numeric_array, string_array

FLOATS = st.lists(st.one_of(st.floats(allow_nan=False), st.just(float("nan"))), max_size=70)


@given(FLOATS)
def test_float_columns_with_nan_as_null_or_kept(xs):
    v = np.array(xs, dtype=np.float64)
    assert numeric_array(pa, v, null=np.isnan(v)).equals(pa.array(v, from_pandas=True))
    assert numeric_array(pa, v).to_numpy(zero_copy_only=False).tobytes() == v.tobytes()  # NaN kept


@given(st.lists(st.integers(-2**63, 2**63 - 1), max_size=70), st.lists(st.booleans(), max_size=70))
def test_int_bool_and_masked_columns(ints, mask):
    v = np.array(ints, dtype=np.int64)
    m = np.resize(np.array(mask or [False], dtype=bool), v.shape[0])
    assert numeric_array(pa, v).equals(pa.array(v))
    assert numeric_array(pa, v, null=m).equals(pa.array(v, mask=m))
    b = np.array(mask, dtype=bool)
    assert numeric_array(pa, b).equals(pa.array(b))


@given(st.lists(st.text(), max_size=40))
def test_string_columns(xs):
    assert string_array(pa, xs).equals(pa.array(xs, type=pa.utf8()))
    assert column_array(pa, xs).equals(pa.array(xs, type=pa.utf8()))
