"""One Monte Carlo sweep in a fresh process; prints wall time and peak memory as JSON.

Run by benchmarks/run.py so that the peak resident memory belongs to this sweep alone (after a
warm-up that loads the compiled kernel, the peak mark VmHWM is reset; ru_maxrss, which includes
imports and any compilation, is reported too):
`python benchmarks/sweep_child.py RUNS DURATION_S WORKLOAD OUT_DIR`. The sweep is the `proposed`
controller on the built-in `random-delay-loss` scenario with WORKLOAD's overrides (benchmarks/run.py
WORKLOADS: pinned-1khz or defaults), seeds 1..RUNS,
results streamed to OUT_DIR as `passivelink sweep` does (sweep/results.ResultsWriter).
"""

from __future__ import annotations

import json
import os
import resource
import sys
import time
from pathlib import Path


def _vm(field: str) -> float:
    """A /proc/self/status memory field [kB] (Linux)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return float(line.split()[1])
    return float("nan")


def _reset_peak() -> bool:
    """Reset the kernel's peak-RSS mark (VmHWM) so it measures the sweep alone."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def main() -> None:
    runs, duration, name, out = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3], Path(sys.argv[4])
    t_start = time.perf_counter()
    load_before = os.getloadavg()[0]
    from run import WORKLOADS
    from passivelink.scenario.loader import load_raw
    from passivelink.sweep.results import ResultsWriter, write_results
    from passivelink.sweep.runner import chunk_bounds, plan_sweep, run_sweep

    raw = load_raw("random-delay-loss", WORKLOADS[name])
    # Warm-up: load (or, if the sources changed, compile) the kernel before anything is timed.
    warm = dict(raw, simulation=dict(raw["simulation"], duration_s=0.01))
    run_sweep(plan_sweep(warm, [], ["proposed"], 2))
    rss_warm = _vm("VmRSS")
    reset = _reset_peak()
    raw["simulation"]["duration_s"] = duration
    plan = plan_sweep(raw, [], ["proposed"], runs)
    c0 = time.process_time()
    with ResultsWriter(plan, out) as writer:  # as `passivelink sweep`: rows streamed to disk per chunk
        res = run_sweep(plan, sink=writer)
        writer.close(res)
    cpu = time.process_time() - c0
    write_results(res, out)  # summary.json (read back from the file)
    total = time.perf_counter() - t_start
    rss_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kilobytes on Linux
    import pyarrow.parquet as pq

    bounds = chunk_bounds(plan)  # as run_sweep cut this sweep (all threads)
    peak = _vm("VmHWM") / 1024.0 if reset else None
    print(json.dumps({"runs": res.n_done, "steps": res.steps, "sweep_wall_s": res.wall_s, "sweep_cpu_s": cpu,
                      "process_wall_s": total, "peak_rss_mb": rss_kb / 1024.0,
                      "rss_after_warmup_mb": rss_warm / 1024.0,
                      "sweep_peak_rss_mb": peak,
                      # what the sweep itself added to the process (imports and the kernel are in the warm-up)
                      "sweep_growth_mb": None if peak is None else peak - rss_warm / 1024.0,
                      "chunks": len(bounds), "chunk_runs": bounds[0][1] - bounds[0][0],
                      "row_groups": pq.ParquetFile(out / "results.parquet").metadata.num_row_groups,
                      "load_before": load_before, "load_after": os.getloadavg()[0],
                      "diverged": int(res.metric("diverged").sum())}))


if __name__ == "__main__":
    main()
