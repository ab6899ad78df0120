"""Sweep runner: every grid point x controller x seed, in chunks, locally or on a Dask cluster.

Runs are numbered in a fixed order -- controller (as given), grid point (last axis fastest), seed --
and the seed of run s of a point is the point's `simulation.seed` + s (s = 0..N-1), so
`--seeds 1` reproduces `passivelink run` of the same point. A chunk is a consecutive slice of that
order; local and Dask execution both call engine.batch.run_chunk on the same chunks, and rows are
put back by run number, so the results are identical whichever way they were computed.

Stopping: `stop` (a threading.Event) is checked between chunks; `handle_sigint=True` turns the
first Ctrl-C into `stop` (the chunk in flight finishes and is kept), a second one aborts.
"""

from __future__ import annotations

import math
import os
import signal
import threading
import time
import warnings
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Callable

import numba
import numpy as np

from ..analysis.metrics import METRIC_NAMES, NDOF_METRIC_NAMES, applicable
from ..channel.batch import channel_is_random, kernel_channel
from ..controllers import get_controller
from ..core import layout as L
from ..engine.batch import ChunkSpec, prepare_chunk, run_chunk, run_inputs
from ..engine.object_sweep import run_chunk_objects
from ..engine.prepare import check_r_passivity, pack_params, prepare
from ..plants.scenario_plants import check_slave_plant, object_plants_needed
from ..scenario import config as cfg
from ..scenario.config import Scenario
from .grid import GridAxis, GridError, expand

# Steps per chunk: big enough that the Python work and the kernel launch per chunk are noise, small
# enough that a chunk takes well under a second (Ctrl-C latency, progress updates) and its inputs stay
# tens of MB. A run whose random channel is prepared in NumPy (one the kernel cannot draw) carries
# four rows of n_steps (32 B per step): CHUNK_STEPS of those are 64 MB. Other runs carry no per-run
# rows (a drawn channel is made inside the kernel, a deterministic one is shared per point): their
# chunks hold STEPS_PER_THREAD per kernel thread (~0.4 s at ~11 M steps/s per thread).
CHUNK_STEPS = 2_000_000
STEPS_PER_THREAD = 4_000_000
MAX_CHUNK_RUNS = 4096
# Budgets of one sweep, checked before anything is built: runs (each holds a metrics row and a plan
# entry) and scenario-steps in total (1e11 is ~3 h at the batch engine's ~10 M steps/s on one core).
MAX_RUNS = 1_000_000
MAX_SWEEP_STEPS = 1e11
SWEEP_STEPS_PER_S = 10e6  # only to state the size of a refused sweep in hours
TRACE_BYTES_PER_STEP = L.N_COLUMNS * 8  # a kept trace: float64 columns of core/layout


class RunOrder(Sequence):
    """The (point, controller, seed) of every run, computed from the run number, not stored.

    Controller outermost (as given), then grid point (last axis fastest), then seed: run i is
    controller i // (P S), point (i // S) % P, seed = that point's `simulation.seed` + i % S for P
    points and S seeds. A list of 100,000 such tuples held ~10 MB for the whole sweep; this holds
    one seed per point.
    """

    def __init__(self, controllers: list[str], base_seeds: list[int], seeds: int):
        self.controllers = tuple(controllers)
        self.base_seeds = tuple(int(s) for s in base_seeds)
        self.seeds = int(seeds)
        self.per_controller = len(self.base_seeds) * self.seeds

    def __len__(self) -> int:
        return len(self.controllers) * self.per_controller

    def _run(self, i: int) -> tuple[int, str, int]:
        c, rest = divmod(i, self.per_controller)
        p, s = divmod(rest, self.seeds)
        return p, self.controllers[c], self.base_seeds[p] + s

    def __getitem__(self, i):
        n = len(self)
        if isinstance(i, slice):
            return [self._run(k) for k in range(*i.indices(n))]
        i = int(i)
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError("run number out of range")
        return self._run(i)

    def __iter__(self):
        for c in self.controllers:
            for p, base in enumerate(self.base_seeds):
                for s in range(self.seeds):
                    yield p, c, base + s

    def controller_index(self, runs: np.ndarray) -> np.ndarray:
        """Index into `controllers` of each run number in `runs`."""
        return np.asarray(runs, dtype=np.int64) // max(self.per_controller, 1)


