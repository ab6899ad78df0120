"""One Monte Carlo sweep in a fresh process; prints wall time and peak memory as JSON.

Run by benchmarks/run.py so that the peak resident memory (ru_maxrss) belongs to this sweep alone:
`python benchmarks/sweep_child.py RUNS DURATION_S OUT_DIR`. The sweep is the `proposed` controller
on the built-in `random-delay-loss` scenario, seeds 1..RUNS, results written to OUT_DIR.
"""

from __future__ import annotations

import json
import resource
import sys
import time
from pathlib import Path


def main() -> None:
    runs, duration, out = int(sys.argv[1]), float(sys.argv[2]), Path(sys.argv[3])
    t_start = time.perf_counter()
    from passivelink.analysis.metrics import M_DIVERGED
    from passivelink.scenario.loader import load_raw
    from passivelink.sweep.results import write_results
    from passivelink.sweep.runner import plan_sweep, run_sweep

    raw = load_raw("random-delay-loss")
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
                      "diverged": int(res.metrics[:, M_DIVERGED].sum())}))


if __name__ == "__main__":
    main()
