"""RSS of a live node at start-up and its slope while it runs, for two scenario durations.

    PYTHONPATH=src python scripts/live_memory.py [--durations 30 3600] [--run-s 20]

Starts `passivelink node master free-motion --duration D` (1 kHz, packets to the discard port,
rows to a temporary folder), reads VmRSS from /proc when the node prints 'ready' (everything it
holds for the run is allocated by then) and every 0.5 s while it runs, stops it with SIGTERM after
--run-s seconds, and prints one line per duration: RSS at ready, peak, and the slope fitted from 5 s
on (a shortened long run: an hour-long scenario stopped early). Linux only (/proc).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS"):
            return int(line.split()[1])
    raise RuntimeError("no VmRSS")


def measure(duration_s: float, run_s: float) -> dict:
    from passivelink.live.keys import write_key_file

    with tempfile.TemporaryDirectory(prefix="pl-mem-") as d:
        key = write_key_file(Path(d) / "key")
        argv = [sys.executable, "-m", "passivelink", "node", "master", "free-motion", "--duration", f"{duration_s:g}",
                "--set", "simulation.dt_s=0.001", "--listen", "127.0.0.1:0", "--peer", "127.0.0.1:9",
                "--key-file", str(key), "--out", str(Path(d) / "out")]
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        samples = []
        try:
            line = proc.stdout.readline()
            if not line.startswith("ready"):
                raise RuntimeError(f"node did not start: {line}{proc.stderr.read()}")
            t0 = time.monotonic()
            at_ready = rss_kb(proc.pid)
            while time.monotonic() < t0 + run_s:
                samples.append((time.monotonic() - t0, rss_kb(proc.pid)))
                time.sleep(0.5)
            proc.terminate()
            proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    t = np.array([s[0] for s in samples])
    r = np.array([s[1] for s in samples], dtype=float)
    late = t >= 5.0
    slope = float(np.polyfit(t[late], r[late], 1)[0]) if late.sum() >= 3 else float("nan")
    return {"duration_s": duration_s, "rss_ready_MB": at_ready / 1024, "rss_peak_MB": r.max() / 1024,
            "slope_kB_per_s": slope, "samples": int(t.size)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", type=float, nargs="+", default=[30.0, 3600.0])
    ap.add_argument("--run-s", type=float, default=20.0)
    args = ap.parse_args(argv)
    for d in args.durations:
        m = measure(d, args.run_s)
        print(f"--duration {m['duration_s']:g}: RSS at ready {m['rss_ready_MB']:.1f} MB, peak {m['rss_peak_MB']:.1f} MB "
              f"over {args.run_s:g} s, slope from 5 s on {m['slope_kB_per_s']:.1f} kB/s ({m['samples']} samples)", flush=True)


if __name__ == "__main__":
    main()