@dataclass
class SweepPlan:
    scenario: str  # name of the base scenario
    axes: list[GridAxis]
    points: list[tuple[tuple[Any, ...], Scenario]]  # (axis values, validated scenario)
    controllers: list[str]
    seeds: int
    runs: Sequence[tuple[int, str, int]]  # (point, controller, seed) in run-number order (plan_sweep: a RunOrder)
    trace_runs: tuple[int, ...] = ()
    warnings: list[str] = field(default_factory=list)
    # the runs have plant objects (environment.kind = "mujoco"): a process pool (or Dask workers)
    # runs them through engine/object_sweep.run_chunk_objects, not the batch kernel
    plant_objects: bool = False

    @property
    def n_runs(self) -> int:
        return len(self.runs)

    @property
    def ndof(self) -> bool:
        """The scenarios have more than one axis (plan_sweep does not mix 1-DOF and n-DOF points)."""
        return any(sc.simulation.dof > 1 for _, sc in self.points)

    @property
    def metric_names(self) -> tuple[str, ...]:
        """The metric columns of this sweep's results: analysis.metrics.METRIC_NAMES, or for n-DOF
        scenarios NDOF_METRIC_NAMES (the same names on norms, then the n-DOF-only ones)."""
        return NDOF_METRIC_NAMES if self.ndof else METRIC_NAMES

    def run_steps(self, i: int) -> int:
        return self.points[self.runs[i][0]][1].n_steps

    @property
    def total_steps(self) -> int:
        if isinstance(self.runs, RunOrder):
            return len(self.controllers) * self.seeds * sum(sc.n_steps for _, sc in self.points)
        return sum(self.points[p][1].n_steps for p, _, _ in self.runs)

    def controller_index(self, runs: np.ndarray) -> np.ndarray:
        """Index into `controllers` of each run number in `runs`."""
        if isinstance(self.runs, RunOrder):
            return self.runs.controller_index(runs)
        index = {c: k for k, c in enumerate(self.controllers)}  # a plan built with a list (the maps)
        return np.array([index[self.runs[int(i)][1]] for i in runs], dtype=np.int64)

    def run_scenario(self, i: int) -> Scenario:
        """The exact scenario of run i (its point with the run's seed)."""
        p, _, seed = self.runs[i]
        sc = self.points[p][1]
        return sc.model_copy(update={"simulation": sc.simulation.model_copy(update={"seed": seed})})


