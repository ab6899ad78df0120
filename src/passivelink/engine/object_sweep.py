"""Sweep chunks whose runs have plant objects (a MuJoCo slave): the batch engine cannot call MuJoCo.

`run_chunk_objects(spec)` has the contract of engine/batch.run_chunk (a ChunkSpec in, a ChunkResult
out: the same metric vectors, rows and kept traces), but runs its runs one after another through
engine/simulate.simulate (the object path of engine/objects.py, the halves compiled), each with its
own plant (one MuJoCo model per run, built in the process that runs it). sweep/runner hands such
chunks to a process pool, or to Dask workers, instead of the batch kernel.
"""

from __future__ import annotations

import numpy as np

from ..analysis.metrics import N_METRICS, N_NDOF_METRICS, trace_metric_vector, trace_ndof_metric_vector
from .batch import ChunkResult, ChunkSpec
from .simulate import simulate


def run_chunk_objects(spec: ChunkSpec) -> ChunkResult:
    n = len(spec.runs)
    # the metric vector of the batch engine for these scenarios: 1-DOF, or n-DOF (sweep/runner does
    # not mix the two in one sweep)
    ndof = any(sc.simulation.dof > 1 for sc in spec.points)
    metrics = np.full((n, N_NDOF_METRICS if ndof else N_METRICS), np.nan)
    rows = np.zeros(n, dtype=np.int64)
    kept: dict[int, np.ndarray] = {}
    for j, (p, controller, seed) in enumerate(spec.runs):
        sc = spec.points[p]
        sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(update={"seed": seed})})
        tr = simulate(sc, controller, engine="compiled")
        metrics[j] = trace_ndof_metric_vector(tr) if ndof else trace_metric_vector(tr)
        rows[j] = tr.array.shape[0]
        if j in spec.keep:
            kept[j] = tr.array.copy()
    return ChunkResult(metrics=metrics, rows=rows, traces=kept, steps=int(rows.sum()))
