"""passivelink benchmarks: engine throughput, Monte Carlo wall time, start-up, sweep memory.

    python benchmarks/run.py [--json] [--quick]

Workload (issue 4): the `proposed` controller on the built-in `random-delay-loss` scenario
(uniform 50-150 ms delay and 10 % Bernoulli loss each way) lengthened to 20 s at 1 kHz.
Measured, side by side in one process:
  reference_steps_per_s        the reference engine (engine/loop.py interpreted), one run
  compiled_single_steps_per_s  the compiled loop on one run (engine/compiled.py), trace kept
  compiled_batch_steps_per_s   the batch kernel over 1,000 runs (seeds) on all cores, metrics
                               computed in place; inputs prepared beforehand (timed separately)
  compiled_batch_substeps_control_steps_per_s / _physics_steps_per_s
                               the batch with sampled control at 5 kHz and 10 physics sub-steps
                               per control period (4 s runs: the same 20,000 control steps),
                               per control step and per physics step
  python_control_steps_per_s   the same model as a python-control discrete-time nlsys
                               (benchmarks/pycontrol_model.py; checked equal to the reference)
In fresh processes:
  monte_carlo_10k_wall_s       `run_sweep` of 10,000 seeds of the workload, inputs included
  sweep_peak_memory_mb         peak RSS of that process; also of a 1,000-run sweep (flatness)
  startup_cold_s / _warm_s     wall time of `passivelink run free-motion --set
                               simulation.duration_s=1` (trace, metrics and figure written).
                               Cold: empty Numba cache (fresh NUMBA_CACHE_DIR), so the loop is
                               compiled; warm: the same command again (see bench_startup).
  live_node_halves_compiled_us_per_period
                               both halves of a live period (master + slave, engine/period.py,
                               compiled) called from Python as the live node calls them
  live_node_period_python_us   one node's whole period (socket drain, device, safety, packet,
                               log) without waiting, on a socket that delivers nothing
Numba compile time is excluded from every throughput and reported as compile_*_s.
--quick shrinks the sizes (say so in the output) for a fast check. Not a test: nothing asserts.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


CPU = {}  # name -> CPU seconds (all threads) of the best repetition


def best_of(fn, reps, name=None):
    """Smallest wall time of `reps` calls (the machine is shared; the minimum is the least noisy).

    The CPU time of that call (process_time: all threads) is kept in CPU[name]: on a loaded
    machine steps per CPU-second x cores says what an idle one would reach.
    """
    best = (float("inf"), 0.0)
    out = None
    for _ in range(reps):
        c0, t0 = time.process_time(), time.perf_counter()
        out = fn()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        best = min(best, (wall, cpu))
    if name:
        CPU[name] = best[1]
    return best[0], out


def workload(duration_s, overrides=()):
    from passivelink.scenario.loader import load_scenario

    return load_scenario("random-delay-loss", [f"simulation.duration_s={duration_s:g}", *overrides])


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
    out["batch_prepare_s_per_run"] = t_prep / runs
    out["batch_end_to_end_steps_per_s"] = res.steps / (t + t_prep)
    out["batch_over_reference"] = out["compiled_batch_steps_per_s"] / out["reference_steps_per_s"]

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
        proc = subprocess.run([sys.executable, str(HERE / "sweep_child.py"), str(runs), str(duration_s), d],
                              capture_output=True, text=True, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def bench_sweeps(cfg, out):
    small = sweep_child(cfg["mem_small_runs"], cfg["duration_s"])
    big = sweep_child(cfg["mc_runs"], cfg["duration_s"])
    out["monte_carlo_runs"] = big["runs"]
    out["monte_carlo_10k_wall_s"] = big["sweep_wall_s"]
    out["monte_carlo_steps_per_s"] = big["steps"] / big["sweep_wall_s"]
    out["monte_carlo_cpu_s"] = big["sweep_cpu_s"]
    out["monte_carlo_process_wall_s"] = big["process_wall_s"]
    out["sweep_peak_memory_mb"] = big["sweep_peak_rss_mb"]  # peak RSS during the sweep (process total)
    out["sweep_process_maxrss_mb"] = big["peak_rss_mb"]  # including imports and warm-up
    out["sweep_rss_before_mb"] = big["rss_after_warmup_mb"]
    out["sweep_peak_memory_small_mb"] = small["sweep_peak_rss_mb"]
    out["sweep_peak_memory_small_runs"] = small["runs"]


def bench_startup(out):
    """Wall time of a short `passivelink run` in a fresh process (trace, metrics, figure written).

    Cold: an empty Numba cache directory (NUMBA_CACHE_DIR), so the loop is compiled. Python's
    bytecode caches are left as they are (PYTHONPYCACHEPREFIX would be the way to empty them, but
    it also defeats Numba's own cache of its internal functions and makes every run ~3.5 s slower,
    so it measures the wrong thing). Warm: the same command again.
    """
    exe = Path(sys.executable).parent / "passivelink"
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(d) / "numba"))
        cmd = [str(exe), "run", "free-motion", "--set", "simulation.duration_s=1", "--out", str(Path(d) / "o")]
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            subprocess.run(cmd, env=env, check=True, capture_output=True)
            times.append(time.perf_counter() - t0)
        out["startup_cold_s"] = times[0]
        out["startup_warm_s"] = min(times[1:])
        nofig = []
        for _ in range(2):
            t0 = time.perf_counter()
            subprocess.run(cmd + ["--no-figure"], env=env, check=True, capture_output=True)
            nofig.append(time.perf_counter() - t0)
        out["startup_warm_no_figure_s"] = min(nofig)
        t0 = time.perf_counter()
        subprocess.run([str(exe), "--help"], env=env, check=True, capture_output=True)
        out["cli_help_s"] = time.perf_counter() - t0


FULL = dict(duration_s=20.0, ref_duration_s=20.0, pc_duration_s=2.0, batch_runs=1000, reps=3,
            mc_runs=10_000, mem_small_runs=1000)
QUICK = dict(duration_s=20.0, ref_duration_s=2.0, pc_duration_s=0.5, batch_runs=100, reps=1,
             mc_runs=1000, mem_small_runs=100)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--quick", action="store_true", help="smaller sizes (monte_carlo_10k_wall_s is then NOT 10k runs)")
    args = ap.parse_args(argv)
    cfg = QUICK if args.quick else FULL
    out: dict = {"quick": args.quick, "sizes": cfg, "cpus": os.cpu_count(), "python": platform.python_version(),
                 "load_average_before": os.getloadavg()[0]}
    if args.quick:
        out["note"] = (f"--quick: batch over {cfg['batch_runs']} runs, Monte Carlo of {cfg['mc_runs']} runs "
                       "(not 10,000), shorter reference and python-control runs")
    bench_engines(cfg, out)
    bench_live_node(cfg, out)
    bench_sweeps(cfg, out)
    bench_startup(out)
    out["load_average_after"] = os.getloadavg()[0]
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for k, v in out.items():
            print(f"{k:36s} {v:,.4g}" if isinstance(v, float) else f"{k:36s} {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
