"""passivelink benchmarks: engine throughput, Monte Carlo wall time, start-up, sweep memory.

    python benchmarks/run.py [--json] [--quick] [--no-100k] [--write-docs] [--write-readme]
    python benchmarks/run.py --startup-only [--json] [--write-readme]
    python benchmarks/run.py --ndof-only [--json] [--write-docs]

Workload (issues 4 and 14): the `proposed` controller on the built-in `random-delay-loss` scenario
(uniform 50-150 ms delay and 10 % Bernoulli loss each way) lengthened to 20 s, control at 1 kHz
(set explicitly; the scenario's rendering and physics sub-steps are stated as workload_*).
--write-docs rewrites the generated section of docs/benchmarks.md (between its marker comments)
with this run's numbers, machine, load and date.
Measured, side by side in one process:
  reference_steps_per_s        the reference engine (engine/loop.py interpreted), one run
  compiled_single_steps_per_s  the compiled loop on one run (engine/compiled.py), trace kept
  compiled_batch_steps_per_s   the batch kernel over 1,000 runs (seeds) on all cores, metrics
                               computed in place; inputs prepared beforehand (timed separately:
                               batch_prepare_s_per_run). This workload's channel is drawn inside
                               the kernel (channel/batch.py), so that cost is in the kernel's time
  compiled_batch_substeps_control_steps_per_s / _physics_steps_per_s
                               the batch with sampled control at 5 kHz and 10 physics sub-steps
                               per control period (4 s runs: the same 20,000 control steps),
                               per control step and per physics step
  python_control_steps_per_s   the same model as a python-control discrete-time nlsys
                               (benchmarks/pycontrol_model.py; checked equal to the reference)
In fresh processes:
  monte_carlo_10k_wall_s       `run_sweep` of 10,000 seeds of the workload, inputs included
  sweep_peak_memory_mb         peak RSS of that process; also of a 1,000-run sweep and (full
                               run, unless --no-100k) a 100,000-run one (flatness: _small, _big)
  startup_cold_s / _warm_s     wall time of `passivelink run free-motion --set
                               simulation.duration_s=1` (trace, metrics and figure written).
                               Cold: empty Numba cache (fresh NUMBA_CACHE_DIR): --engine auto
                               interprets this run; startup_cold_compiled_s compiles the loop
                               (--engine compiled); warm: the same command again (see
                               bench_startup). auto_*: the engine choice's measured costs and
                               break-even, next to engine/choice.py's (auto_rule_*).
                               Each start-up key has a *_cpu_s twin (the child's CPU time),
                               the warm ones (best of 5) a *_median_s twin too;
                               warmup_run_one_controller_s and startup_first_run_after_warmup_s
                               are the compile-ahead and the run after it (README's first-run
                               section: --startup-only --write-readme measures only these).
                               startup_warm*_serial_s: the warm runs with every output made in
                               one process (PASSIVELINK_OUTPUT_PROCESS=0, cli/output_process.py).
  live_node_halves_compiled_us_per_period
                               both halves of a live period (master + slave, engine/period.py,
                               compiled) called from Python as the live node calls them
  live_node_period_python_us   one node's whole period (socket drain, device, safety, packet,
                               log) without waiting, on a socket that delivers nothing
  batch_steps_per_s_ndof1 / _ndof3
                               the batch kernel on the n-DOF workload (NDOF_WORKLOAD: oblique-wall-200ms,
                               proposed, vector mode) on 3 axes and the same scenario on one axis;
                               `--ndof-only` measures only these and, with --write-docs, rewrites
                               only their sections (docs/benchmarks.md and docs/ndof.md)
Around the rest, before and after (bench_host): the host's own speed
  host_trivial_loop_steps_per_s  issue 14's trivial delayed 1-DOF loop compiled, one core
  host_python_loop_ns          a pure-Python loop, per iteration
  kernel_per_trivial_loop_step the kernel's steps per core for each trivial-loop step
Numba compile time is excluded from every throughput and reported as compile_*_s.
--quick shrinks the sizes (say so in the output) for a fast check. Not a test: nothing asserts.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


CPU = {}  # name -> CPU seconds (all threads) of the best repetition
MEDIAN = {}  # name -> the median wall time of the repetitions


def best_of(fn, reps, name=None):
    """Smallest wall time of `reps` calls (the machine is shared; the minimum is the least noisy).

    The CPU time of that call (process_time: all threads) is kept in CPU[name]: on a loaded
    machine steps per CPU-second x cores says what an idle one would reach. The median wall time
    of the calls goes into MEDIAN[name] (the table shows it next to the best where it is kept).
    """
    best = (float("inf"), 0.0)
    walls = []
    out = None
    for _ in range(reps):
        c0, t0 = time.process_time(), time.perf_counter()
        out = fn()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        walls.append(wall)
        best = min(best, (wall, cpu))
    if name:
        CPU[name] = best[1]
        MEDIAN[name] = statistics.median(walls)
    return best[0], out


# Two workloads (--workload), both the built-in random-delay-loss with `proposed`, 20 s runs:
#   pinned-1khz: 1 kHz ideal-servo control, 1 physics sub-step: the workload issue 14's goals
#                were stated at ("10k x 20 s at 1 kHz"), pinned whatever the preset's defaults are;
#   defaults:    the scenario's own sampled-data defaults (5 kHz sampled control, 2 physics
#                sub-steps per period): 100,000 control steps per 20 s run.
# The rendering and physics sub-steps in force are stated in the output (workload_*).
WORKLOAD_SCENARIO = "random-delay-loss"
WORKLOADS = {
    "pinned-1khz": ["simulation.dt_s=0.001", "control.rendering=ideal-servo", "simulation.physics_substeps=1"],
    "defaults": [],
}
WORKLOAD = {"name": "pinned-1khz"}  # set by main (--workload)


def workload_overrides(duration_s, overrides=()):
    return [f"simulation.duration_s={duration_s:g}", *WORKLOADS[WORKLOAD["name"]], *overrides]


def workload(duration_s, overrides=()):
    from passivelink.scenario.loader import load_scenario

    return load_scenario(WORKLOAD_SCENARIO, workload_overrides(duration_s, overrides))


def describe_workload(out):
    sc = workload(20.0)
    out["workload_name"] = WORKLOAD["name"]
    out["workload_dt_s"] = sc.simulation.dt_s
    out["workload"] = (f"{WORKLOAD_SCENARIO}, proposed, {sc.simulation.duration_s:g} s at "
                       f"{1 / sc.simulation.dt_s:g} Hz = {sc.n_steps} control steps per run")
    out["workload_rendering"] = sc.control.rendering
    out["workload_physics_substeps"] = sc.simulation.physics_substeps
    out["workload_channel"] = (f"forward {sc.channel.forward.delay.kind} delay + {sc.channel.forward.loss.kind} loss, "
                               f"backward {sc.channel.backward.delay.kind} delay + {sc.channel.backward.loss.kind} loss")


def bench_engines(cfg, out):
    import numba

    from passivelink.engine.prepare import prepare
    from passivelink.engine.reference import simulate_arrays

    sc = workload(cfg["duration_s"])
    inp = prepare(sc, "proposed")
    n = inp.n_steps
    out["steps_per_run"] = n

    # (a) reference engine, one run (shorter in --quick; steps/s does not depend on the length)
    sc_ref = workload(cfg["ref_duration_s"])
    inp_ref = prepare(sc_ref, "proposed")
    t, (ref_arr, _) = best_of(lambda: simulate_arrays(inp_ref), 1, "reference")
    out["reference_steps_per_s"] = inp_ref.n_steps / t
    out["reference_steps_per_cpu_s"] = inp_ref.n_steps / CPU["reference"]

    # (b) compiled engine, one run
    t0 = time.perf_counter()
    from passivelink.engine.compiled import simulate_arrays_compiled

    simulate_arrays_compiled(prepare(workload(0.01), "proposed"))
    out["compile_single_s"] = time.perf_counter() - t0  # 0.x s when loaded from the on-disk cache
    t, (arr, _) = best_of(lambda: simulate_arrays_compiled(inp), cfg["reps"], "single")
    out["compiled_single_steps_per_s"] = n / t
    out["compiled_single_steps_per_cpu_s"] = n / CPU["single"]
    out["compiled_matches_reference"] = bool(np.array_equal(simulate_arrays_compiled(inp_ref)[0], ref_arr,
                                                            equal_nan=True))

    # (c) compiled batch over many runs on all cores
    from passivelink.analysis.metrics import METRIC_NAMES
    from passivelink.engine.batch import ChunkSpec, prepare_chunk, run_inputs, simulate_batch

    t0 = time.perf_counter()
    simulate_batch([workload(0.01)], ["proposed"])
    out["compile_batch_s"] = time.perf_counter() - t0
    runs = cfg["batch_runs"]
    spec = ChunkSpec(points=(sc,), runs=tuple((0, "proposed", s) for s in range(runs)))
    t_prep, inputs = best_of(lambda: prepare_chunk(spec), 1)
    t, res = best_of(lambda: run_inputs(inputs), cfg["reps"], "batch")
    out["batch_runs"] = runs
    out["batch_threads"] = numba.get_num_threads()
    out["compiled_batch_steps_per_s"] = res.steps / t
    out["compiled_batch_steps_per_cpu_s"] = res.steps / CPU["batch"]
    out["compiled_batch_steps_per_s_median"] = res.steps / MEDIAN["batch"]
    out["batch_prepare_s_per_run"] = t_prep / runs
    out["batch_end_to_end_steps_per_s"] = res.steps / (t + t_prep)
    out["batch_over_reference"] = out["compiled_batch_steps_per_s"] / out["reference_steps_per_s"]
    # the same kernel on channels prepared in NumPy beforehand (what the kernel alone cost before
    # the channel draws moved into it; the draws are then in batch_numpy_prepare_s_per_run)
    spec_np = ChunkSpec(points=(sc,), runs=spec.runs, draw_in_kernel=False)
    t_prep_np, inputs_np = best_of(lambda: prepare_chunk(spec_np), 1)
    t, res_np = best_of(lambda: run_inputs(inputs_np), cfg["reps"], "batch_predrawn")
    out["compiled_batch_predrawn_channel_steps_per_s"] = res_np.steps / t
    out["compiled_batch_predrawn_channel_steps_per_s_median"] = res_np.steps / MEDIAN["batch_predrawn"]
    out["batch_numpy_prepare_s_per_run"] = t_prep_np / runs
    out["batch_predrawn_matches_drawn"] = bool(np.array_equal(res_np.metrics, res.metrics, equal_nan=True))
    del inputs_np

    # (d) the batch under sampled control at 5 kHz (where Table I's gains are stable, results.md
    # "Sampled control") with 10 physics sub-steps per control period, 4 s = the same 20,000 control
    # steps per run: what sub-stepping the plants costs, per control step and per physics step
    n_sub = 10
    sampled = ["control.rendering=sampled", "simulation.dt_s=0.0002", f"simulation.physics_substeps={n_sub}"]
    sc_sub = workload(cfg["duration_s"] / 5, sampled)
    simulate_batch([workload(0.01, sampled)], ["proposed"])
    spec = ChunkSpec(points=(sc_sub,), runs=tuple((0, "proposed", s) for s in range(runs)))
    inputs = prepare_chunk(spec)
    t, res = best_of(lambda: run_inputs(inputs), cfg["reps"], "batch_substeps")
    out["batch_physics_substeps"] = n_sub
    out["batch_substeps_diverged_runs"] = int(res.metrics[:, METRIC_NAMES.index("diverged")].sum())
    out["compiled_batch_substeps_control_steps_per_s"] = res.steps / t
    out["compiled_batch_substeps_physics_steps_per_s"] = res.steps * n_sub / t

    # what a user would otherwise write: python-control, same model (verified bit-equal)
    import pycontrol_model

    sc_pc = workload(cfg["pc_duration_s"])
    inp_pc = prepare(sc_pc, "proposed")
    ref_pc, _ = simulate_arrays(inp_pc)
    t, y = best_of(lambda: pycontrol_model.simulate(inp_pc), 1)
    out["python_control_steps_per_s"] = inp_pc.n_steps / t
    from passivelink.core import layout as L

    out["python_control_matches_reference"] = bool(np.array_equal(y[0], ref_pc[:, L.C_XM])
                                                   and np.array_equal(y[1], ref_pc[:, L.C_XS]))


def bench_host(out, when):
    """This host's speed, measured in the run itself (`when`: "before" the other keys, "after"
    them): the machines this project runs on change (the runs up to 2026-12-17 05:21 on an Intel
    Xeon, later ones on an AMD EPYC at 2.45 GHz) and their speed drifts with their neighbours, so a
    goal missed says more next to the yardstick it was stated with. Two yardsticks:
    - the trivial delayed 1-DOF loop of issue 14 (a mass-spring-damper coupled to a copy of itself
      through a ring buffer of delayed positions: benchmarks/kernel_parts.trivial_loop), compiled,
      one core: what compiled arithmetic runs at (the kernel's keys);
    - a pure-Python loop (a float multiply-add and an int increment per iteration): what the
      interpreter runs at (the start-up keys, whose interpreted run and imports are Python).
    The best of 5 each; the key without a suffix is the better of the two measurements."""
    from kernel_parts import trivial_loop

    one, _ = trivial_loop()
    n, delay = 2_000_000, 100  # ~20 ms a call: long enough for a stall to show in one repetition only
    one(1000, delay, 1e-3)
    t, _ = best_of(lambda: one(n, delay, 1e-3), 5)
    out[f"host_trivial_loop_steps_per_s_{when}"] = n / t

    k_py = 1_000_000

    def python_loop(k=k_py):
        s = 0.0
        i = 0
        while i < k:
            s += i * 0.5
            i += 1
        return s

    t, _ = best_of(python_loop, 5)
    out[f"host_python_loop_ns_{when}"] = t / k_py * 1e9
    if when == "after":
        out["host_trivial_loop_steps_per_s"] = max(out["host_trivial_loop_steps_per_s_before"],
                                                   out["host_trivial_loop_steps_per_s_after"])
        out["host_python_loop_ns"] = min(out["host_python_loop_ns_before"], out["host_python_loop_ns_after"])
        out["kernel_per_trivial_loop_step"] = (out["compiled_batch_steps_per_s"]
                                               / (out["batch_threads"] * out["host_trivial_loop_steps_per_s"]))


# The n-DOF batch workload (issue 10): oblique-wall-200ms (3-DOF, 5 kHz sampled control, 2 physics
# sub-steps, the 30 deg wall), `proposed` in vector mode, NDOF_DURATION_S runs differing by seed; at
# n = 1 the same scenario on one axis (the wall normal to x at the same 10 mm, the hand along x).
NDOF_WORKLOAD = ("oblique-wall-200ms", "proposed", "vector")
NDOF_DURATION_S = 2.0
NDOF_ONE_AXIS = ["simulation.dof=1", "environment.walls.0.normal=[1.0]", "environment.walls.0.point_m=[0.01]",
                 "operator.direction=[1.0]"]


def ndof_workload(nd: int, duration_s: float = NDOF_DURATION_S):
    from passivelink.scenario.loader import load_scenario

    name, _, mode = NDOF_WORKLOAD
    sets = [f"simulation.duration_s={duration_s:g}", f'passivity.mode="{mode}"']
    return load_scenario(name, sets + (NDOF_ONE_AXIS if nd == 1 else []))


def bench_ndof(cfg, out):
    """batch_steps_per_s_ndof1 / _ndof3: the batch kernel (all threads, inputs prepared
    beforehand, metrics in place) over cfg["ndof_runs"] seeds of the n-DOF workload on one and
    on three axes; also per CPU-second."""
    import numba

    from passivelink.engine.batch import ChunkSpec, prepare_chunk, run_inputs, simulate_batch

    name, controller, mode = NDOF_WORKLOAD
    runs = cfg["ndof_runs"]
    out["ndof_workload"] = (f"{name}, {controller}, passivity.mode = {mode}, {NDOF_DURATION_S:g} s at "
                            f"{1 / ndof_workload(3).simulation.dt_s:g} Hz = {ndof_workload(3).n_steps} control steps "
                            f"per run, {ndof_workload(3).simulation.physics_substeps} physics sub-steps; "
                            f"{runs} runs (seeds) on {numba.get_num_threads()} threads; n = 1: the wall normal to x")
    for nd in (1, 3):
        simulate_batch([ndof_workload(nd, 0.01)], [controller])  # compile / load from the cache
        spec = ChunkSpec(points=(ndof_workload(nd),), runs=tuple((0, controller, s) for s in range(runs)))
        inputs = prepare_chunk(spec)
        t, res = best_of(lambda: run_inputs(inputs), cfg["reps"], f"ndof{nd}")
        out[f"batch_steps_per_s_ndof{nd}"] = res.steps / t
        out[f"batch_steps_per_cpu_s_ndof{nd}"] = res.steps / CPU[f"ndof{nd}"]
    out["batch_ndof3_over_ndof1"] = out["batch_steps_per_s_ndof3"] / out["batch_steps_per_s_ndof1"]


class _Socket:
    """A datagram socket that delivers nothing and drops what is sent (compute only)."""

    def recv(self, n):
        raise BlockingIOError

    def sendto(self, data, addr):
        pass


def bench_live_node(cfg, out):
    """Live node compute per period: both halves (engine/period.py, compiled) called as a node
    calls them, and a whole node period (socket drain, device, safety, packet, log) in Python."""
    from passivelink.engine.period import IO_SEQ, IO_T
    from passivelink.live.node import Node, NodeConfig
    from passivelink.live.session import derive_keys

    sc = workload(2.0)
    nodes = {}
    keys = derive_keys(bytes(32), 1, bytes(16), bytes(16))
    for side in ("master", "slave"):
        c = NodeConfig(side=side, scenario=sc, controller="proposed", key=bytes(32), peer=("127.0.0.1", 9))
        nodes[side] = Node(c, sock=_Socket())
        nodes[side].begin(0.0)
        nodes[side].session.install(keys, peer_t0=float("nan"))  # a session: each period tags and sends
    m, s = nodes["master"], nodes["slave"]
    n = sc.n_steps
    row_m, row_s = m.store.row(0), s.store.row(0)
    m.half(m.ws, row_m)  # compile (or load from the cache) before timing
    s.half(s.ws, row_s)

    def halves():
        for k in range(n):
            m.io[IO_T] = s.io[IO_T] = k * 0.001
            m.io[IO_SEQ] = s.io[IO_SEQ] = k - 1
            m.half(m.ws, row_m)
            s.half(s.ws, row_s)

    t_halves, _ = best_of(halves, cfg["reps"])
    out["live_node_halves_compiled_us_per_period"] = t_halves / n * 1e6

    def periods():
        for node in (m, s):
            node.store.array[:] = np.nan
        for k in range(n):
            m._step(k, k * 0.001)
            s._step(k, k * 0.001)

    t_periods, _ = best_of(periods, cfg["reps"])
    out["live_node_period_python_us"] = t_periods / n / 2 * 1e6  # one node's whole period


def sweep_child(runs, duration_s):
    with tempfile.TemporaryDirectory() as d:
        proc = subprocess.run([sys.executable, str(HERE / "sweep_child.py"), str(runs), str(duration_s),
                               WORKLOAD["name"], d], capture_output=True, text=True, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def bench_sweeps(cfg, out):
    from passivelink.channel.batch import kernel_channel

    out["monte_carlo_channel_drawn_in_kernel"] = kernel_channel(workload(cfg["duration_s"])) is not None
    mem_duration = cfg.get("mem_duration_s") or cfg["duration_s"]
    out["sweep_memory_run_duration_s"] = mem_duration  # of the 1k and 100k memory sweeps
    small = sweep_child(cfg["mem_small_runs"], mem_duration)
    big = sweep_child(cfg["mc_runs"], cfg["duration_s"])
    if cfg.get("mem_big_runs"):
        huge = sweep_child(cfg["mem_big_runs"], mem_duration)
        out["sweep_peak_memory_big_mb"] = huge["sweep_peak_rss_mb"]
        out["sweep_peak_memory_big_runs"] = huge["runs"]
        out["sweep_big_wall_s"] = huge["sweep_wall_s"]
        out["sweep_big_steps_per_s"] = huge["steps"] / huge["sweep_wall_s"]
    out["monte_carlo_runs"] = big["runs"]
    out["monte_carlo_diverged_runs"] = big["diverged"]
    out["monte_carlo_10k_wall_s"] = big["sweep_wall_s"]
    out["monte_carlo_10k_wall_cpu_s"] = big["sweep_cpu_s"]  # the table's CPU twin of the wall time
    out["monte_carlo_steps_per_s"] = big["steps"] / big["sweep_wall_s"]
    out["monte_carlo_steps_per_cpu_s"] = big["steps"] / big["sweep_cpu_s"]
    out["monte_carlo_cpu_s"] = big["sweep_cpu_s"]
    out["monte_carlo_process_wall_s"] = big["process_wall_s"]
    out["monte_carlo_load_before"] = big["load_before"]
    out["monte_carlo_load_after"] = big["load_after"]
    out["monte_carlo_chunks"] = big["chunks"]
    out["monte_carlo_chunk_runs"] = big["chunk_runs"]
    out["sweep_peak_memory_mb"] = big["sweep_peak_rss_mb"]  # peak RSS during the sweep (process total)
    out["sweep_process_maxrss_mb"] = big["peak_rss_mb"]  # including imports and warm-up
    out["sweep_rss_before_mb"] = big["rss_after_warmup_mb"]
    out["sweep_peak_memory_small_mb"] = small["sweep_peak_rss_mb"]
    out["sweep_peak_memory_small_runs"] = small["runs"]
    sweeps = [small, big] + ([huge] if cfg.get("mem_big_runs") else [])
    # peak RSS is the process total, ~200 MB of it imports and the loaded kernel: what each sweep
    # added above its warm-up, its chunks and its Parquet row groups say what grows
    out["sweep_peak_memory_mb_by_runs"] = {str(small["runs"]): small["sweep_peak_rss_mb"]}
    out["sweep_growth_mb_by_runs"] = {str(r["runs"]): r["sweep_growth_mb"] for r in sweeps}
    out["sweep_chunks_by_runs"] = {str(r["runs"]): r["chunks"] for r in sweeps}
    out["sweep_row_groups_by_runs"] = {str(r["runs"]): r["row_groups"] for r in sweeps}
    if cfg.get("mem_big_runs"):
        out["sweep_peak_memory_mb_by_runs"][str(huge["runs"])] = huge["sweep_peak_rss_mb"]
        # per run added from the 1k to the 100k sweep (the same runs): a done flag, and while the
        # summary reads one column back, that column and its statistics' copies
        out["sweep_memory_bytes_per_run"] = ((huge["sweep_peak_rss_mb"] - small["sweep_peak_rss_mb"]) * 2**20
                                             / (huge["runs"] - small["runs"]))


def _timed(cmd, env) -> tuple[float, float]:
    """(wall s, CPU s) of one command run to completion in a fresh process; CPU is the child's user +
    system time (all its threads), which a loaded machine stretches far less than the wall time."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


STARTUP_RUN = ["run", "free-motion", "--set", "simulation.duration_s=1"]
# the engine choice's fit (engine/choice.py): `run --no-figure` on each engine at two lengths
AUTO_DURATIONS_S = (1.0, 4.0)
AUTO_STEPS_PER_S = 5000  # free-motion's control rate


# warm start-ups timed per key: this VM stalls for tens of milliseconds now and then, so the best
# of two was ~0.05 s apart from run to run; the median is reported next to the best
STARTUP_WARM_REPS = 5


def _warm_keys(out: dict, key: str, runs: list[tuple[float, float]]) -> None:
    """key_s (best wall), key_cpu_s (best CPU) and key_median_s (median wall) of the runs."""
    walls = sorted(w for w, _ in runs)
    out[f"{key}_s"] = walls[0]
    out[f"{key}_cpu_s"] = min(c for _, c in runs)
    out[f"{key}_median_s"] = statistics.median(walls)


def _best(cmd, env, reps=2) -> tuple[float, float]:
    runs = [_timed(cmd, env) for _ in range(reps)]
    return min(w for w, _ in runs), min(c for _, c in runs)


def bench_startup(out):
    """Wall and CPU time of a short `passivelink run` in a fresh process (trace, metrics, figure written).

    Cold: an empty Numba cache directory (NUMBA_CACHE_DIR); `run`'s default engine (auto) then
    interprets this 5,000-step run instead of compiling, and `--engine compiled` compiles the loop
    (startup_cold_compiled_s). Python's bytecode caches are left as they are (PYTHONPYCACHEPREFIX
    would be the way to empty them, but it also defeats Numba's own cache of its internal functions
    and makes every run ~3.5 s slower, so it measures the wrong thing), and written: the commands run
    without PYTHONDONTWRITEBYTECODE (set in some environments, e.g. this VM's shells; with it, and an
    editable install, passivelink's own modules are compiled from source in every process, ~0.1 s
    CPU of each start-up, which no installed package pays: pip compiles them at install). Warm: the
    same command again and with `--no-figure` (best of STARTUP_WARM_REPS each, their median in
    `*_median_s`). Each `*_s` key has a `*_cpu_s` twin: the best CPU time of the same runs. `run` draws its figure in a forked child on the other core
    (cli/output_process.py): the *_serial_s keys are the same warm runs with
    PASSIVELINK_OUTPUT_PROCESS=0, everything in one process, for the wall time that saves (its CPU
    time is not saved: the twins say what each costs; without a figure nothing is forked). Then, in a second empty cache, the compile-ahead the README recommends
    for one controller (`passivelink warmup -c proposed --parts run`) and the first `run` after it.

    The engine choice (auto_* keys, CPU seconds): `run --no-figure` on each engine at 5,000 and
    20,000 steps with the loop cached, fitted as fixed + steps x per-step; the compiled engine's extra
    fixed cost over the interpreter's is importing Numba and loading the cached loop, its cost on an
    empty cache adds the compile. The measured break-even (steps above which compiling is cheaper)
    is reported next to the one engine/choice.py's constants give.
    """
    exe = Path(sys.executable).parent / "passivelink"
    out["startup_command"] = "passivelink " + " ".join(STARTUP_RUN)
    # set in some environments (this VM's shells): then our own modules are compiled from source in
    # every process (~0.05 s CPU of each start-up); installed packages keep their .pyc
    base_env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    out["startup_bytecode_cache_written"] = True
    with tempfile.TemporaryDirectory() as d:
        env = dict(base_env, NUMBA_CACHE_DIR=str(Path(d) / "numba"))
        cmd = [str(exe), *STARTUP_RUN, "--out", str(Path(d) / "o")]
        runs = [_timed(cmd, env) for _ in range(1 + STARTUP_WARM_REPS)]
        out["startup_cold_s"], out["startup_cold_cpu_s"] = runs[0]
        _warm_keys(out, "startup_warm", runs[1:])
        _warm_keys(out, "startup_warm_no_figure", [_timed(cmd + ["--no-figure"], env) for _ in range(STARTUP_WARM_REPS)])
        out["startup_warm_reps"] = STARTUP_WARM_REPS
        serial = dict(env, PASSIVELINK_OUTPUT_PROCESS="0")
        out["startup_warm_serial_s"], out["startup_warm_serial_cpu_s"] = _best(cmd, serial)
        out["startup_warm_no_figure_serial_s"], out["startup_warm_no_figure_serial_cpu_s"] = _best(
            cmd + ["--no-figure"], serial)
        out["cli_help_s"], out["cli_help_cpu_s"] = _timed([str(exe), "--help"], env)
        # the compiled engine: compile into the (still empty of loops) cache, then the fit
        base = [str(exe), "run", "free-motion", "--no-figure", "--out", str(Path(d) / "a")]
        lengths = [["--set", f"simulation.duration_s={t:g}"] for t in AUTO_DURATIONS_S]
        out["startup_cold_compiled_s"], out["startup_cold_compiled_cpu_s"] = _timed(
            base + lengths[0] + ["--engine", "compiled"], env)
        fit = {}
        for engine in ("reference", "compiled"):
            fit[engine] = [_best(base + n + ["--engine", engine], env)[1] for n in lengths]
        steps = [t * AUTO_STEPS_PER_S for t in AUTO_DURATIONS_S]
        slope = {e: (c[1] - c[0]) / (steps[1] - steps[0]) for e, c in fit.items()}
        fixed = {e: c[0] - slope[e] * steps[0] for e, c in fit.items()}
        out["auto_reference_cpu_s_per_step"] = slope["reference"]
        out["auto_compiled_cpu_s_per_step"] = slope["compiled"]
        out["auto_numba_load_cpu_s"] = fixed["compiled"] - fixed["reference"]  # import + cached loop
        # of which importing Numba and registering the blocks (engine/choice.NUMBA_IMPORT_S; the rest is LOAD_S)
        probe = ("import time; t = time.process_time(); from passivelink.core.jitcache import configure_cache; "
                 "configure_cache(); import numba.core.registry; print(time.process_time() - t)")
        out["auto_numba_import_cpu_s"] = min(float(subprocess.run([sys.executable, "-c", probe], env=env, check=True,
                                                                  capture_output=True, text=True).stdout)
                                             for _ in range(2))
        out["auto_compile_cpu_s"] = out["startup_cold_compiled_cpu_s"] - fit["compiled"][0]
        gain = out["auto_interpret_extra_cpu_s_per_step"] = slope["reference"] - slope["compiled"]
        out["auto_break_even_steps_cached"] = out["auto_numba_load_cpu_s"] / gain
        out["auto_break_even_steps_not_cached"] = (out["auto_numba_load_cpu_s"] + out["auto_compile_cpu_s"]) / gain
    with tempfile.TemporaryDirectory() as d:
        env = dict(base_env, NUMBA_CACHE_DIR=str(Path(d) / "numba"))
        out["warmup_run_one_controller_s"], out["warmup_run_one_controller_cpu_s"] = _timed(
            [str(exe), "warmup", "-c", "proposed", "--parts", "run"], env)
        out["startup_first_run_after_warmup_s"], out["startup_first_run_after_warmup_cpu_s"] = _timed(
            [str(exe), *STARTUP_RUN, "--out", str(Path(d) / "o")], env)
    from passivelink.engine.choice import COSTS  # the constants the rule uses (imports no Numba)

    out["auto_rule_break_even_steps_cached"] = COSTS.break_even_steps(True)
    out["auto_rule_break_even_steps_not_cached"] = COSTS.break_even_steps(False)


README = HERE.parent / "README.md"
README_BEGIN = "<!-- benchmarks/run.py --startup-only --write-readme: begin (generated; do not edit by hand) -->"
README_END = "<!-- benchmarks/run.py --startup-only --write-readme: end -->"
README_KEYS = ("startup_cold_s", "startup_cold_cpu_s", "startup_cold_compiled_s", "startup_cold_compiled_cpu_s",
               "warmup_run_one_controller_s", "warmup_run_one_controller_cpu_s",
               "startup_first_run_after_warmup_s", "startup_first_run_after_warmup_cpu_s", "startup_warm_s",
               "startup_warm_cpu_s", "startup_warm_no_figure_s", "startup_warm_no_figure_cpu_s")
# the engine choice: measured (CPU) and the rule's (engine/choice.py), steps of one controller
README_AUTO_KEYS = ("auto_interpret_extra_cpu_s_per_step", "auto_numba_load_cpu_s", "auto_compile_cpu_s",
                    "auto_break_even_steps_cached", "auto_break_even_steps_not_cached",
                    "auto_rule_break_even_steps_cached", "auto_rule_break_even_steps_not_cached")


def render_readme(out: dict) -> str:
    """README's first-run section from one run's startup numbers; the numbers are kept beside it
    (an HTML comment) so tests/test_first_run_doc.py can check the text is this rendering of them."""
    rec = {k: round(out[k], 2) for k in README_KEYS}
    rec.update({k: (round(out[k] * 1e6, 1) if k.endswith("_per_step") else round(out[k], 2) if k.endswith("_s")
                    else int(round(out[k]))) for k in README_AUTO_KEYS})
    rec.update(date_utc=out["date_utc"], load_average_before=round(out["load_average_before"], 2),
               load_average_after=round(out["load_average_after"], 2), machine=out["machine"],
               bytecode_cache_written=out["startup_bytecode_cache_written"])
    return render_readme_text(rec)


def render_readme_text(rec: dict) -> str:
    cpu = {k: rec[k] for k in README_KEYS}
    a = {k: rec[k] for k in README_AUTO_KEYS}  # auto_interpret_extra_cpu_s_per_step recorded in us
    return "\n".join([
        README_BEGIN,
        f"<!-- measured: {json.dumps(rec, sort_keys=True)} -->",
        f"Measured on {rec['date_utc']} (`python benchmarks/run.py --startup-only --write-readme`; {rec['machine']}; "
        f"load average {rec['load_average_before']:.2f} before, {rec['load_average_after']:.2f} after), for "
        f"`passivelink {' '.join(STARTUP_RUN)}` (trace, metrics and figure written):",
        "",
        "| | wall | CPU |",
        "| --- | ---: | ---: |",
        f"| first run, empty cache (`--engine auto` interprets it) | {cpu['startup_cold_s']:.1f} s | "
        f"{cpu['startup_cold_cpu_s']:.1f} s |",
        f"| first run, empty cache, `--engine compiled --no-figure` (compiles `proposed`'s loop) | "
        f"{cpu['startup_cold_compiled_s']:.1f} s | {cpu['startup_cold_compiled_cpu_s']:.1f} s |",
        f"| `passivelink warmup -c proposed --parts run`, empty cache | {cpu['warmup_run_one_controller_s']:.1f} s | "
        f"{cpu['warmup_run_one_controller_cpu_s']:.1f} s |",
        f"| first run after that warm-up | {cpu['startup_first_run_after_warmup_s']:.1f} s | "
        f"{cpu['startup_first_run_after_warmup_cpu_s']:.1f} s |",
        f"| any later run | {cpu['startup_warm_s']:.1f} s | {cpu['startup_warm_cpu_s']:.1f} s |",
        f"| any later run, `--no-figure` | {cpu['startup_warm_no_figure_s']:.1f} s | "
        f"{cpu['startup_warm_no_figure_cpu_s']:.1f} s |",
        "",
        "The warm-up compiles `proposed`'s loops for both kinds of devices the built-in scenarios use (1 axis "
        "and 3 axes) and builds matplotlib's font cache; `passivelink warmup --parts run` (what `make` runs) "
        "does the same for every controller. CPU time is the process's own (user + system), which a loaded "
        "machine stretches less than the wall time."
        + ("" if rec.get("bytecode_cache_written", True) else
           " Python wrote no bytecode cache in this environment (PYTHONDONTWRITEBYTECODE), so passivelink's "
           "own modules were compiled from source in every process."),
        "",
        "`run` and `compare` default to `--engine auto` (engine/choice.py): the interpreter runs the very loop "
        "Numba compiles, bit for bit the same trace, so a run too short to pay for loading Numba runs interpreted "
        "and a longer one compiled. Measured in the same session (CPU, fresh processes, `run --no-figure` on both "
        f"engines at {AUTO_DURATIONS_S[0]:g} s and {AUTO_DURATIONS_S[1]:g} s of free-motion): interpreting costs "
        f"{a['auto_interpret_extra_cpu_s_per_step']:.0f} us per control step more than the compiled loop (the trace, "
        "metrics and file cost the same on both), importing Numba and loading the cached "
        f"loop {a['auto_numba_load_cpu_s']:.2f} s, compiling it {a['auto_compile_cpu_s']:.1f} s; so compiling pays "
        f"off above {a['auto_break_even_steps_cached']:,} steps (x controllers) when the loop is cached and above "
        f"{a['auto_break_even_steps_not_cached']:,} when it is not. The rule's constants put these at "
        f"{a['auto_rule_break_even_steps_cached']:,} and {a['auto_rule_break_even_steps_not_cached']:,} steps. The "
        "status line says which engine ran and why; metrics.json's provenance and the trace's info record it.",
        README_END])


def write_readme(out: dict) -> None:
    text = README.read_text()
    if README_BEGIN not in text or README_END not in text:
        raise SystemExit(f"{README}: markers {README_BEGIN!r} ... {README_END!r} not found")
    head, rest = text.split(README_BEGIN, 1)
    _, tail = rest.split(README_END, 1)
    README.write_text(head + render_readme(out) + tail)


FULL = dict(duration_s=20.0, ref_duration_s=20.0, pc_duration_s=2.0, batch_runs=1000, reps=5,
            mc_runs=10_000, mem_small_runs=1000, mem_big_runs=100_000, ndof_runs=200)
QUICK = dict(duration_s=20.0, ref_duration_s=2.0, pc_duration_s=0.5, batch_runs=100, reps=1,
             mc_runs=1000, mem_small_runs=100, mem_big_runs=0, ndof_runs=20)


DOC = HERE.parent / "docs" / "benchmarks.md"
DOC_BEGIN = "<!-- benchmarks/run.py --write-docs: begin (generated; do not edit by hand) -->"
DOC_END = "<!-- benchmarks/run.py --write-docs: end -->"
# the section of each workload (pinned-1khz keeps the original markers)
DOC_MARKERS = {
    "pinned-1khz": (DOC_BEGIN, DOC_END),
    "defaults": ("<!-- benchmarks/run.py --workload defaults --write-docs: begin (generated; do not edit by hand) -->",
                 "<!-- benchmarks/run.py --workload defaults --write-docs: end -->"),
}
WORKLOAD_TITLES = {"pinned-1khz": "pinned 1 kHz ideal-servo workload (the issue's goals)",
                   "defaults": "the scenario's 5 kHz sampled defaults (2 physics sub-steps)"}


def _mega(v):
    return f"{v / 1e6:.2f} M"


def _rate(v):
    return f"{v / 1e6:.2f} M" if v >= 1e6 else f"{v:,.0f}"


def _ms(v):
    return f"{v * 1e3:.3f} ms"


def _s(v):
    return f"{v:.2f} s"


def _mb(v):
    return f"{v:.0f} MB" if v is not None else "n/a"


def _ns(v):
    return f"{v:.1f} ns"


def _us(v):
    return f"{v:.2f} µs"


# (key, what, goal as text, goal test or None, format): the table of issue 14
GOALS = [
    ("compiled_batch_steps_per_s", "batch kernel, 1,000 runs, all threads (channel draws included)", "≥ 30 M",
     lambda o: o["compiled_batch_steps_per_s"] >= 30e6, _mega),
    ("compiled_batch_predrawn_channel_steps_per_s", "the same kernel, channels prepared in NumPy beforehand",
     "", None, _mega),
    ("batch_numpy_prepare_s_per_run", "that NumPy preparation, per run", "", None, _ms),
    ("batch_end_to_end_steps_per_s", "batch including its input preparation", "≥ 0.9 × kernel",
     lambda o: o["batch_end_to_end_steps_per_s"] >= 0.9 * o["compiled_batch_steps_per_s"], _mega),
    ("batch_prepare_s_per_run", "input preparation in Python, per run", "≤ 0.1 ms",
     lambda o: o["batch_prepare_s_per_run"] <= 1e-4, _ms),
    ("monte_carlo_10k_wall_s", "`run_sweep` of 10,000 seeds, fresh process, rows streamed to disk", "≤ 8 s",
     lambda o: o["monte_carlo_10k_wall_s"] <= 8.0, _s),
    ("monte_carlo_steps_per_s", "the same, steps per second", "", None, _mega),
    ("sweep_peak_memory_small_mb", "`sweep_peak_memory_mb` of a 1,000-run sweep (runs of sweep_memory_run_duration_s)",
     "flat", None, _mb),
    ("sweep_peak_memory_big_mb", "`sweep_peak_memory_mb` of a 100,000-run sweep (the same runs)", "flat (≤ 1.1 × 1k)",
     lambda o: o["sweep_peak_memory_big_mb"] <= 1.1 * o["sweep_peak_memory_small_mb"], _mb),
    ("sweep_peak_memory_mb", "peak RSS of the 10,000-run Monte Carlo (20 s runs)", "", None, _mb),
    ("startup_warm_s", "`run` (trace, metrics, figure), warm cache", "≤ 1.0 s",
     lambda o: o["startup_warm_s"] <= 1.0, _s),
    ("startup_warm_no_figure_s", "`run --no-figure`, warm cache", "≤ 0.6 s",
     lambda o: o["startup_warm_no_figure_s"] <= 0.6, _s),
    ("startup_cold_s", "`run`, empty Numba cache (compiles the loop)", "≤ 3 s",
     lambda o: o["startup_cold_s"] <= 3.0, _s),
    ("cli_help_s", "`passivelink --help`", "", None, _s),
    ("python_control_steps_per_s", "the peer: python-control `nlsys`, same model", "(reported)", None, _rate),
    ("reference_steps_per_s", "reference engine (interpreted), one run", "", None, _rate),
    ("compiled_single_steps_per_s", "compiled loop, one run, trace kept", "", None, _mega),
    ("compiled_batch_substeps_control_steps_per_s", "batch, sampled 5 kHz, 10 physics sub-steps: control steps",
     "", None, _mega),
    ("compiled_batch_substeps_physics_steps_per_s", "the same: physics steps", "", None, _mega),
    ("live_node_halves_compiled_us_per_period", "live: both halves compiled, per period", "", None, _us),
    ("live_node_period_python_us", "live: one node's whole period", "", None, _us),
    ("host_trivial_loop_steps_per_s", "host speed: the trivial delayed 1-DOF loop compiled, one core (bench_host)",
     "", None, _mega),
    ("host_python_loop_ns", "host speed: a pure-Python loop, per iteration (bench_host)", "", None, _ns),
]


def machine() -> str:
    model = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import numba

    return (f"{model}, {os.cpu_count()} cores visible; Python {platform.python_version()}, "
            f"NumPy {np.__version__}, Numba {numba.__version__}")


def render_doc(out: dict) -> str:
    """The generated part of docs/benchmarks.md from one run's output."""
    begin, end = DOC_MARKERS[out["workload_name"]]
    lines = [begin, "",
             f"## Latest run, {WORKLOAD_TITLES[out['workload_name']]}: {out['date_utc']}"
             + (" (--quick: NOT the full sizes)" if out["quick"] else ""), "",
             f"Machine: {out['machine']}. Load average {out['load_average_before']:.2f} before, "
             f"{out['load_average_after']:.2f} after (a shared machine: read throughputs with the load in mind).", "",
             f"Workload: {out['workload']}; rendering `{out['workload_rendering']}`, "
             f"{out['workload_physics_substeps']} physics sub-step(s) per control period; {out['workload_channel']}"
             f" (drawn in the batch kernel: {'yes' if out.get('monte_carlo_channel_drawn_in_kernel') else 'no'}). "
             f"Batch on {out['batch_threads']} threads; Monte Carlo: {out['monte_carlo_runs']:,} runs, "
             f"{out['monte_carlo_diverged_runs']} diverged. Memory sweeps: runs of "
             f"{out['sweep_memory_run_duration_s']:g} s. Command: `{out['command']}`.", "",
             "| key | what | goal | measured | met |", "| --- | --- | --- | ---: | --- |"]
    for key, what, goal, test, fmt in GOALS:
        if key not in out:
            lines.append(f"| `{key}` | {what} | {goal} | not measured | |")
            continue
        met = "" if test is None else ("yes" if test(out) else "**no**")
        cpu = f"{key[:-2]}_cpu_s" if key.endswith("_s") else None  # the start-up keys' CPU twins
        # and their medians (start-up keys: key_median_s; throughputs: the median repetition's rate)
        median = next((m for m in (f"{key[:-2]}_median_s", f"{key}_median") if m in out), None)
        extra = [f"CPU {fmt(out[cpu])}"] if cpu in out else []
        extra += [f"median {fmt(out[median])}"] if median in out else []
        value = fmt(out[key]) + (f" ({'; '.join(extra)})" if extra else "")
        lines.append(f"| `{key}` | {what} | {goal} | {value} | {met} |")
    lines += ["", f"`batch_end_to_end_steps_per_s` / kernel = "
                  f"{out['batch_end_to_end_steps_per_s'] / out['compiled_batch_steps_per_s']:.3f}; "
                  f"per CPU-second: kernel {_mega(out['compiled_batch_steps_per_cpu_s'])}; "
                  f"Monte Carlo {out['monte_carlo_cpu_s']:.1f} CPU-s. Bit-for-bit checks in this run: "
                  f"compiled = reference {out['compiled_matches_reference']}, python-control = reference "
                  f"{out['python_control_matches_reference']}, kernel-drawn = NumPy-prepared channels "
                  f"{out['batch_predrawn_matches_drawn']}.", "",
              f"Host speed in this run (bench_host): the trivial delayed loop "
              f"{_mega(out['host_trivial_loop_steps_per_s_before'])} before the other keys, "
              f"{_mega(out['host_trivial_loop_steps_per_s_after'])} after; the pure-Python loop "
              f"{_ns(out['host_python_loop_ns_before'])} and {_ns(out['host_python_loop_ns_after'])} an iteration. "
              f"The kernel makes {out['kernel_per_trivial_loop_step']:.3f} steps per core for each step of the "
              f"trivial loop (`kernel_per_trivial_loop_step`: the kernel's speed with the host's taken out).", ""]
    if "monte_carlo_chunks" in out:
        lines += [_sweep_note(out), ""]
    lines.append(end)
    return "\n".join(lines)


def _sweep_note(out: dict) -> str:
    """How the Monte Carlo was cut and what the memory sweeps added (bench_sweeps's extra keys)."""
    by_runs = out["sweep_growth_mb_by_runs"]
    grew = ", ".join(f"{int(r):,} runs +{mb:.0f} MB ({out['sweep_chunks_by_runs'][r]} chunks, "
                     f"{out['sweep_row_groups_by_runs'][r]} row groups)" for r, mb in by_runs.items())
    note = (f"Monte Carlo: {out['monte_carlo_chunks']} chunks of {out['monte_carlo_chunk_runs']} runs, "
            f"{_mega(out['monte_carlo_steps_per_cpu_s'])} steps per CPU-second, load {out['monte_carlo_load_before']:.2f} "
            f"before, {out['monte_carlo_load_after']:.2f} after. Sweep memory above the process after its warm-up "
            f"(imports, loaded kernel): {grew}")
    if "sweep_memory_bytes_per_run" in out:
        note += (f"; from {out['sweep_peak_memory_small_runs']:,} to {out['sweep_peak_memory_big_runs']:,} runs "
                 f"the peak grew {out['sweep_memory_bytes_per_run']:.0f} B per run")
    return note + "."


def write_doc(out: dict) -> None:
    text = DOC.read_text()
    begin, end = DOC_MARKERS[out["workload_name"]]
    if begin not in text or end not in text:
        raise SystemExit(f"{DOC}: markers {begin!r} ... {end!r} not found")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    DOC.write_text(head + render_doc(out) + tail)


NDOF_DOC_MARKERS = ("<!-- benchmarks/run.py n-DOF batch: begin (generated; do not edit by hand) -->",
                    "<!-- benchmarks/run.py n-DOF batch: end -->")
NDOF_DOC = HERE.parent / "docs" / "ndof.md"


def render_ndof_doc(out: dict) -> str:
    """The generated n-DOF batch section (the same in docs/benchmarks.md and docs/ndof.md)."""
    begin, end = NDOF_DOC_MARKERS
    return "\n".join([
        begin, "",
        f"Batch kernel, n-DOF workload, {out['date_utc']}" + (" (--quick: NOT the full sizes)" if out["quick"] else "")
        + f": {out['ndof_workload']}. Machine: {out['machine']}. Load average {out['load_average_before']:.2f} "
        f"before, {out['load_average_after']:.2f} after (a shared machine). Command: `{out['command']}`.", "",
        "| key | n | steps/s | steps per CPU-s |", "| --- | --- | ---: | ---: |",
        *(f"| `batch_steps_per_s_ndof{nd}` | {nd} | {_mega(out[f'batch_steps_per_s_ndof{nd}'])} | "
          f"{_mega(out[f'batch_steps_per_cpu_s_ndof{nd}'])} |" for nd in (1, 3)),
        "", f"n = 3 / n = 1: {out['batch_ndof3_over_ndof1']:.2f} in wall-clock steps/s, "
        f"{out['batch_steps_per_cpu_s_ndof3'] / out['batch_steps_per_cpu_s_ndof1']:.2f} per CPU-second (the ratio "
        "to read on a loaded machine: the wall-clock one depends on the CPU share each measurement got).", "", end])


def write_ndof_docs(out: dict) -> None:
    begin, end = NDOF_DOC_MARKERS
    for doc in (DOC, NDOF_DOC):
        text = doc.read_text()
        if begin not in text or end not in text:
            raise SystemExit(f"{doc}: markers {begin!r} ... {end!r} not found")
        head, rest = text.split(begin, 1)
        _, tail = rest.split(end, 1)
        doc.write_text(head + render_ndof_doc(out) + tail)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--quick", action="store_true", help="smaller sizes (monte_carlo_10k_wall_s is then NOT 10k runs)")
    ap.add_argument("--no-100k", action="store_true", help="skip the 100,000-run memory sweep (~2 min)")
    ap.add_argument("--mem-duration", type=float, default=0.0, metavar="S",
                    help="run length of the 1k and 100k memory sweeps (default: the workload's 20 s)")
    ap.add_argument("--workload", choices=sorted(WORKLOADS), default="pinned-1khz",
                    help="pinned-1khz (1 kHz ideal-servo, the issue's goals; default) or defaults "
                         "(the scenario's 5 kHz sampled control, 2 physics sub-steps)")
    ap.add_argument("--write-docs", action="store_true",
                    help="rewrite the generated section of docs/benchmarks.md with this run")
    ap.add_argument("--startup-only", action="store_true",
                    help="measure only the start-up keys (cold, warm, warm-up; ~1 min)")
    ap.add_argument("--write-readme", action="store_true",
                    help="rewrite README.md's generated first-run section with this run (needs --startup-only "
                         "or a full run)")
    ap.add_argument("--ndof-only", action="store_true",
                    help="measure only batch_steps_per_s_ndof1/_ndof3 (with --write-docs: only their sections)")
    args = ap.parse_args(argv)
    if args.startup_only and args.write_docs:
        ap.error("--write-docs needs the full run (docs/benchmarks.md lists every key); drop --startup-only")
    WORKLOAD["name"] = args.workload
    cfg = dict(QUICK if args.quick else FULL)
    if args.no_100k:
        cfg["mem_big_runs"] = 0
    if args.mem_duration:
        cfg["mem_duration_s"] = args.mem_duration
    out: dict = {"quick": args.quick, "sizes": cfg, "cpus": os.cpu_count(), "python": platform.python_version(),
                 "machine": machine(), "date_utc": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                 "load_average_before": os.getloadavg()[0],
                 "command": " ".join(["python benchmarks/run.py", *(argv if argv is not None else sys.argv[1:])])}
    if args.startup_only:
        bench_startup(out)
        out["load_average_after"] = os.getloadavg()[0]
        if args.write_readme:
            write_readme(out)
        _print(out, args.json)
        return 0
    if args.ndof_only:
        bench_ndof(cfg, out)
        out["load_average_after"] = os.getloadavg()[0]
        if args.write_docs:
            write_ndof_docs(out)
        _print(out, args.json)
        return 0
    describe_workload(out)
    if args.quick:
        out["note"] = (f"--quick: batch over {cfg['batch_runs']} runs, Monte Carlo of {cfg['mc_runs']} runs "
                       "(not 10,000), shorter reference and python-control runs")
    bench_host(out, "before")
    bench_engines(cfg, out)
    bench_live_node(cfg, out)
    bench_sweeps(cfg, out)
    bench_startup(out)
    bench_ndof(cfg, out)
    bench_host(out, "after")
    out["load_average_after"] = os.getloadavg()[0]
    if args.write_docs:
        write_doc(out)
        write_ndof_docs(out)
    if args.write_readme:
        write_readme(out)
    _print(out, args.json)
    return 0


def _print(out: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(out, indent=2))
    else:
        for k, v in out.items():
            print(f"{k:36s} {v:,.4g}" if isinstance(v, float) else f"{k:36s} {v}")


if __name__ == "__main__":
    raise SystemExit(main())
