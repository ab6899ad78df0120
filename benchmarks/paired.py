"""Batch throughput of this tree against a base revision, paired in one process.

    python benchmarks/paired.py [--base REV] [--runs 100] [--rounds 20] [--threads N] [--json]

Why paired: this machine's speed drifts by up to 2x over seconds (a shared VM: the same cached
machine code runs a 20 s `proposed` run in 1.2 ms in one process and 2.1 ms in the next), so two
`benchmarks/run.py` runs minutes apart cannot tell a 10 % regression from noise. Here both trees
are imported into one process -- the base revision as the package `passivelink_base`, extracted
from git -- and their batch kernels run alternately, same workload as run.py (the `proposed`
controller on `random-delay-loss` lengthened to 20 s, one run per seed), so a slow phase of the
machine hits both. Reported: the best and median steps/s of each and the median of the per-round
ratios this/base (the number to read).

The base is compiled first in a subprocess that imports only the base, so its machine code is what
that revision produces on its own (this tree raises LLVM's inlining threshold for its process,
core/jit.py; the base must not profit from it).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BASE_NAME = "passivelink_base"


def extract_base(rev: str, dest: Path) -> Path:
    """Write revision `rev` of src/passivelink into dest/passivelink_base (imports renamed)."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "src/passivelink"],
                             check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    pkg = dest / BASE_NAME
    (dest / "src" / "passivelink").rename(pkg)
    for path in pkg.rglob("*.py"):
        text = path.read_text()
        new = re.sub(r"\bpassivelink(?=[.\"'])", BASE_NAME, text)
        if new != text:
            path.write_text(new)
    return dest


def make_runner(pkg: str, runs: int, end_to_end: bool = False):
    """Prepared batch inputs of the workload in package `pkg`; returns a callable running them
    (end_to_end: a callable preparing and running them, what a sweep chunk costs)."""
    loader = __import__(f"{pkg}.scenario.loader", fromlist=["load_scenario"])
    batch = __import__(f"{pkg}.engine.batch", fromlist=["ChunkSpec"])
    sc = loader.load_scenario("random-delay-loss", ["simulation.duration_s=20"])

    def spec(n):
        return batch.ChunkSpec(points=(sc,), runs=tuple((0, "proposed", s) for s in range(n)))

    batch.run_inputs(batch.prepare_chunk(spec(2)))  # compile or load from the cache
    inputs = batch.prepare_chunk(spec(runs))
    batch.run_inputs(inputs)
    if end_to_end:
        chunk = spec(runs)
        return lambda: batch.run_inputs(batch.prepare_chunk(chunk))
    return lambda: batch.run_inputs(inputs)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default="53b5fec", help="git revision to compare with (default: 0.1.0's last commit)")
    ap.add_argument("--runs", type=int, default=100, help="runs per batch call")
    ap.add_argument("--rounds", type=int, default=20, help="alternations")
    ap.add_argument("--threads", type=int, default=0, help="Numba threads (0: all)")
    ap.add_argument("--end-to-end", action="store_true",
                    help="time preparing the inputs too (prepare_chunk + run_inputs), not the kernel alone")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--_compile-base", dest="compile_base", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    import warnings

    warnings.simplefilter("ignore")
    if args.compile_base:  # the subprocess: the base alone
        sys.path.insert(0, args.compile_base)
        make_runner(BASE_NAME, 2)
        return 0
    import numpy as np

    with tempfile.TemporaryDirectory() as tmp:
        base_dir = extract_base(args.base, Path(tmp))
        subprocess.run([sys.executable, __file__, "--_compile-base", str(base_dir)], check=True,
                       env={**os.environ, "PYTHONWARNINGS": "ignore"})
        sys.path.insert(0, str(base_dir))
        import numba

        if args.threads:
            numba.set_num_threads(args.threads)
        base = make_runner(BASE_NAME, args.runs, args.end_to_end)
        this = make_runner("passivelink", args.runs, args.end_to_end)
        rates = {"base": [], "this": []}
        cpu_rates = {"base": [], "this": []}  # steps per CPU-second of the process (all its threads)
        load0 = os.getloadavg()[0]
        for i in range(args.rounds):
            order = (("base", base), ("this", this)) if i % 2 == 0 else (("this", this), ("base", base))
            for name, fn in order:
                t0, c0 = time.perf_counter(), time.process_time()
                res = fn()
                rates[name].append(res.steps / (time.perf_counter() - t0))
                cpu_rates[name].append(res.steps / (time.process_time() - c0))
    b, t = np.array(rates["base"]), np.array(rates["this"])
    bc, tc = np.array(cpu_rates["base"]), np.array(cpu_rates["this"])
    out = {"base": args.base, "end_to_end": args.end_to_end, "runs": args.runs, "rounds": args.rounds, "threads": numba.get_num_threads(),
           "base_best_steps_per_s": float(b.max()), "base_median_steps_per_s": float(np.median(b)),
           "this_best_steps_per_s": float(t.max()), "this_median_steps_per_s": float(np.median(t)),
           "ratio_median": float(np.median(t / b)), "ratio_of_best": float(t.max() / b.max()),
           "base_median_steps_per_cpu_s": float(np.median(bc)), "this_median_steps_per_cpu_s": float(np.median(tc)),
           "cpu_ratio_median": float(np.median(tc / bc)), "load_before": load0, "load_after": os.getloadavg()[0]}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        what = "batch incl. input preparation" if args.end_to_end else "batch kernel"
        print(f"{what}, {out['threads']} threads, {args.runs} runs x {args.rounds} rounds: base {args.base} best "
              f"{b.max() / 1e6:.2f} M steps/s (median {np.median(b) / 1e6:.2f}); this tree best {t.max() / 1e6:.2f} "
              f"(median {np.median(t) / 1e6:.2f}); paired ratio this/base median {out['ratio_median']:.3f}; per "
              f"CPU-s median base {np.median(bc) / 1e6:.2f} M, this {np.median(tc) / 1e6:.2f} M, ratio "
              f"{out['cpu_ratio_median']:.3f}; load {load0:.1f}-{out['load_after']:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
