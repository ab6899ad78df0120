"""The operator's inputs of a live master, computed a block of periods at a time.

The simulator takes (x_ref, v_ref, f_script) for every period of a run as three arrays
(engine/prepare.operator_inputs: 24 B a period, ~86 MB for an hour at 1 kHz, plus the temporaries
that make them). A live node runs for hours, so it computes them on demand, `block` periods at a
time, from the same functions on the same time samples t_k = k dt: every value is bit for bit the
one operator_inputs gives (tests/test_live_memory.py checks it for every kind of reference, across
block edges), and what the node holds is O(block), whatever the duration.

v_ref is operator_inputs' np.gradient(x_ref, dt): central differences inside, one-sided at the
run's two ends. A block is computed with one period of margin on each side, and np.gradient of
that stretch is sliced, so each value comes from the same two samples and the same operations as
in the whole-run array.
"""

from __future__ import annotations

import numpy as np

from ..blocks.operator import multisine_force
from ..engine.prepare import read_path_columns, read_reference_csv, reference_path, reference_trajectory
from ..plants.builtin import SimMasterPlant
from ..scenario import config as cfg

BLOCK_STEPS = 4096  # periods per block: 96 kB of inputs (+ the margin), ~4 s at 1 kHz


class OperatorFeed:
    """(f_script [N], x_ref [m], v_ref [m/s]) of period k, as operator_inputs(sc)[.][k]."""

    def __init__(self, sc: cfg.Scenario, block: int = BLOCK_STEPS):
        self.sc = sc
        self.dt = sc.simulation.dt_s
        self.n = sc.n_steps
        self.block = max(1, int(block))
        op = sc.operator
        self.hand = op.kind == "hand"
        # a CSV reference is read once (its size is the file's, not the run's)
        self._csv = read_reference_csv(op.reference.path) if self.hand and isinstance(op.reference, cfg.CsvReference) else None
        # a per-axis reference (sinusoids, waypoints, csv-path): x_ref and v_ref have dof columns
        self.path = self.hand and isinstance(op.reference, cfg.PATH_REFERENCES)
        nd = sc.simulation.dof
        self._path_cols = (read_path_columns(op.reference.path, nd)
                           if self.path and isinstance(op.reference, cfg.CsvPath) else None)
        self._lo = self._hi = 0
        self._f = self._x = self._v = np.zeros(0)

    def _x_ref(self, t: np.ndarray) -> np.ndarray:
        if self._csv is not None:  # reference_trajectory's CsvReference case, without re-reading the file
            return np.interp(t, *self._csv)
        return reference_trajectory(self.sc.operator.reference, t)

    def compute(self, lo: int, hi: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(f_script, x_ref, v_ref) of periods lo..hi-1 (0 <= lo < hi <= n)."""
        dt, n = self.dt, self.n
        k = np.arange(lo, hi)
        t = k * dt  # as operator_inputs: np.arange(n) * dt, element by element
        if self.path:  # engine/prepare.reference_path on the block's instants, with the same margin
            a, b = max(0, lo - 1), min(n, hi + 1)
            x_ext, v_ext = reference_path(self.sc, np.arange(a, b) * dt, self._path_cols)
            x_ref = x_ext[lo - a:lo - a + (hi - lo)].copy()
            v_ref = v_ext[lo - a:lo - a + (hi - lo)].copy()
        elif self.hand:
            a, b = max(0, lo - 1), min(n, hi + 1)  # one period of margin for the central difference
            x_ext = self._x_ref(np.arange(a, b) * dt)
            x_ref = x_ext[lo - a:lo - a + (hi - lo)].copy()
            v_ref = np.gradient(x_ext, dt)[lo - a:lo - a + (hi - lo)] if n > 1 else np.zeros(hi - lo)
        else:
            x_ref = np.zeros(hi - lo)
            v_ref = np.zeros(hi - lo)
        op = self.sc.operator
        f_script = np.zeros(hi - lo)
        for fs in op.forces:
            f_script[(t >= fs.start_s) & (t < fs.stop_s)] += fs.force_N
        ex = op.excitation
        if ex is not None:
            f_script += multisine_force(t, ex.rms_N, ex.f_min_hz, ex.f_max_hz, ex.period_s, ex.start_s)
        return f_script, x_ref, v_ref

    def at(self, k: int) -> tuple[float, float, float]:
        """(f_script, x_ref, v_ref) of period k; past the run's end, those of its last period (the
        operator holds still, as SimMasterPlant does)."""
        j = min(max(int(k), 0), self.n - 1)
        if not self._lo <= j < self._hi:
            lo = (j // self.block) * self.block
            self._lo, self._hi = lo, min(self.n, lo + self.block)
            self._f, self._x, self._v = self.compute(self._lo, self._hi)
        i = j - self._lo
        if self.path:  # x_ref, v_ref per axis (f_script stays along operator.direction)
            return float(self._f[i]), self._x[i], self._v[i]
        return float(self._f[i]), float(self._x[i]), float(self._v[i])

    def held_bytes(self) -> int:
        """Bytes of per-period arrays this feed holds (the current block)."""
        return self._f.nbytes + self._x.nbytes + self._v.nbytes


class FeedMasterPlant(SimMasterPlant):
    """The built-in simulated master device (SimMasterPlant), its operator's inputs from an
    OperatorFeed instead of whole-run arrays. On n axes the inputs are the 1-DOF ones along
    operator.direction, each value times the unit direction's component: the products
    engine/prepare.operator_inputs forms (np.outer), so bit for bit the same."""

    def __init__(self, p, feed: OperatorFeed):
        sc = feed.sc
        nd = sc.simulation.dof
        empty = np.zeros(nd)
        super().__init__(p, empty, empty, empty)
        self.feed = feed
        self._u = None if nd == 1 and sc.operator.direction is None else np.asarray(sc.operator.unit_direction(nd))

    def _inputs(self, k):
        if self._u is None:
            return self.feed.at(k)
        f, x, v = self.feed.at(k)
        u = self._u
        if self.feed.path:  # operator_inputs: a per-axis reference as it is, the forces along u
            return f * u, x, v
        return f * u, x * u, v * u
