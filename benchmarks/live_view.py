"""Does the live view change the 1 kHz period? `passivelink live` runs, interleaved, in three conditions:

  off        no --view
  no-client  --view, nobody connected (the nodes' feeds still queue and send their samples)
  client     --view with a WebSocket client subscribed to every channel, receiving all it publishes

    python benchmarks/live_view.py [--runs N] [--duration S] [--scenario NAME] [--json FILE]

First, in this process, the cost of ViewFeed.offer on the loop's thread (live/view.py): 20,000 calls
at the default decimation with the sender thread running, p50/p99 of all calls and of the calls that
queue a sample (the rest return after one comparison).

Per run and node (master, slave): wake-up lateness p50/p99, |period error| p50/p99, overruns and
skipped steps (timing.json), and for `client` the messages received. The machine's load changes
between runs; the conditions are interleaved (off, no-client, client, off, ...) so that drift hits
all three alike, and the spread over runs is the noise to compare the medians against.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

SUBPROTOCOL = "foxglove.sdk.v1"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Client(threading.Thread):
    """Subscribes to every advertised channel and counts the messages (until the server closes)."""

    def __init__(self, port: int):
        super().__init__(daemon=True)
        self.port, self.messages, self.connected = port, 0, False

    async def _main(self):
        import websockets

        for _ in range(300):
            try:
                ws = await websockets.connect(f"ws://127.0.0.1:{self.port}", subprotocols=[SUBPROTOCOL])
                break
            except OSError:
                await asyncio.sleep(0.05)
        else:
            return
        self.connected = True
        async with ws:
            try:
                async for raw in ws:
                    if isinstance(raw, str):
                        msg = json.loads(raw)
                        if msg["op"] == "advertise":
                            subs = [{"id": ch["id"], "channelId": ch["id"]} for ch in msg["channels"]]
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    elif raw[0] == 0x01:
                        struct.unpack_from("<IQ", raw, 1)
                        self.messages += 1
            except websockets.ConnectionClosed:
                pass

    def run(self):
        asyncio.run(self._main())


def one_run(condition: str, scenario: str, duration: float, out: Path) -> dict:
    cmd = [sys.executable, "-m", "passivelink", "live", scenario, "--duration", str(duration), "--out", str(out)]
    client = None
    if condition != "off":
        port = _free_port()
        cmd += ["--view", "--view-port", str(port)]
        if condition == "client":
            client = Client(port)
            client.start()
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=duration + 180)
    if p.returncode != 0:
        raise RuntimeError(f"{condition}: exit {p.returncode}: {p.stderr[-500:]}")
    if client is not None:
        client.join(timeout=10)
    t = json.loads((out / "timing.json").read_text())
    row = {"condition": condition}
    for side in ("master", "slave"):
        tm = t[side]["timing"]
        row[side] = {"wake_late_p50_us": tm["wake_late_s"]["p50"] * 1e6, "wake_late_p99_us": tm["wake_late_s"]["p99"] * 1e6,
                     "period_err_p50_us": tm["period_error_abs_s"]["p50"] * 1e6,
                     "period_err_p99_us": tm["period_error_abs_s"]["p99"] * 1e6,
                     "overruns": tm["overruns"], "steps_skipped": tm["steps_skipped"], "steps": tm["steps"],
                     "view": t[side].get("view")}
    if client is not None:
        row["client_messages"] = client.messages
        row["client_connected"] = client.connected
    return row


def summarise(rows: list[dict]) -> dict:
    out = {}
    for cond in ("off", "no-client", "client"):
        sel = [r for r in rows if r["condition"] == cond]
        if not sel:
            continue
        s = {}
        for key in ("wake_late_p50_us", "wake_late_p99_us", "period_err_p50_us", "period_err_p99_us", "overruns"):
            vals = [r[side][key] for r in sel for side in ("master", "slave")]
            s[key] = {"median": statistics.median(vals), "min": min(vals), "max": max(vals)}
        if cond == "client":
            s["client_messages"] = [r.get("client_messages") for r in sel]
        out[cond] = s
    return out


def offer_cost(calls: int = 20000) -> dict:
    import numpy as np

    from passivelink.controllers import get_controller
    from passivelink.live.node import node_columns
    from passivelink.live.view import ViewFeed

    cols = node_columns(get_controller("proposed"), "master", ("x", "v", "f_h", "f_fb"))[0]
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    feed = ViewFeed(rx.getsockname(), cols, "master")
    row = np.random.default_rng(0).random(len(cols))
    ns = np.zeros(calls)
    for n in range(calls):
        t0 = time.perf_counter_ns()
        feed.offer(n, row)
        ns[n] = time.perf_counter_ns() - t0
        if n % 50 == 0:
            time.sleep(0.0005)  # let the sender run, as between a loop's periods
    feed.close()
    rx.close()
    queued = ns[::feed.every]
    return {"all_p50_us": float(np.percentile(ns, 50)) / 1e3, "all_p99_us": float(np.percentile(ns, 99)) / 1e3,
            "queued_p50_us": float(np.percentile(queued, 50)) / 1e3, "queued_p99_us": float(np.percentile(queued, 99)) / 1e3,
            **feed.report()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--scenario", default="wall-contact")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    offer = offer_cost()
    print(f"ViewFeed.offer: all calls p50/p99 {offer['all_p50_us']:.2f}/{offer['all_p99_us']:.1f} us; "
          f"queueing calls p50/p99 {offer['queued_p50_us']:.1f}/{offer['queued_p99_us']:.1f} us", flush=True)
    rows = []
    with tempfile.TemporaryDirectory(prefix="passivelink-view-bench-") as tmp:
        for i in range(a.runs):
            for cond in ("off", "no-client", "client"):
                row = one_run(cond, a.scenario, a.duration, Path(tmp) / f"{cond}-{i}")
                rows.append(row)
                m, s = row["master"], row["slave"]
                print(f"run {i} {cond:9s} master p50/p99 late {m['wake_late_p50_us']:.0f}/{m['wake_late_p99_us']:.0f} us "
                      f"overruns {m['overruns']}; slave {s['wake_late_p50_us']:.0f}/{s['wake_late_p99_us']:.0f} us "
                      f"overruns {s['overruns']}" + (f"; client got {row['client_messages']} msgs" if cond == "client" else ""),
                      flush=True)
    res = {"scenario": a.scenario, "duration_s": a.duration, "runs": a.runs, "offer": offer, "rows": rows,
           "summary": summarise(rows)}
    print(json.dumps(res["summary"], indent=1))
    if a.json:
        a.json.write_text(json.dumps(res, indent=1) + "\n")


if __name__ == "__main__":
    main()
