"""Compile cost of the batch kernels on an empty Numba cache, one fresh process per kernel.

    python benchmarks/compile_batch.py [--src PATH] [--case direct-1 ...] [--json]

For each case (controller, axes) a child process gets its own empty NUMBA_CACHE_DIR and
PYTHONPATH=PATH (default: this tree's src/, so another tree's src/ measures that tree), prepares a
one-run chunk of a 10 ms scenario and reports, in CPU seconds (time.process_time, all threads of the
child) and wall seconds: `schedules` (the first ensure_schedules: compiles channel/batch.fill_schedules)
and `kernel` (the first run_inputs: compiles the kernel and everything it inlines, then runs 10 ms of
simulated time, which is nothing next to the compile). The load average is reported with each case;
run the two trees back to back to compare them.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# case -> (scenario, overrides, controller): the paired benchmark's 1-DOF workload and run.py's
# n-DOF one (benchmarks/run.py NDOF_WORKLOAD), made 10 ms long
CASES = {
    "direct-1": ("random-delay-loss", [], "direct"),
    "proposed-1": ("random-delay-loss", [], "proposed"),
    "proposed-3": ("oblique-wall-200ms", ['passivity.mode="vector"'], "proposed"),
}

CHILD = r"""
import json, os, sys, time
case = json.loads(sys.argv[1])
t0, w0 = time.process_time(), time.perf_counter()
from passivelink.engine.batch import ChunkSpec, ensure_schedules, prepare_chunk, run_inputs
from passivelink.scenario.loader import load_scenario
sc = load_scenario(case["scenario"], ["simulation.duration_s=0.01"] + case["sets"])
inp = prepare_chunk(ChunkSpec(points=(sc,), runs=((0, case["controller"], 1),)))
t1, w1 = time.process_time(), time.perf_counter()
ensure_schedules(inp)
t2, w2 = time.process_time(), time.perf_counter()
res = run_inputs(inp)
t3, w3 = time.process_time(), time.perf_counter()
print(json.dumps({"import_prepare_cpu_s": t1 - t0, "schedules_cpu_s": t2 - t1, "kernel_cpu_s": t3 - t2,
                  "kernel_wall_s": w3 - w2, "rows": int(res.rows[0]),
                  "cache_files": sum(len(f) for _, _, f in os.walk(os.environ["NUMBA_CACHE_DIR"]))}))
"""


def measure(case: str, src: Path) -> dict:
    scenario, sets, controller = CASES[case]
    with tempfile.TemporaryDirectory(prefix="passivelink-compile-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=str(src))
        load0 = os.getloadavg()[0]
        out = subprocess.run([sys.executable, "-c", CHILD,
                              json.dumps({"scenario": scenario, "sets": sets, "controller": controller})],
                             env=env, capture_output=True, text=True, check=True)
        res = json.loads(out.stdout.strip().splitlines()[-1])
    res.update(case=case, src=str(src), load_before=load0, load_after=os.getloadavg()[0])
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--src", type=Path, default=ROOT / "src", help="the src/ folder of the tree to measure")
    ap.add_argument("--case", action="append", choices=sorted(CASES), help="default: every case")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = [measure(c, args.src.resolve()) for c in (args.case or list(CASES))]
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    for r in rows:
        print(f"{r['case']:<11} kernel {r['kernel_cpu_s']:6.1f} CPU-s ({r['kernel_wall_s']:5.1f} s wall), "
              f"schedules {r['schedules_cpu_s']:5.1f} CPU-s, load {r['load_before']:.1f}-{r['load_after']:.1f}  "
              f"[{r['src']}]")


if __name__ == "__main__":
    main()
