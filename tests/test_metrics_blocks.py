"""The metrics folded block by block (what the batch kernel does while a run is simulated) are
metric_vector's on the whole trace, bit for bit.

The fold protocol is the kernel's (engine/batch.py, run_blocks_1dof): extend the contact count and
the f_e column over each new block, fold the rows whose look-ahead exists (hi = written - g - 3),
then fold the rest with the final row count and finish. Each call sees only a copy of the rows it
may read (a window starting at the row before the first unfolded one), so a read outside them
fails. Tolerance: none (the same IEEE operations in the same order).
"""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from passivelink.analysis.metrics import (MS_DONE, N_METRICS, metric_columns, metric_finish, metric_guard_rows,
                                          metric_rows, metric_state, metric_vector)
from passivelink.controllers.base import PASSIVITY_CODES
from passivelink.core import layout as L

DT = 1e-3


def folded(tr, blocks, diverged, check, conf):
    """metric_vector's result assembled block by block, each call reading only a window of rows."""
    thr, guard_s = conf[0], conf[1]
    n = tr.shape[0]
    g = metric_guard_rows(guard_s, DT)
    contact = np.empty(n + 1, dtype=np.int64)
    fe = np.empty(n)
    state = metric_state()
    written = 0
    for b in blocks:
        if written >= n:
            break
        hi = min(n, written + b)
        metric_columns(tr[written:hi].copy(), written, written, hi, contact, fe, thr)
        written = hi
        if written < n:
            first = max(int(state[MS_DONE]) - 1, 0)
            metric_rows(state, tr[first:written].copy(), first, written - g - 3, written, False, contact, fe, check,
                        DT, *conf)
    if written < n:  # blocks shorter than the trace: the rest in one
        metric_columns(tr[written:].copy(), written, written, n, contact, fe, thr)
    first = max(int(state[MS_DONE]) - 1, 0)
    window = tr[first:].copy()
    metric_rows(state, window, first, n, n, True, contact, fe, check, DT, *conf)
    out = np.empty(N_METRICS)
    metric_finish(state, window, first, n, diverged, check, DT, out)
    return out


def trace_rows(rng, n, ages):
    """n rows of random signals with contact spells, and force-packet ages drawn from `ages` [periods]
    (NaN: no packet yet; negative: a packet stamped ahead, as a clock offset's uncertainty gives)."""
    tr = np.full((n, L.N_COLUMNS), np.nan)
    tr[:, L.C_T] = np.arange(n) * DT
    for c in (L.C_XM, L.C_XS, L.C_FH, L.C_FFB, L.C_FS, L.C_EM, L.C_ES, L.C_PM, L.C_PS, L.C_P_CH_M, L.C_P_CH_S,
              L.C_EBACT):
        tr[:, c] = rng.normal(0.0, 1.0, n)
    spells = rng.random(n) < 0.02
    tr[:, L.C_FE] = np.where(np.cumsum(spells) % 2 == 1, rng.normal(0.0, 2.0, n), 0.0)
    tr[:, L.C_T2] = rng.choice(np.asarray(ages, dtype=float), n) * DT
    return tr


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 400), seed=st.integers(0, 2**32 - 1),
       blocks=st.lists(st.integers(1, 90), min_size=1, max_size=30),
       guard_s=st.sampled_from([0.0, 0.004, 0.03]), check=st.sampled_from(sorted(PASSIVITY_CODES.values())),
       diverged=st.booleans(),
       ages=st.sampled_from([[math.nan, 0, 3, 17.4], [math.nan, -2, 0, 5, 60], [-9, -1, 250], [2]]))
def test_block_by_block_metrics_are_the_whole_trace_metrics(n, seed, blocks, guard_s, check, diverged, ages):
    rng = np.random.default_rng(seed)
    tr = trace_rows(rng, n, ages)
    conf = (0.5, guard_s, 0.3, 0.3, 0.8, 50.0)  # contact, guard, energy eps, power eps, chatter, hf cutoff
    whole = metric_vector(tr, diverged, check, DT, *conf)
    assert np.array_equal(folded(tr, blocks, diverged, check, conf), whole, equal_nan=True)


def test_a_row_waits_for_the_send_row_of_its_packet():
    """A negative age points at a row not yet written: the fold stops there and resumes later."""
    tr = trace_rows(np.random.default_rng(1), 200, [0])
    tr[:, L.C_FE] = 1.0  # all contact: every aligned row counts in force_tracking_rmse_N
    tr[40, L.C_T2] = -100 * DT  # row 40 compares with f_e of row 140
    conf = (0.5, 0.0, 0.3, 0.3, 0.8, 50.0)
    contact = np.empty(201, dtype=np.int64)
    fe = np.empty(200)
    state = metric_state()
    metric_columns(tr[:100], 0, 0, 100, contact, fe, conf[0])
    metric_rows(state, tr[:100], 0, 100 - 3, 100, False, contact, fe, PASSIVITY_CODES["energy"], DT, *conf)
    assert state[MS_DONE] == 40
    whole = metric_vector(tr, False, PASSIVITY_CODES["energy"], DT, *conf)
    assert np.array_equal(folded(tr, [100, 100], False, PASSIVITY_CODES["energy"], conf), whole, equal_nan=True)
