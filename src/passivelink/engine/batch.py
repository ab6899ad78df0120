"""Compiled batch engine: many runs across cores, metrics computed in place, traces not kept.

`batch_kernel(controller, nd, mode)` is a serial `njit(cache=True, nogil=True)` function of a range
of runs, one per controller, number of axes and passivity mode (the runs of a chunk are grouped by
that key). `run_inputs` calls it on numba.get_num_threads() threads, each taking the next range of
about RANGE_STEPS steps when it is free, the GIL released (engine/threads.py: dynamic scheduling,
at most NUMBA_NUM_THREADS calls computing at once in the process, Ctrl-C joins the threads), not
through Numba's parfors, whose second typing and lowering of the loop body was most of the
kernel's compile time.

Each run calls the very same loop (engine/loop.py, the controller's period of engine/period.py) as
the reference engine -- `make_run_loop(controller, nd)` (the function engine/compiled.run_loop_jit
compiles for single runs) inlined into the kernel -- and the metrics of `metrics(trace)`: on one
axis the incremental pass of `analysis.metrics.metric_vector` (metric_columns, metric_rows,
metric_finish), folded block by block while the run is simulated (`run_blocks_1dof`: BLOCK_ROWS
periods at a time into a window of rows that stays in cache, instead of a second pass over a
whole trace that does not; a run whose trace is not kept writes only the columns that pass reads,
the loop's rows="metrics" variant, a kernel of its own), `ndof_metric_vector` over the whole trace on nd > 1 axes (the n-DOF
metric vector, NDOF_METRIC_NAMES: the 1-DOF names on norms, then the n-DOF-only ones) -- so there
is no second copy of the maths.

Memory stays bounded: a run's buffers (the 1-DOF window of rows, or an n-DOF run's trace of
n_steps x columns, and its contact count and f_e column) live only while the run does (at most
one set per thread); only the metric vector of a run is kept, plus the full trace of the few runs
asked for (`keep`), written in place. Inputs are shared where runs share them: the parameter vector and operator
arrays once per scenario ("point"), the channel arrays once per point of a deterministic channel.
A random channel is drawn inside the kernel, run by run, from the run's seed (channel/batch.py:
the same generators and draws as channel/models, compiled) where its models allow, else its
arrays are prepared once per distinct (point, seed) in NumPy. So the per-run work in Python is a
few list entries, and a chunk's memory does not grow with its random channels.

A chunk of runs is described by plain picklable data (`ChunkSpec`), prepared into arrays
(`prepare_chunk`), and run (`run_chunk`); the local sweep runner and a Dask worker call the same
functions, which is why their results are identical.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numba
import numpy as np
from numba import njit

from ..analysis.metrics import (MS_DONE, N_METRICS, N_NDOF_METRICS, column_map, compiled_ndof_metric_vector,
                                metric_columns, metric_finish, metric_guard_rows, metric_rows, metric_state,
                                metric_vector, wall_geometry)
from ..channel.batch import (CH_DELAY_KIND, CH_WIDTH, DELAY_FIXED, RNG_LINKS, RNG_WORK, SEED_WORDS_MAX,
                             channel_is_random, empty_rows, fill_schedules, fixed_rows, kernel_channel, kernel_run_channel,
                             kernel_seed_ok, sample_run_channel, seeded_delays)
from ..channel.schedule import ring_size
from ..controllers import get_controller, pack_controller_params
from ..core import layout as L
from ..core.jit import jitable_alloc, specialise
from ..core.jitcache import configure_cache
from ..scenario.config import Scenario
from .loop import make_run_loop, run_loop_parts
from .period import rows_tag
from .prepare import operator_inputs, pack_params
from .threads import run_ranges, split_ranges

configure_cache()
metric_vector_jit = njit(cache=True, nogil=True)(metric_vector)
ndof_metric_vector_jit = compiled_ndof_metric_vector()  # the one dispatcher of analysis.metrics

# A kernel call runs a range of about RANGE_STEPS control steps (engine/threads.split_ranges):
# ~4 ms of a 1-DOF run on one core (7 M steps per CPU-s at load 4), against ~2.3 us of CPU for the
# dispatcher's call with its 28 arguments and a few us of taking the range (measured: < 0.2 %),
# and small enough that a chunk's ranges balance the threads (at least 4 per thread). For
# fill_schedules, whose steps cost a few ns, SCHEDULE_RANGE_STEPS.
RANGE_STEPS = 32_000
SCHEDULE_RANGE_STEPS = 1_000_000

N_MCONF = 6  # contact_threshold_N, free_motion_guard_s, energy_eps_J, power_eps_W, chatter_threshold_N, hf_cutoff_hz

# A 1-DOF run whose trace is not kept is simulated BLOCK_ROWS periods at a time into a window of
# rows that stays in the core's cache, and each block's rows are folded into the metrics
# (analysis/metrics.metric_rows) while they are still there: a second pass over a whole 20 s trace
# (20,000 rows x 36 columns, 5.8 MB) read it back from far memory. The window holds WINDOW_ROWS
# rows beyond what the metrics still look at (the free-motion guard's rows and two more); when it
# is full, those rows move to its start.
BLOCK_ROWS = 256
WINDOW_ROWS = 2048


_KERNELS: dict[tuple[tuple[str, int, str], str], object] = {}
_BUILD = threading.Lock()


def kernel_key(controller: str, nd: int = 1, mode: str = "per-axis") -> tuple[str, int, str]:
    """(controller, axes, its variant's axes mode): the runs one kernel launch takes. The mode is
    the variant's (Controller.for_mode): a controller without a vector variant runs its per-axis
    halves in either passivity.mode, as engine/compiled.run_loop_jit."""
    return controller, nd, get_controller(controller).for_mode(mode).axes


def batch_kernel(controller: str, nd: int = 1, mode: str = "per-axis", rows: str = "full"):
    """The kernel of one controller on devices of nd axes in one passivity.mode (built once per
    process, also when threads -- a Dask worker's -- ask at once; compiled on its first call, cached
    on disk): kernel(lo, hi, ...) runs the runs of [lo, hi). On one axis in per-axis mode it is the
    1-DOF kernel (metrics: metric_vector); above, its metrics are ndof_metric_vector's.

    rows="metrics" (1-DOF only): its periods write only the columns of the metric pass
    (engine/period.ROWS), so it takes no run whose trace is kept; run_inputs gives those to the
    "full" kernel (compiled only if a chunk keeps a trace)."""
    key = kernel_key(controller, nd, mode)
    if (key, rows) not in _KERNELS:
        with _BUILD:
            if (key, rows) not in _KERNELS:
                _KERNELS[(key, rows)] = _make_kernel(controller, nd, key, rows)
    return _KERNELS[(key, rows)]


def _make_kernel(controller: str, nd: int, key: tuple[str, int, str], rows: str):
    ctrl = get_controller(controller).for_mode(key[2])
    # The plain loop (register_jitable), not its dispatcher run_loop_jit(controller): Numba keys a
    # cached closure by the pickled values of its free variables, and a dispatcher pickles with a
    # per-process id, so a kernel closing over one missed the on-disk cache in every new process
    # (one more index entry and a full compile, tens of seconds, per sweep process).
    loop = make_run_loop(ctrl, nd)
    check = ctrl.passivity_code
    columns = ctrl.columns_for(nd)
    width = len(columns)
    run_metrics = run_metrics_1dof if nd == 1 else run_metrics_ndof
    cols = column_map(columns) if nd > 1 else np.zeros((1, 2), dtype=np.int64)  # ndof_metric_vector's column map
    tag = rows_tag(ctrl, nd, rows)
    new_run, run_block = run_loop_parts(ctrl, nd, rows)
    full_rows = rows == "full"  # the rows record the packets' delays (a drawn channel stores them)

    @jitable_alloc
    @specialise(tag)
    def run_blocks_1dof(pr, pc, x_ref, v_ref, f_script, hf, hb, df, db, ring_n, n, mc, k, m_out, traces_out, walls_p):
        """One 1-DOF run, block by block, its metrics folded in as it goes (the module's BLOCK_ROWS):
        the rows and metric vector (into m_out) of loop() and metric_vector() on the whole trace,
        the same doubles. Kept (k >= 0): its trace is written to traces_out[k] as it is made."""
        dt = pr[L.P_DT]
        thr = mc[0]
        g = metric_guard_rows(mc[1], dt)
        if k >= 0:
            buf = traces_out[k]
        else:
            buf = np.empty((min(n, g + 8 + 2 * BLOCK_ROWS + WINDOW_ROWS), width))
        contact = np.empty(n + 1, dtype=np.int64)
        fe = np.empty(n)
        st = metric_state()
        run = new_run(pr, ring_n)
        written = 0
        off = 0  # buf[r] is row off + r
        diverged = False
        while written < n:
            n1 = min(n, written + BLOCK_ROWS)
            if n1 - off > buf.shape[0]:
                # the rows the metrics still read (from the row before the first unfolded one) to the
                # window's start; a bigger window if they and a block do not fit
                first = max(int(st[MS_DONE]) - 1, 0)
                # (row by row: an array slice assignment compiles Numba's shape-error formatting,
                # ~100 more functions and seconds of compile per kernel)
                dst = buf
                if written - first + BLOCK_ROWS > buf.shape[0]:
                    dst = np.empty((2 * (written - first + BLOCK_ROWS), width))
                for r in range(written - first):
                    for c in range(width):
                        dst[r, c] = buf[first - off + r, c]
                buf = dst
                off = first
            rows, bad = run_block(written, n1, off, run, pr, pc, x_ref, v_ref, f_script, hf, hb, df, db, buf)
            metric_columns(buf, off, written, rows, contact, fe, thr)
            written = rows
            if bad:
                diverged = True
                break
            if written < n:
                metric_rows(st, buf, off, written - g - 3, written, False, contact, fe, check, dt, thr, mc[1],
                            mc[2], mc[3], mc[4], mc[5])
        metric_rows(st, buf, off, written, written, True, contact, fe, check, dt, thr, mc[1], mc[2], mc[3], mc[4],
                    mc[5])
        metric_finish(st, buf, off, written, diverged, check, dt, m_out)
        return written

    @jitable_alloc
    @specialise(tag)
    def run_whole(pr, pc, x_ref, v_ref, f_script, hf, hb, df, db, ring_n, n, mc, k, m_out, traces_out, walls_p):
        """One run in one piece, then its metrics over the whole trace (the n-DOF metric vector)."""
        buf = np.empty((n, width))
        rows, diverged = loop(pr, pc, x_ref, v_ref, f_script, hf, hb, df, db, ring_n, buf)
        tr = buf[:rows]
        m_out[:] = run_metrics(tr, diverged, check, cols, pr, mc, walls_p)
        if k >= 0:
            traces_out[k, :rows, :] = tr
        return rows

    run_one = run_blocks_1dof if nd == 1 else run_whole

    @jitable_alloc
    @specialise(tag)
    def run_one_drawn(i, pidx, cidx, oidx, params, pcs, x_ref, v_ref, f_script, n_steps, ring_n, mconf,
                      held_fwd, held_bwd, delay_fwd, delay_bwd, seeds, chan, bidx, base_fwd, base_bwd,
                      walls, n_walls, keep, metrics_out, traces_out):
        """Run i of a launch (the kernel's arguments, see `kernel`): its channel (its row, or drawn
        here from its seed), then the run; writes metrics_out[i] (and its trace if kept) and
        returns its valid rows. Allocates the run's own buffers (a drawn channel, the trace)."""
        p = pidx[i]
        c = cidx[i]
        if c >= 0:
            hf = held_fwd[c]
            hb = held_bwd[c]
            df = delay_fwd[c]
            db = delay_bwd[c]
        else:
            n = n_steps[p]
            df = np.empty(n)
            db = np.empty(n)
            hf = np.empty(n, dtype=np.int64)
            hb = np.empty(n, dtype=np.int64)
            b = bidx[p]
            sample_run_channel(seeds[i], chan[p], base_fwd[b], base_bwd[b], params[p, L.P_DT], ring_n[p],
                               df, db, hf, hb, np.zeros((RNG_LINKS, 4), dtype=np.uint64),
                               np.zeros(RNG_WORK, dtype=np.uint64), np.zeros(SEED_WORDS_MAX, dtype=np.uint64),
                               full_rows)
        # Private copies: the compiled blocks take a reference on their array arguments at every
        # call; on the parameter array shared by all threads those atomic counts would bounce
        # one cache line between the cores and halve the throughput.
        pr = params[p].copy()
        pc = pcs[p].copy()
        o = oidx[p]
        return run_one(pr, pc, x_ref[o], v_ref[o], f_script[o], hf, hb, df, db, ring_n[p], n_steps[p],
                       mconf[p], keep[i], metrics_out[i], traces_out, walls[p, :n_walls[p]])

    @njit(cache=True, nogil=True)
    @specialise(tag)
    def kernel(lo, hi, pidx, cidx, oidx, params, pcs, x_ref, v_ref, f_script, n_steps, ring_n, mconf,
               held_fwd, held_bwd, delay_fwd, delay_bwd, seeds, chan, bidx, base_fwd, base_bwd,
               walls, n_walls, keep, metrics_out, rows_out, traces_out):
        """Run every run i of [lo, hi); write metrics_out[i], rows_out[i] and, if keep[i] >= 0, the trace.

        Run i uses the rows of point p = pidx[i] (params, pcs, n_steps, ring_n, mconf, walls),
        operator row oidx[p] (x_ref, v_ref, f_script) and channel row cidx[i] -- or, if cidx[i] < 0,
        draws its channel here from seeds[i] and the point's link description chan[p] (with base row
        bidx[p] of seed-independent delays), as channel/batch.sample_run_channel (run_one_drawn:
        one run). Runs are independent: run_inputs calls this on several threads at once, each on
        its own ranges (engine/threads.py). Each run allocates its own buffers (trace, and a drawn
        channel): at most one set per thread.
        """
        for i in range(lo, hi):
            rows_out[i] = run_one_drawn(i, pidx, cidx, oidx, params, pcs, x_ref, v_ref, f_script, n_steps, ring_n,
                                        mconf, held_fwd, held_bwd, delay_fwd, delay_bwd, seeds, chan, bidx, base_fwd,
                                        base_bwd, walls, n_walls, keep, metrics_out, traces_out)

    return kernel


# The metric vector of one run's trace as the kernel calls it, on one axis and on nd axes: module
# functions, so a kernel closing over one pickles it by name (a closure calling the dispatchers
# pickled them by value, with their per-process ids, and missed the on-disk cache in every process).
@jitable_alloc
def run_metrics_1dof(tr, diverged, check, cols, pr, mc, walls):
    return metric_vector_jit(tr, diverged, check, pr[L.P_DT], mc[0], mc[1], mc[2], mc[3], mc[4], mc[5])


@jitable_alloc
def run_metrics_ndof(tr, diverged, check, cols, pr, mc, walls):
    return ndof_metric_vector_jit(tr, cols, diverged, check, pr[L.P_DT], walls, mc[0], mc[1], mc[2], mc[3])


@dataclass(frozen=True)
class ChunkSpec:
    """A chunk of runs, as plain data (picklable for Dask).

    points: the validated scenarios the runs use (their seed field is ignored: each run names its
    seed). runs: (point index, controller name, seed) per run. keep: positions in `runs` whose full
    trace is returned. draw_in_kernel: let the kernel draw the random channels it can (default);
    False prepares every channel in NumPy (the same packets; for the benchmark and the tests).
    """

    points: tuple[Scenario, ...]
    runs: tuple[tuple[int, str, int], ...]
    keep: tuple[int, ...] = ()
    draw_in_kernel: bool = True


@dataclass
class ChunkInputs:
    controllers: tuple[str, ...]  # per run
    groups: tuple[tuple[str, int, str], ...]  # per run: its kernel (kernel_key: controller, axes, mode)
    pidx: np.ndarray  # per run: point row (params, n_steps, ring_n, mconf, chan, bidx)
    cidx: np.ndarray  # per run: channel row, or -1: the kernel draws the run's channel (seeds, chan)
    oidx: np.ndarray  # per point: operator row (x_ref, v_ref, f_script)
    crow: np.ndarray  # per channel row: its point
    params: np.ndarray
    pcs: dict[tuple[str, int, str], np.ndarray]  # kernel key -> its controller's parameter rows, one per point
    x_ref: np.ndarray
    v_ref: np.ndarray
    f_script: np.ndarray
    n_steps: np.ndarray
    ring_n: np.ndarray
    mconf: np.ndarray
    held_fwd: np.ndarray
    held_bwd: np.ndarray
    delay_fwd: np.ndarray
    delay_bwd: np.ndarray
    seeds: np.ndarray  # per run: its seed (used where cidx < 0)
    chan: np.ndarray  # per point: (2, CH_WIDTH) link rows of the kernel's sampler (channel/batch.kernel_channel)
    bidx: np.ndarray  # per point: row of base_fwd/base_bwd (seed-independent delays under drawn loss)
    base_fwd: np.ndarray
    base_bwd: np.ndarray
    walls: np.ndarray  # per point: (MAX_WALLS, 2, MAX_DOF) wall points and normals (analysis.metrics.wall_geometry)
    n_walls: np.ndarray  # per point: walls in use
    keep: np.ndarray
    n_keep: int
    scheduled: bool = False  # held_fwd/held_bwd filled (ensure_schedules)

    @property
    def total_steps(self) -> int:
        return int(self.n_steps[self.pidx].sum())

    @property
    def ndof(self) -> bool:
        """Some run has more than one axis: the chunk's metric rows are n-DOF metric vectors."""
        return any(g[1] > 1 for g in self.groups)


@dataclass
class ChunkResult:
    # runs x N_METRICS (analysis.metrics.METRIC_NAMES order) or, if a run of the chunk has more
    # than one axis, runs x N_NDOF_METRICS (NDOF_METRIC_NAMES; a 1-DOF run's extra entries NaN)
    metrics: np.ndarray
    rows: np.ndarray  # valid trace rows per run
    traces: dict[int, np.ndarray] = field(default_factory=dict)  # position in runs -> trace array
    steps: int = 0  # scenario steps simulated (valid rows summed)


def _operator_key(sc: Scenario) -> tuple:
    """Points with equal keys have equal operator arrays (x_ref, v_ref, f_script)."""
    return (sc.operator.model_dump_json(), sc.simulation.dt_s, sc.n_steps)


def prepare_chunk(spec: ChunkSpec) -> ChunkInputs:
    """Arrays of a chunk. Equal, run by run, to what engine.prepare.prepare gives (tested).

    Work is shared where the inputs are: the operator arrays (prepare's `operator_inputs`) once
    per distinct operator, the parameter vector (prepare's `pack_params`) once per point (it
    depends on neither the controller nor the seed). A random channel the kernel can draw
    (channel/batch.kernel_channel: uniform or seed-independent delay, no or Bernoulli loss) costs
    nothing here: the run's seed is passed and the kernel draws it. Any other random channel gets
    its per-packet delays from channel/models.direction_delays once per (point, seed), a
    deterministic one once per point; their held sequences are left for `ensure_schedules`.
    """
    used = sorted({p for p, _, _ in spec.runs})
    local = {p: j for j, p in enumerate(used)}
    pts = [spec.points[p] for p in used]
    n_max = max(sc.n_steps for sc in pts)
    n_pts = len(pts)
    params = np.zeros((n_pts, L.N_PARAMS))
    n_steps = np.array([sc.n_steps for sc in pts], dtype=np.int64)
    ring_n = np.array([ring_size(sc.channel.max_delay_s, sc.simulation.dt_s) for sc in pts], dtype=np.int64)
    mconf = np.zeros((n_pts, N_MCONF))
    oidx = np.zeros(n_pts, dtype=np.int64)
    walls = np.zeros((n_pts, L.MAX_WALLS, 2, L.MAX_DOF))
    n_walls = np.zeros(n_pts, dtype=np.int64)
    ops: dict[tuple, int] = {}
    op_rows: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    for j, sc in enumerate(pts):
        key = _operator_key(sc)
        if key not in ops:
            ops[key] = len(op_rows)
            op_rows.append(operator_inputs(sc))
        oidx[j] = ops[key]
        params[j] = pack_params(sc)
        geo = wall_geometry(sc)
        walls[j, :geo.shape[0]] = geo
        n_walls[j] = geo.shape[0]
        m = sc.metrics
        mconf[j] = (m.contact_threshold_N, m.free_motion_guard_s, m.energy_eps_J, m.power_eps_W,
                    m.chatter_threshold_N, m.hf_cutoff_hz)
    n_op = max(xr.shape[0] for xr, _, _ in op_rows)  # n-DOF: dof values per period
    x_ref = np.zeros((len(op_rows), n_op))
    v_ref = np.zeros((len(op_rows), n_op))
    f_script = np.zeros((len(op_rows), n_op))
    for o, (xr, vr, fs) in enumerate(op_rows):
        x_ref[o, :xr.shape[0]] = xr
        v_ref[o, :vr.shape[0]] = vr
        f_script[o, :fs.shape[0]] = fs
    random = [channel_is_random(sc) for sc in pts]
    # the kernel's sampler: per point its link rows, and a base row if a direction's delay is fixed
    chan = np.zeros((n_pts, 2, CH_WIDTH))
    drawn = [False] * n_pts
    bidx = np.zeros(n_pts, dtype=np.int64)
    base_points = []
    for j, sc in enumerate(pts):
        rows = kernel_channel(sc) if spec.draw_in_kernel else None
        if rows is not None:
            chan[j] = rows
            drawn[j] = True
            if (rows[:, CH_DELAY_KIND] == DELAY_FIXED).any():
                bidx[j] = len(base_points)
                base_points.append(j)
    base_fwd = np.full((max(1, len(base_points)), n_max if base_points else 0), np.nan)
    base_bwd = np.full_like(base_fwd, np.nan)
    for r, j in enumerate(base_points):
        fixed_rows(pts[j], int(n_steps[j]), base_fwd[r], base_bwd[r])
    # channel rows (the rest): one per point (deterministic channel) or per (point, seed) (random)
    keys: dict[tuple[int, int], int] = {}
    n_runs = len(spec.runs)
    cidx = np.empty(n_runs, dtype=np.int64)
    seeds = np.zeros(n_runs, dtype=np.int64)
    for i, (p, _, seed) in enumerate(spec.runs):
        j = local[p]
        if drawn[j] and kernel_seed_ok(seed):
            cidx[i] = -1
            seeds[i] = seed
        else:
            cidx[i] = keys.setdefault((j, seed if random[j] else -1), len(keys))
    held_fwd, held_bwd, delay_fwd, delay_bwd = empty_rows(len(keys), n_max)
    crow = np.zeros(len(keys), dtype=np.int64)  # point of each channel row
    for (j, seed), r in keys.items():
        crow[r] = j
        seeded_delays(pts[j], seed if seed >= 0 else pts[j].simulation.seed, int(n_steps[j]),
                      delay_fwd[r], delay_bwd[r])
    names = tuple(c for _, c, _ in spec.runs)
    point_keys: dict[tuple[int, str], tuple[str, int, str]] = {}  # (point, controller) -> its kernel
    for p, c, _ in spec.runs:
        if (p, c) not in point_keys:
            sc = spec.points[p]
            point_keys[p, c] = kernel_key(c, sc.simulation.dof, sc.passivity.mode)
    groups = tuple(point_keys[p, c] for p, c, _ in spec.runs)
    pcs = {}
    for key in dict.fromkeys(groups):
        ctrl = get_controller(key[0]).for_mode(key[2])
        pcs[key] = np.array([pack_controller_params(ctrl, sc) for sc in pts]).reshape(n_pts, ctrl.params.width)
    pidx = np.array([local[p] for p, _, _ in spec.runs], dtype=np.int64)
    keep = np.full(n_runs, -1, dtype=np.int64)
    for slot, i in enumerate(spec.keep):
        keep[i] = slot
    return ChunkInputs(names, groups, pidx, cidx, oidx, crow, params, pcs, x_ref, v_ref, f_script, n_steps, ring_n,
                       mconf, held_fwd, held_bwd, delay_fwd, delay_bwd, seeds, chan, bidx, base_fwd, base_bwd,
                       walls, n_walls, keep, len(spec.keep))


def run_channel(inp: ChunkInputs, spec: ChunkSpec, i: int):
    """(held_fwd, held_bwd, delay_fwd, delay_bwd) of run i of the chunk, as its kernel uses them:
    its stored row, or the channel the kernel draws (drawn again here by the same function)."""
    ensure_schedules(inp)
    j = inp.pidx[i]
    n = int(inp.n_steps[j])
    c = inp.cidx[i]
    if c >= 0:
        return inp.held_fwd[c, :n], inp.held_bwd[c, :n], inp.delay_fwd[c, :n], inp.delay_bwd[c, :n]
    p = spec.runs[i][0]
    return kernel_run_channel(spec.points[p], int(inp.seeds[i]), int(inp.ring_n[j]), n)


def ensure_schedules(inp: ChunkInputs) -> None:
    """Fill the held sequences of every channel row from its delays (once; all threads)."""
    if inp.scheduled:
        return
    n_threads = numba.get_num_threads()
    args = (inp.delay_fwd, inp.delay_bwd, inp.params[inp.crow, L.P_DT].copy(), inp.ring_n[inp.crow].copy(),
            inp.n_steps[inp.crow].copy(), inp.held_fwd, inp.held_bwd)
    # compiled (or loaded) here even without rows, so a warm-up's batch run leaves it in the cache
    fill_schedules(0, 0, *args)
    run_ranges(lambda lo, hi: fill_schedules(lo, hi, *args), split_ranges(inp.n_steps[inp.crow], n_threads,
                                                                          SCHEDULE_RANGE_STEPS), n_threads)
    inp.scheduled = True


def run_inputs(inp: ChunkInputs) -> ChunkResult:
    """Run prepared chunk arrays on numba.get_num_threads() threads, kernel by kernel (controller,
    axes, mode; on one axis the runs whose trace is kept apart, batch_kernel's rows), the runs of
    each dealt out in ranges as the threads free up (engine/threads.py)."""
    n_runs = len(inp.controllers)
    width_m = N_NDOF_METRICS if inp.ndof else N_METRICS
    metrics = np.full((n_runs, width_m), np.nan)
    rows = np.zeros(n_runs, dtype=np.int64)
    kept: dict[int, np.ndarray] = {}
    if n_runs:
        ensure_schedules(inp)
    n_threads = numba.get_num_threads()
    for key in dict.fromkeys(inp.groups):
        sel = np.array([i for i, g in enumerate(inp.groups) if g == key], dtype=np.int64)
        if key[1] == 1:  # a 1-DOF run whose trace is not kept writes only the metric columns
            parts = ((sel[inp.keep[sel] < 0], "metrics"), (sel[inp.keep[sel] >= 0], "full"))
        else:
            parts = ((sel, "full"),)
        for part, variant in parts:
            if part.shape[0]:
                _launch(inp, key, part, variant, n_threads, metrics, rows, kept)
    return ChunkResult(metrics=metrics, rows=rows, traces=kept, steps=int(rows.sum()))


def _launch(inp: ChunkInputs, key: tuple[str, int, str], sel: np.ndarray, variant: str, n_threads: int,
            metrics: np.ndarray, rows: np.ndarray, kept: dict[int, np.ndarray]) -> None:
    """Runs sel of the chunk (all of kernel group key) on the kernel of row variant `variant`:
    their metric rows and row counts into metrics and rows, their kept traces into kept."""
    c, nd, mode = key
    width = len(get_controller(c).for_mode(mode).columns_for(nd))
    keep = inp.keep[sel]
    slots = np.full(sel.shape[0], -1, dtype=np.int64)
    kept_here = np.nonzero(keep >= 0)[0]
    slots[kept_here] = np.arange(kept_here.shape[0])
    n_trace = int(inp.n_steps.max()) if kept_here.shape[0] else 0
    traces = np.full((kept_here.shape[0], n_trace, width), np.nan)
    m = np.full((sel.shape[0], N_METRICS if nd == 1 else N_NDOF_METRICS), np.nan)
    r = np.zeros(sel.shape[0], dtype=np.int64)
    kernel = batch_kernel(c, nd, mode, variant)
    pidx = inp.pidx[sel]
    args = (pidx, inp.cidx[sel], inp.oidx, inp.params, inp.pcs[key], inp.x_ref, inp.v_ref, inp.f_script,
            inp.n_steps, inp.ring_n, inp.mconf, inp.held_fwd, inp.held_bwd, inp.delay_fwd, inp.delay_bwd,
            inp.seeds[sel], inp.chan, inp.bidx, inp.base_fwd, inp.base_bwd, inp.walls, inp.n_walls, slots, m,
            r, traces)
    kernel(0, 0, *args)  # compiled (or loaded from the cache) here, before the threads start
    run_ranges(lambda lo, hi: kernel(lo, hi, *args), split_ranges(inp.n_steps[pidx], n_threads, RANGE_STEPS),
               n_threads)
    metrics[sel, :m.shape[1]] = m
    rows[sel] = r
    for j in kept_here:
        kept[int(sel[j])] = traces[slots[j], :r[j]].copy()


def run_chunk(spec: ChunkSpec) -> ChunkResult:
    """Prepare and run a chunk (what a Dask worker executes)."""
    return run_inputs(prepare_chunk(spec))


def simulate_batch(scenarios: list[Scenario], controllers: list[str] | None = None,
                   keep: tuple[int, ...] = ()) -> ChunkResult:
    """Convenience: run scenario i with controller i (default: each scenario's own), seed as given."""
    controllers = controllers or [sc.controller for sc in scenarios]
    if len(controllers) != len(scenarios):
        raise ValueError("simulate_batch: one controller per scenario")
    runs = tuple((i, c, sc.simulation.seed) for i, (sc, c) in enumerate(zip(scenarios, controllers)))
    return run_chunk(ChunkSpec(points=tuple(scenarios), runs=runs, keep=tuple(keep)))