def plan_sweep(raw: dict, axes: list[GridAxis], controllers: list[str], seeds: int,
               trace_runs: tuple[int, ...] = (), name: str = "") -> SweepPlan:
    """Validate everything (grid points, controllers, seeds, trace runs) and number the runs."""
    if seeds < 1:
        raise GridError(f"--seeds {seeds}: must be >= 1")
    if not controllers:
        raise GridError("--controller: give at least one")
    for c in controllers:
        get_controller(c)  # raises UnknownController with the allowed names
    if len(set(controllers)) != len(controllers):
        raise GridError("--controller: a controller is repeated")
    n_points = math.prod(len(a.values) for a in axes)
    n_runs = len(controllers) * n_points * seeds
    if n_runs > MAX_RUNS:  # before a single grid point is built: the cap is on runs, not points
        raise GridError(f"--seeds {seeds:,} x {n_points:,} grid point(s) x {len(controllers)} controller(s) = "
                        f"{n_runs:,} runs; at most {MAX_RUNS:,} allowed")
    points = expand(raw, axes)
    top_seed = max(sc.simulation.seed for _, sc in points) + seeds - 1
    if top_seed > cfg.SEED_MAX:
        raise GridError(f"--seeds {seeds:,}: run seeds would reach {top_seed}, beyond the largest seed "
                        f"{cfg.SEED_MAX} (int64); lower simulation.seed or --seeds")
    total = len(controllers) * seeds * sum(sc.n_steps for _, sc in points)
    if total > MAX_SWEEP_STEPS:
        raise GridError(f"the sweep is {n_runs:,} runs of {total / n_runs:,.0f} steps on average = {total:.3g} "
                        f"scenario-steps; at most {MAX_SWEEP_STEPS:.0g} allowed (about "
                        f"{total / SWEEP_STEPS_PER_S / 3600:,.0f} h at {SWEEP_STEPS_PER_S / 1e6:g} M steps/s)")
    dofs = {sc.simulation.dof for _, sc in points}
    if 1 in dofs and len(dofs) > 1:
        raise GridError("simulation.dof: a sweep runs either 1-DOF or n-DOF scenarios, not both (the grid "
                        "changes simulation.dof; their results tables have different metric columns)")
    objects = [object_plants_needed(sc) for _, sc in points]
    if any(objects) and not all(objects):
        raise GridError("environment.kind: a sweep runs either analytic or MuJoCo scenarios, not both "
                        "(the grid changes environment.kind)")
    if any(objects):  # a missing MJCF file or name is a one-line error now, not in a worker
        for spec in {sc.environment.mujoco.model_dump_json(): sc for _, sc in points}.values():
            check_slave_plant(spec, pack_params(spec))
    _check_file_inputs(points, controllers[0])
    runs = RunOrder(controllers, [sc.simulation.seed for _, sc in points], seeds)
    for i in trace_runs:
        if not 0 <= i < len(runs):
            raise GridError(f"--trace-run {i}: the sweep has runs 0..{len(runs) - 1}")
    kept = sum(points[runs[i][0]][1].n_steps for i in set(trace_runs))
    if kept > cfg.MAX_STEPS:
        width = max(L.N_COLUMNS, *(len(L.trace_block(sc.simulation.dof).flat_names()) for _, sc in points))
        raise GridError(f"--trace-run: the kept traces hold {kept:,} steps ({kept * width * 8 / 2**30:.1f} GiB "
                        f"in memory); at most {cfg.MAX_STEPS:,} allowed")
    notes = []
    for c in controllers:
        for msg in sorted({m for _, sc in points for m in check_r_passivity(sc, c)}):
            notes.append(f"{c}: {msg}")
    return SweepPlan(scenario=name or points[0][1].name, axes=list(axes), points=points,
                     controllers=list(controllers), seeds=seeds, runs=runs,
                     trace_runs=tuple(sorted(set(trace_runs))), warnings=notes, plant_objects=all(objects))


def _check_file_inputs(points, controller: str) -> None:
    """Points that read files (delay traces, CSV references) are prepared once now, so an
    unreadable or malformed file is a clean error before anything runs, not in the middle."""
    for _, sc in points:
        links = (sc.channel.forward, sc.channel.backward)
        if any(isinstance(link.delay, cfg.TraceDelay) for link in links) or \
                isinstance(sc.operator.reference, cfg.CsvReference):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                prepare(sc, controller)


