"""Where the batch kernel's instructions spend their time, on a machine without hardware counters.

    python benchmarks/profile_kernel.py [--runs N] [--top K] [--show S] [--workload pinned-1khz|defaults]

This VM exposes no performance counters (`perf stat` shows no cycles or instructions), but `perf
record -e cpu-clock` samples the instruction pointer on a timer. Numba's machine code has no
symbols, so the child process (this script with --child) runs the 1-DOF batch kernel on one thread
and, before it exits, copies its executable anonymous memory (the JIT code) to files; the parent
then histograms the sampled addresses, disassembles the code with objdump and prints the hottest
256-byte regions and the instructions of the S hottest ones (--show, default 1), each with its
sample count.

How to read it: a timer sample lands on the instruction the core is waiting to retire, so samples
pile up just after long-latency work (a division, a load that waits for a store) on the chain of
dependent operations the period is bound by -- the hot region is where that chain runs, not
necessarily what costs instructions. Constants in the code (p[...] offsets as displacements:
8 x the index in core/layout) tell which block an instruction belongs to.
Needs perf and objdump (binutils) on PATH. Not a test: nothing asserts.
"""

from __future__ import annotations

import argparse
import collections
import ctypes
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def child(runs: int, workload: str, out_dir: Path) -> None:
    """Run the kernel (compiled or loaded first), then dump the process's executable anonymous maps."""
    import numba

    import run as bench
    from passivelink.engine.batch import ChunkSpec, prepare_chunk, run_inputs, simulate_batch

    bench.WORKLOAD["name"] = workload
    sc = bench.workload(20.0)
    simulate_batch([bench.workload(0.01)], ["proposed"])
    inputs = prepare_chunk(ChunkSpec(points=(sc,), runs=tuple((0, "proposed", s) for s in range(1, runs + 1))))
    numba.set_num_threads(1)
    run_inputs(inputs)
    c0 = time.process_time()
    run_inputs(inputs)
    (out_dir / "us_per_run").write_text(f"{(time.process_time() - c0) / runs * 1e6:.1f}")
    for line in open("/proc/self/maps"):
        parts = line.split()
        if "x" not in parts[1] or (len(parts) > 5 and not parts[5].startswith("[anon")):
            continue
        lo, hi = (int(a, 16) for a in parts[0].split("-"))
        if hi - lo <= 64 << 20:
            (out_dir / f"code_{lo:x}.bin").write_bytes(ctypes.string_at(lo, hi - lo))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=2000)
    ap.add_argument("--top", type=int, default=12, help="regions to list")
    ap.add_argument("--workload", default="pinned-1khz")
    ap.add_argument("--show", type=int, default=1, help="hottest regions whose instructions to print")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        child(args.runs, args.workload, Path(args.child))
        return 0
    for tool in ("perf", "objdump"):
        if shutil.which(tool) is None:
            print(f"profile_kernel: {tool} is not on PATH (perf: linux-tools; objdump: binutils)", file=sys.stderr)
            return 2
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        data = d / "perf.data"
        cmd = ["perf", "record", "-q", "-e", "cpu-clock", "-F", "2000", "-o", str(data), "--", sys.executable,
               __file__, "--child", str(d), "--runs", str(args.runs), "--workload", args.workload]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        script = subprocess.run(["perf", "script", "-i", str(data), "-F", "ip,dso"], check=True,
                                capture_output=True, text=True).stdout
        ips = collections.Counter(int(ln.split()[0], 16) for ln in script.splitlines()
                                  if ln.strip() and "perf-" in ln)  # JIT code: perf names it /tmp/perf-PID.map
        images = {int(f.stem[5:], 16): f for f in d.glob("code_*.bin")}
        total = sum(ips.values())
        print(f"kernel: {(d / 'us_per_run').read_text()} us per run (one thread, CPU time), "
              f"{total} samples in JIT code")
        regions = collections.Counter()
        for ip, c in ips.items():
            regions[ip // 256 * 256] += c
        for base, c in sorted(regions.most_common(args.top)):
            print(f"  {base:#x}  {c:6d}  {100 * c / total:5.1f} %")
        for hottest, _ in regions.most_common(args.show):
            lo = max(b for b in images if b <= hottest)
            dis = subprocess.run(["objdump", "-D", "-b", "binary", "-mi386:x86-64", f"--adjust-vma={lo:#x}",
                                  str(images[lo])], check=True, capture_output=True, text=True).stdout
            print(f"\nregion {hottest:#x} (samples, instruction):")
            for ln in dis.splitlines():
                m = re.match(r"\s*([0-9a-f]+):\s", ln)
                if m and hottest <= int(m.group(1), 16) < hottest + 256:
                    print(f"{ips.get(int(m.group(1), 16), 0):6d} {ln.rstrip()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
