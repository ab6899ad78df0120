"""One Monte Carlo sweep in a fresh process; prints wall time and peak memory as JSON.

Run by benchmarks/run.py so that the peak resident memory belongs to this sweep alone (after a
warm-up that loads the compiled kernel, the peak mark VmHWM is reset; ru_maxrss, which includes
imports and any compilation, is reported too):
`python benchmarks/sweep_child.py RUNS DURATION_S DT_S OUT_DIR`. The sweep is the `proposed`
controller on the built-in `random-delay-loss` scenario at control period DT_S, seeds 1..RUNS,
results written to OUT_DIR.
"""

from __future__ import annotations

import json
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
    runs, duration, dt, out = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), Path(sys.argv[4])
    t_start = time.perf_counter()
    from passivelink.analysis.metrics import M_DIVERGED
    from passivelink.scenario.loader import load_raw
    from passivelink.sweep.results import write_results
    from passivelink.sweep.runner import plan_sweep, run_sweep

    raw = load_raw("random-delay-loss")
    # Warm-up: load (or, if the sources changed, compile) the kernel before anything is timed.
    raw["simulation"] = dict(raw["simulation"], dt_s=dt)
    warm = dict(raw, simulation=dict(raw["simulation"], duration_s=0.01))
    run_sweep(plan_sweep(warm, [], ["proposed"], 2))
    rss_warm = _vm("VmRSS")
    reset = _reset_peak()
    raw["simulation"]["duration_s"] = duration
    plan = plan_sweep(raw, [], ["proposed"], runs)
    c0 = time.process_time()
    res = run_sweep(plan)
    cpu = time.process_time() - c0
    write_results(res, out)
    total = time.perf_counter() - t_start
    rss_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kilobytes on Linux
    print(json.dumps({"runs": res.n_done, "steps": res.steps, "sweep_wall_s": res.wall_s, "sweep_cpu_s": cpu,
                      "process_wall_s": total, "peak_rss_mb": rss_kb / 1024.0,
                      "rss_after_warmup_mb": rss_warm / 1024.0,
                      "sweep_peak_rss_mb": _vm("VmHWM") / 1024.0 if reset else None,
                      "diverged": int(res.metrics[:, M_DIVERGED].sum())}))


if __name__ == "__main__":
    main()
