"""RSS of a live node at start-up and its slope while it runs, for two scenario durations; and the
peak RSS of merging two node traces, in memory (merge_traces) and streamed (live/merge.py).

    PYTHONPATH=src python scripts/live_memory.py [--durations 30 3600] [--run-s 20]
    PYTHONPATH=src python scripts/live_memory.py --merge-rows 600000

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


def make_node_files(rows: int, folder: Path) -> tuple[Path, Path]:
    """Two node traces of `rows` rows with the columns real nodes write, written as a node writes
    them (a row stream of 1 s chunks at 1 kHz, converted to Parquet: one row group per chunk); the
    values are small random numbers (memory, not physics, is measured here)."""
    from passivelink.live.node import Node, NodeConfig
    from passivelink.live.stream import RowStream, stream_to_parquet
    from passivelink.scenario.loader import load_scenario
    from passivelink.trace.trace import Trace

    sc = load_scenario("free-motion", ["simulation.duration_s=0.01", "simulation.dt_s=0.001"])
    long_sc = load_scenario("free-motion", [f"simulation.duration_s={rows * 0.001}", "simulation.dt_s=0.001"])
    rng = np.random.default_rng(0)
    paths = []
    for side in ("master", "slave"):
        node = Node(NodeConfig(side=side, scenario=sc, controller="proposed", key=bytes(32), peer=("127.0.0.1", 9),
                               listen=("127.0.0.1", 0)))
        node.sock.close()
        cols = node.columns
        meta = Trace(array=np.zeros((0, len(cols))), scenario=long_sc, controller="proposed", source=f"live-{side}",
                     columns=cols, info={"t0_monotonic": 0.0}).meta()
        stream = RowStream(folder / f"{side}.arrows", cols, meta)
        for lo in range(0, rows, 1000):
            chunk = 1e-6 * rng.standard_normal((min(1000, rows - lo), len(cols)))  # small: no contact
            chunk[:, cols.index("rx_seq")] = np.arange(lo, lo + chunk.shape[0]) - 50
            stream.append(chunk)
        stream.close()
        paths.append(stream_to_parquet(stream.path, folder / f"{side}.parquet", meta))
    return paths[0], paths[1]


_MERGE = {
    "in memory": """
from passivelink.analysis.metrics import metrics
from passivelink.live.orchestrate import merge_traces
from passivelink.trace.trace import read_trace
m, s = read_trace(M), read_trace(S)
tr = merge_traces(m, s, None, m.scenario, m.controller)
metrics(tr)
tr.to_parquet(OUT)
""",
    "streamed, merge only": """
from passivelink.live.merge import NodeFile, merge_node_files
merge_node_files(NodeFile(M), NodeFile(S), OUT)
""",
    "streamed": """
from passivelink.analysis.metrics import metrics
from passivelink.live.merge import NodeFile, merge_node_files, read_for_analysis
merge_node_files(NodeFile(M), NodeFile(S), OUT)
metrics(read_for_analysis(OUT, "proposed"))
""",
}


def measure_merge(rows: int) -> None:
    with tempfile.TemporaryDirectory(prefix="pl-merge-") as d:
        m, s = make_node_files(rows, Path(d))
        size = (m.stat().st_size + s.stat().st_size) / 2**20
        for name, code in _MERGE.items():
            prog = (f"M, S, OUT = {str(m)!r}, {str(s)!r}, {str(Path(d) / 'trace.parquet')!r}\n" + code +
                    "import resource; print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)")
            t = time.monotonic()
            out = subprocess.run([sys.executable, "-c", prog], capture_output=True, text=True)
            if out.returncode:
                raise RuntimeError(out.stderr[-2000:])
            out = out.stdout
            print(f"merge of 2 x {rows} rows ({size:.0f} MB of node files) {name}: peak RSS "
                  f"{int(out.split()[-1]) / 1024:.0f} MB ({time.monotonic() - t:.0f} s)", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", type=float, nargs="+", default=[30.0, 3600.0])
    ap.add_argument("--run-s", type=float, default=20.0)
    ap.add_argument("--merge-rows", type=int, default=0, help="measure the merges on node traces of this many rows instead")
    args = ap.parse_args(argv)
    if args.merge_rows:
        measure_merge(args.merge_rows)
        return
    for d in args.durations:
        m = measure(d, args.run_s)
        print(f"--duration {m['duration_s']:g}: RSS at ready {m['rss_ready_MB']:.1f} MB, peak {m['rss_peak_MB']:.1f} MB "
              f"over {args.run_s:g} s, slope from 5 s on {m['slope_kB_per_s']:.1f} kB/s ({m['samples']} samples)", flush=True)


if __name__ == "__main__":
    main()
