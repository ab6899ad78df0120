"""Where the batch kernel's time goes, per run, on one thread (issue 14, "Kernel").

    python benchmarks/kernel_parts.py [--runs N] [--workload pinned-1khz|defaults] [--cpu] [--json]

Times, on one Numba thread, with the workload of benchmarks/run.py (proposed, random-delay-loss,
20 s runs): the whole batch kernel per run (engine/batch.py: channel draws, loop, metrics), the
same kernel on a channel prepared beforehand (the difference: the channel drawn in the kernel),
and its parts called on their own: the run's channel drawn in compiled code (channel/batch.py
sample_run_channel, through kernel_run_channel: its Python call and allocations included), the
loop of one run with its trace buffer (engine/compiled.py), and the single-pass metrics over that trace (analysis/metrics.metric_vector).
Then the kernel on every thread, and the reference point of issue 14: a trivial delayed 1-DOF
loop (a mass-spring-damper coupled to a copy of itself through a ring buffer of delayed
positions, one multiply-add chain per step) compiled with Numba, per core.
Each figure is the best of --reps repetitions. Not a test: nothing asserts.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


CPU_TIME = {"on": False}  # --cpu: time by process CPU time (all threads), not wall time


def best(fn, reps):
    """Smallest time of `reps` calls: wall, or (--cpu) the process's CPU time, which a loaded
    machine inflates less (another process's share of the core is not counted)."""
    clock = time.process_time if CPU_TIME["on"] else time.perf_counter
    t = float("inf")
    for _ in range(reps):
        t0 = clock()
        fn()
        t = min(t, clock() - t0)
    return t


def trivial_loop():
    from numba import njit, prange

    @njit(nogil=True, cache=True)
    def one(n, delay, dt):
        ring = np.zeros(delay + 1)
        x, v = 0.0, 0.0
        xs, vs = 0.0, 0.0
        k, b, m = 400.0, 2.0, 0.5
        for i in range(n):
            xd = ring[i % (delay + 1)]  # the position sent `delay` steps ago
            ring[i % (delay + 1)] = x
            f = k * (xd - xs) + b * (0.0 - vs)
            vs += dt * f / m
            xs += dt * vs
            fm = 1.0 - k * (x - xs) - b * v
            v += dt * fm / m
            x += dt * v
        return x + xs

    @njit(nogil=True, parallel=True, cache=True)
    def many(runs, n, delay, dt, out):
        for r in prange(runs):
            out[r] = one(n, delay, dt)

    return one, many


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--workload", default="pinned-1khz")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--cpu", action="store_true", help="CPU time instead of wall time (a loaded machine)")
    args = ap.parse_args(argv)
    CPU_TIME["on"] = args.cpu
    import numba

    import run as bench
    from passivelink.analysis.metrics import metric_vector
    from passivelink.channel.batch import kernel_run_channel
    from passivelink.controllers import get_controller
    from passivelink.core import layout as L
    from passivelink.engine.batch import ChunkSpec, metric_vector_jit, prepare_chunk, run_inputs, simulate_batch
    from passivelink.engine.compiled import simulate_arrays_compiled
    from passivelink.engine.prepare import prepare

    bench.WORKLOAD["name"] = args.workload
    sc = bench.workload(20.0)
    n = sc.n_steps
    threads = numba.get_num_threads()
    out = {"workload": args.workload, "clock": "process CPU time" if args.cpu else "wall", "steps_per_run": n, "runs": args.runs, "threads": threads,
           "load_average_before": os.getloadavg()[0]}
    simulate_batch([bench.workload(0.01)], ["proposed"])  # load the kernel
    spec = ChunkSpec(points=(sc,), runs=tuple((0, "proposed", s) for s in range(1, args.runs + 1)))
    inputs = prepare_chunk(spec)
    numba.set_num_threads(1)
    t = best(lambda: run_inputs(inputs), args.reps)
    out["kernel_1thread_us_per_run"] = t / args.runs * 1e6
    # the same kernel on channels prepared beforehand (one row shared by every run, so it stays in
    # cache like a drawn one): the difference is what drawing the channel costs inside the kernel
    shared = prepare_chunk(ChunkSpec(points=(sc,), runs=tuple((0, "proposed", 1) for _ in range(args.runs)),
                                     draw_in_kernel=False))
    run_inputs(shared)
    t = best(lambda: run_inputs(shared), args.reps)
    out["kernel_prepared_channel_1thread_us_per_run"] = t / args.runs * 1e6
    out["channel_draw_in_kernel_us_per_run"] = (out["kernel_1thread_us_per_run"]
                                                - out["kernel_prepared_channel_1thread_us_per_run"])
    # the parts, one run each (seed 1), averaged over 20 calls per repetition
    kernel_run_channel(sc, 1, int(inputs.ring_n[0]), n)
    t = best(lambda: [kernel_run_channel(sc, s, int(inputs.ring_n[0]), n) for s in range(20)], args.reps)
    out["channel_draw_us_per_run"] = t / 20 * 1e6  # includes a few us of Python around the call
    inp = prepare(sc, "proposed")
    simulate_arrays_compiled(inp)
    t = best(lambda: [simulate_arrays_compiled(inp) for _ in range(20)], args.reps)
    out["loop_with_trace_us_per_run"] = t / 20 * 1e6
    arr, diverged = simulate_arrays_compiled(inp)
    m = sc.metrics
    ctrl = get_controller("proposed")
    margs = (ctrl.passivity_code, float(inp.params[L.P_DT]), m.contact_threshold_N, m.free_motion_guard_s,
             m.energy_eps_J, m.power_eps_W, m.chatter_threshold_N, m.hf_cutoff_hz)
    metric_vector_jit(arr, diverged, *margs)
    t = best(lambda: [metric_vector_jit(arr, diverged, *margs) for _ in range(20)], args.reps)
    out["metrics_us_per_run"] = t / 20 * 1e6
    out["trace_columns"] = arr.shape[1]
    parts = out["channel_draw_us_per_run"] + out["loop_with_trace_us_per_run"] + out["metrics_us_per_run"]
    out["parts_sum_us_per_run"] = parts
    out["loop_only_steps_per_s_1thread"] = n / (out["loop_with_trace_us_per_run"] * 1e-6)
    out["kernel_steps_per_s_1thread"] = n / (out["kernel_1thread_us_per_run"] * 1e-6)
    numba.set_num_threads(threads)
    t = best(lambda: run_inputs(inputs), args.reps)
    out["kernel_all_threads_steps_per_s"] = n * args.runs / t
    # the trivial delayed 1-DOF loop: one core, then all threads
    one, many = trivial_loop()
    delay = 100
    one(1000, delay, 1e-3)
    t = best(lambda: one(n * 10, delay, 1e-3), args.reps)
    out["trivial_loop_steps_per_s_1core"] = n * 10 / t
    res = np.zeros(args.runs)
    many(2, 1000, delay, 1e-3, res[:2])
    t = best(lambda: many(args.runs, n, delay, 1e-3, res), args.reps)
    out["trivial_loop_steps_per_s_all_threads"] = n * args.runs / t
    out["load_average_after"] = os.getloadavg()[0]
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for k, v in out.items():
            print(f"{k:40s} {v:,.4g}" if isinstance(v, float) else f"{k:40s} {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