def chunk_bounds(plan: SweepPlan, chunk_runs: int | None = None, threads: int | None = None) -> list[tuple[int, int]]:
    """[start, stop) run numbers of each chunk (`threads`: the kernel's, see chunk_steps)."""
    n = plan.n_runs
    if chunk_runs is None and plan.plant_objects:
        chunk_runs = 1  # a plant-object run takes seconds: one per task balances the pool
    if chunk_runs is None:
        longest = max(sc.n_steps for _, sc in plan.points)
        steps = chunk_steps(plan, threads)
        # at least 4 chunks when there is enough work, so preparing the next chunk overlaps
        # running the current one even in small sweeps
        chunk_runs = max(1, min(MAX_CHUNK_RUNS, steps // max(longest, 1), math.ceil(n / 4)))
    return [(a, min(a + chunk_runs, n)) for a in range(0, n, chunk_runs)]


def chunk_steps(plan: SweepPlan, threads: int | None = None) -> int:
    """Scenario steps per chunk (the module's CHUNK_STEPS, STEPS_PER_THREAD): CHUNK_STEPS if a
    point's runs get their channel arrays from NumPy, else STEPS_PER_THREAD x the kernel's threads
    (`threads`, default Numba's NUMBA_NUM_THREADS)."""
    if any(channel_is_random(sc) and kernel_channel(sc) is None for _, sc in plan.points):
        return CHUNK_STEPS
    return STEPS_PER_THREAD * max(1, threads or numba.config.NUMBA_NUM_THREADS)


def chunk_spec(plan: SweepPlan, start: int, stop: int):
    """The ChunkSpec of runs [start, stop): only the points it uses travel with it."""
    used = sorted({plan.runs[i][0] for i in range(start, stop)})
    local = {p: j for j, p in enumerate(used)}
    runs = tuple((local[p], c, s) for p, c, s in plan.runs[start:stop])
    keep = tuple(i - start for i in plan.trace_runs if start <= i < stop)
    return ChunkSpec(points=tuple(plan.points[p][1] for p in used), runs=runs, keep=keep)


@dataclass
class SweepResult:
    plan: SweepPlan
    # n_runs x len(plan.metric_names), NaN rows for runs that did not finish; None when the rows were streamed to
    # a file as the chunks finished (run_sweep's `sink`, sweep/results.ResultsWriter): `metric`
    # then reads a column back from it
    metrics: np.ndarray | None
    rows: np.ndarray | None  # valid trace rows per run (0 if not finished); None when streamed
    done: np.ndarray  # bool per run
    traces: dict[int, np.ndarray]  # run number -> trace array (for plan.trace_runs)
    wall_s: float
    interrupted: bool
    steps: int = 0  # scenario steps simulated (valid trace rows of the finished runs)
    trace_metrics: dict[int, np.ndarray] = field(default_factory=dict)  # run number -> metric vector (kept traces)
    # name -> that metric's values over the finished runs in run order, read from the streamed file
    column_source: Callable[[str], np.ndarray] | None = None

    @property
    def n_done(self) -> int:
        return int(self.done.sum())

    @property
    def streamed(self) -> bool:
        return self.metrics is None

    def done_runs(self) -> np.ndarray:
        """Run numbers of the finished runs, ascending (the rows of the results table)."""
        return np.nonzero(self.done)[0]

    def metric(self, name: str) -> np.ndarray:
        """One metric over the finished runs in run order, as floats with NaN where it does not
        apply (analysis.metrics.applicable; `diverged` as 0/1), from memory or from the file."""
        if self.metrics is not None:
            return applicable(name, self.metrics[self.done, self.plan.metric_names.index(name)])
        if self.column_source is None:
            raise RuntimeError("the sweep's rows were streamed to a file that is not closed yet")
        return applicable(name, self.column_source(name))

    def controller_index(self) -> np.ndarray:
        """Per finished run (run order): index into plan.controllers."""
        return self.plan.controller_index(self.done_runs())


Progress = Callable[[int, int], None]  # (runs finished so far, scenario steps finished so far)


class _Collector:
    """What run_sweep keeps of each finished chunk: its metric rows, or (with a `sink`, which takes
    them as they come, e.g. to disk) only a done flag per run and the totals."""

    def __init__(self, plan: SweepPlan, progress: Progress | None, sink=None):
        n = plan.n_runs
        self.sink = sink
        self.metrics = None if sink is not None else np.full((n, len(plan.metric_names)), np.nan)
        self.rows = None if sink is not None else np.zeros(n, dtype=np.int64)
        self.done = np.zeros(n, dtype=bool)
        self.n_done = 0
        self.steps = 0
        self.traces: dict[int, np.ndarray] = {}
        self.trace_metrics: dict[int, np.ndarray] = {}
        self.progress = progress

    def add(self, start: int, stop: int, res) -> None:
        if self.sink is not None:
            self.sink.add(start, stop, res.metrics, res.rows)
        else:
            self.metrics[start:stop] = res.metrics
            self.rows[start:stop] = res.rows
        self.done[start:stop] = True
        self.n_done += stop - start
        self.steps += int(np.sum(res.rows))
        for pos, tr in res.traces.items():
            self.traces[start + pos] = tr
            self.trace_metrics[start + pos] = np.array(res.metrics[pos])
        if self.progress:
            self.progress(self.n_done, self.steps)


def _run_local(plan, bounds, col, stop, workers):
    before = numba.get_num_threads()
    if workers:
        numba.set_num_threads(min(workers, numba.config.NUMBA_NUM_THREADS))
    try:
        _local_chunks(plan, bounds, col, stop, prepare_chunk, run_inputs)
    finally:
        numba.set_num_threads(before)


def _local_chunks(plan, bounds, col, stop, prepare_chunk, run_inputs):
    # Inputs of chunk k+1 are prepared (numpy, mostly GIL-free) while chunk k runs compiled.
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="passivelink-prepare") as pool:
        nxt = pool.submit(prepare_chunk, chunk_spec(plan, *bounds[0])) if bounds else None
        for k, (a, b) in enumerate(bounds):
            inp = nxt.result()
            nxt = None
            if k + 1 < len(bounds) and not stop.is_set():
                nxt = pool.submit(prepare_chunk, chunk_spec(plan, *bounds[k + 1]))
            col.add(a, b, run_inputs(inp))
            if stop.is_set():
                if nxt is not None:
                    nxt.cancel()
                return


def _run_pool(plan, bounds, col, stop, workers):
    """Chunks of plant-object runs in a pool of worker processes (one plant per run in each)."""
    import multiprocessing as mp
    import os
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    n = min(workers or os.cpu_count() or 1, len(bounds)) or 1
    # spawn: a fresh interpreter per worker (no fork of a process that holds Numba's threads)
    with ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn")) as pool:
        futures = {pool.submit(run_chunk_objects, chunk_spec(plan, a, b)): (a, b) for a, b in bounds}
        pending = set(futures)
        try:
            while pending and not stop.is_set():
                done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                for fut in done:
                    a, b = futures[fut]
                    col.add(a, b, fut.result())
        finally:
            for fut in pending:
                fut.cancel()


def _run_dask(plan, bounds, col, stop, address, timeout_s=30.0):
    from distributed import Client, as_completed  # lazy: dask.distributed (~0.5 s) only with --scheduler

    try:
        client = Client(address, timeout=timeout_s, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise GridError(f"--scheduler {address!r}: cannot connect ({exc})") from None
    with client:
        futures = {}
        for a, b in bounds:
            fn = run_chunk_objects if plan.plant_objects else run_chunk
            fut = client.submit(fn, chunk_spec(plan, a, b), pure=False, key=f"passivelink-sweep-{a}-{b}-{id(col)}")
            futures[fut] = (a, b)
        remaining = set(futures)
        try:
            for fut in as_completed(list(futures), loop=client.loop):
                remaining.discard(fut)
                a, b = futures[fut]
                col.add(a, b, fut.result())
                if stop.is_set():
                    break
        finally:
            if remaining:
                client.cancel(list(remaining))


class _SigintToStop:
    """First Ctrl-C sets `stop` (finish the chunk in flight, keep what is done); a second aborts."""

    def __init__(self, stop: threading.Event, on_first: Callable[[], None] | None):
        self.stop = stop
        self.on_first = on_first
        self.prev = None

    def _handler(self, signum, frame):
        if self.stop.is_set():
            raise KeyboardInterrupt
        self.stop.set()
        if self.on_first:
            self.on_first()

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self.prev = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc):
        if self.prev is not None:
            signal.signal(signal.SIGINT, self.prev)
        return False


def run_sweep(plan: SweepPlan, scheduler: str | None = None, workers: int | None = None,
              chunk_runs: int | None = None, stop: threading.Event | None = None,
              progress: Progress | None = None, handle_sigint: bool = False,
              on_interrupt: Callable[[], None] | None = None,
              connect_timeout_s: float = 30.0, sink=None) -> SweepResult:
    """Run every run of the plan; return metrics by run number (partial if stopped).

    `sink`: an object whose add(start, stop, metrics, rows) takes each chunk's rows as it finishes
    (sweep/results.ResultsWriter streams them to disk); the result then holds no metric rows, so
    the sweep's memory does not grow with its number of runs."""
    stop = stop or threading.Event()
    bounds = chunk_bounds(plan, chunk_runs, None if scheduler else workers)
    col = _Collector(plan, progress, sink)
    t0 = time.perf_counter()
    ctx = _SigintToStop(stop, on_interrupt) if handle_sigint else _Null()
    with ctx, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # r-passivity notes are in plan.warnings, reported once
        if scheduler:
            _run_dask(plan, bounds, col, stop, scheduler, connect_timeout_s)
        elif plan.plant_objects:
            _run_pool(plan, bounds, col, stop, workers)
        else:
            _run_local(plan, bounds, col, stop, workers)
    wall = time.perf_counter() - t0
    return SweepResult(plan=plan, metrics=col.metrics, rows=col.rows, done=col.done, traces=col.traces,
                       wall_s=wall, interrupted=col.n_done < plan.n_runs, steps=col.steps,
                       trace_metrics=col.trace_metrics)


class _Null:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

