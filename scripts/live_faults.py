"""Faults a live run survives, measured: kill -9 of each process, SIGSTOP of a node, a proxy blackout,
a garbage flood. Rewrites the generated section of docs/live.md with what this machine recorded.

    PYTHONPATH=src python scripts/live_faults.py [--quick] [--json out.json] [--from-json out.json]

(--json also saves the measurements; --from-json re-renders the section from such a file.)

Each case is a real `passivelink live` run (three processes on loopback, the proposed controller,
50-150 ms uniform delay, 5 % loss, a wall at 6 mm, 8 s); the fault is applied ~2 s into the run
(judged by the nodes' row streams, so a slow start-up does not move it). Real time on a shared
machine: the numbers move from run to run (the load is printed with them); rerun to refresh.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
from generated_section import main as section_main, render  # noqa: E402

from passivelink.live.stream import read_stream  # noqa: E402
from passivelink.scenario import config as cfg  # noqa: E402
from passivelink.scenario.loader import to_toml  # noqa: E402
from passivelink.trace.trace import read_trace  # noqa: E402

DOC = ROOT / "docs" / "live.md"
BEGIN, END = "<!-- BEGIN live_faults.py -->\n", "<!-- END live_faults.py -->\n"
DURATION_S = 8.0
AT_ROWS = 2000  # the fault comes once the slave has streamed 2 s of rows
FLOOD_PPS, FLOOD_S = 20_000, 5.0


def scenario() -> cfg.Scenario:
    link = cfg.Link(delay=cfg.UniformDelay(low_s=0.05, high_s=0.15), loss=cfg.BernoulliLoss(probability=0.05))
    return cfg.Scenario(name="live-faults", controller="proposed",
                        # the live tests' 1 kHz rig (tests/test_live_run.py live_scenario), as the cases'
                        # row counts (AT_ROWS, the flood's rows) assume; sampled at 1 kHz the gains
                        # must be the 1 kHz point (K_pr 16 N s/m, zeta 0.03 m^2/s^2), physics at 10 kHz
                        simulation=cfg.Simulation(dt_s=1e-3, physics_substeps=10, duration_s=DURATION_S, seed=4),
                        gains=cfg.Gains(k_pr_Ns_per_m=16.0, zeta_m2_per_s2=0.03),
                        operator=cfg.Operator(reference=cfg.Sinusoid(amplitude_m=0.012, frequency_hz=0.5)),
                        environment=cfg.Environment(walls=[cfg.Wall(position_m=0.006)]),
                        channel=cfg.Channel(forward=link, backward=link))


def children(pid):
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out += [int(x) for x in (task / "children").read_text().split()]
        except OSError:
            pass
    return out


def processes(live_pid):
    found = {}
    for pid in children(live_pid):
        try:
            c = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        for name in ("master", "slave", "proxy"):
            if (f"node {name} " in c) or (name == "proxy" and " proxy " in c):
                found[name] = pid
    return found


def alive(pid):
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[1].split()[0] != "Z"
    except OSError:
        return False


def udp_port(pid):
    """Local port of the (one) UDP socket process `pid` holds."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            t = os.readlink(fd)
        except OSError:
            continue
        if t.startswith("socket:["):
            inodes.add(t[8:-1])
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        f = line.split()
        if f[9] in inodes:
            return int(f[1].rsplit(":", 1)[1], 16)
    return None


def wait_rows(out, side, rows, proc, timeout_s=180):
    path = out / "nodes" / f"{side}.arrows"
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and proc.poll() is None:
        try:
            if path.exists() and read_stream(path)[0].shape[0] >= rows:
                return True
        except Exception:
            pass
        time.sleep(0.05)
    return False


def flood(port, pps, seconds):
    """Random-byte datagrams (56-312 bytes: the sizes a packet can have) at `pps` for `seconds`."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rng = np.random.default_rng(0)
    pool = [rng.bytes(int(n)) for n in rng.integers(56, 313, 4096)]
    sent, t0 = 0, time.monotonic()
    while (now := time.monotonic()) < t0 + seconds:
        due = int((now - t0) * pps)
        while sent < due:
            try:
                s.sendto(pool[sent % 4096], ("127.0.0.1", port))
            except OSError:
                pass
            sent += 1
        time.sleep(0.0005)
    s.close()
    return sent, time.monotonic() - t0


def late_stats(tr, side, lo_s, hi_s):
    """Period statistics of a node over [lo_s, hi_s) of its steps: skipped share, wake lateness."""
    s = side[0]
    sel = (tr.t >= lo_s) & (tr.t < hi_s)
    ran = tr[f"ran_{s}"][sel]
    late = tr[f"late_{s}"][sel][ran == 1]
    return {"steps": int(sel.sum()), "skipped_pct": 100.0 * float(np.mean(ran == 0)) if ran.size else None,
            "late_p50_us": float(np.percentile(late, 50) * 1e6) if late.size else None,
            "late_p99_us": float(np.percentile(late, 99) * 1e6) if late.size else None,
            "late_max_ms": float(late.max() * 1e3) if late.size else None}


def fmt_stats(d):
    if not d or d.get("late_p99_us") is None:
        return "-"
    return (f"{d['steps']} steps, {d['skipped_pct']:.1f} % skipped, wake late p50 {d['late_p50_us']:.0f} µs / "
            f"p99 {d['late_p99_us']:.0f} µs / max {d['late_max_ms']:.1f} ms")


def force_jump(node_trace):
    """(change of the rendered force [N] from the row before to the step that resumed after the
    node's longest gap between executed steps, that gap [s], median |change| between consecutive
    executed steps [N])."""
    f, ran = node_trace["f_act"], node_trace["ran"]
    clk = node_trace.t + node_trace["late"]
    ex = np.flatnonzero(ran == 1)
    if ex.size < 2:
        return 0.0, 0.0, 0.0
    gaps = np.diff(clk[ex])
    i = int(np.argmax(gaps))
    resume = ex[i + 1]
    both = ex[1:][np.diff(ex) == 1]
    normal = float(np.median(np.abs(f[both] - f[both - 1]))) if both.size else 0.0
    return float(abs(f[resume] - f[resume - 1])), float(gaps[i]), normal


def run_case(name, act, work):
    out = work / name
    sc = scenario()
    (work / "sc.toml").write_text(to_toml(sc))
    argv = [sys.executable, "-m", "passivelink", "live", str(work / "sc.toml"), "--out", str(out)]
    if name == "blackout":
        argv += ["--outage", "2.0:1.0"]
    t0 = time.monotonic()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    info = {"case": name}
    try:
        if act is not None:
            if not wait_rows(out, "slave", AT_ROWS, proc):
                info["error"] = "the run did not reach the fault"
            else:
                info.update(act(proc, out) or {})
        _, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    info["exit"] = proc.returncode
    lines = [ln for ln in err.strip().splitlines() if ln.strip() and not ln.startswith("live: ")]
    info["message"] = lines[-1] if lines else ""
    info["wall_s"] = round(time.monotonic() - t0, 1)
    timing_path = out / "timing.json"
    timing = json.loads(timing_path.read_text()) if timing_path.exists() else {}
    info["faults"] = [f"{f['process']} {f['what']} (exit {f['exit']})" for f in timing.get("faults", [])]
    tr_path = out / "trace.parquet"
    info["merged_rows"] = read_trace(tr_path).array.shape[0] if tr_path.exists() else 0
    info["steps"] = sc.n_steps
    for side in ("master", "slave"):
        p = out / "nodes" / f"{side}.parquet"
        if p.exists():
            nt = read_trace(p)
            rep = nt.info
            jump, gap, normal = force_jump(nt)
            info[side] = {"rows": nt.array.shape[0], "stopped_by": rep.get("stopped_by", "killed (stream)"),
                          "trips": (rep.get("watchdog") or {}).get("trips"), "resume_jump_N": round(jump, 4),
                          "longest_gap_s": round(gap, 3), "normal_change_N": round(normal, 5),
                          "dropped": {k: v for k, v in (rep.get("packets") or {}).items()
                                      if k in ("truncated", "oversized", "malformed", "version", "auth", "ahead",
                                               "session", "nosession") and v}}
    info["proxy_log"] = (out / "nodes" / "proxy.parquet").exists()
    if tr_path.exists():
        tr = read_trace(tr_path)
        if tr.array.shape[0]:
            info["max_sync_error_mm"] = round(float(np.nanmax(np.abs(tr["x_m"] - tr["x_s"]))) * 1e3, 2)
            info["diverged"] = bool(tr.diverged)
            info["trace"] = tr
    return info


def kill(which):
    def act(proc, out):
        pid = proc.pid if which == "live" else processes(proc.pid).get(which)
        kids = processes(proc.pid)
        os.kill(pid, signal.SIGKILL)
        res = {"killed": which}
        if which == "live":
            t = time.monotonic()
            while any(alive(p) for p in kids.values()) and time.monotonic() - t < 60:
                time.sleep(0.05)
            res["children_gone_after_s"] = round(time.monotonic() - t, 2)
            res["children_alive"] = [k for k, p in kids.items() if alive(p)]
        return res
    return act


def stop(side, seconds):
    def act(proc, out):
        pid = processes(proc.pid)[side]
        os.kill(pid, signal.SIGSTOP)
        time.sleep(seconds)
        os.kill(pid, signal.SIGCONT)
        return {"stopped": f"{side} {seconds:g} s"}
    return act


def garbage(proc, out):
    port = udp_port(processes(proc.pid)["slave"])
    at_rows = read_stream(out / "nodes" / "slave.arrows")[0].shape[0]
    sent, took = flood(port, FLOOD_PPS, FLOOD_S)
    return {"flood_sent": sent, "flood_rate_pps": round(sent / took), "flood_from_row": at_rows, "flood_s": round(took, 2)}


CASES = [
    ("baseline", None), ("kill-master", kill("master")), ("kill-slave", kill("slave")), ("kill-proxy", kill("proxy")),
    ("kill-live", kill("live")), ("sigstop-slave-0.05", stop("slave", 0.05)), ("sigstop-slave-0.5", stop("slave", 0.5)),
    ("sigstop-slave-2", stop("slave", 2.0)), ("sigstop-master-2", stop("master", 2.0)), ("blackout", None),
    ("flood", garbage),
]


def median_change(results):
    v = [r[s]["normal_change_N"] for r in results for s in ("master", "slave") if s in r]
    return f"{np.median(v):.4f} N" if v else "-"


def section(results, load, date) -> str:
    rows = ["| case | `live` exit | faults recorded | merged rows / steps | master: rows, stopped by, trips, longest gap, ΔF at resume | "
            "slave: rows, stopped by, trips, longest gap, ΔF at resume | max \\|x_m - x_s\\| |",
            "|---|---|---|---|---|---|---|"]
    for r in results:
        def side(s):
            d = r.get(s)
            trips = "-" if d is None or d["trips"] is None else d["trips"]
            return "-" if d is None else (f"{d['rows']}, {d['stopped_by']}, {trips}, {d['longest_gap_s'] * 1e3:.0f} ms, "
                                          f"{d['resume_jump_N']:.3f} N")
        rows.append(f"| {r['case']} | {r['exit']} | {'; '.join(r['faults']) or '-'} | {r['merged_rows']} / {r['steps']} | "
                    f"{side('master')} | {side('slave')} | {r.get('max_sync_error_mm', '-')} mm |")
    extra = []
    for r in results:
        if r["case"] == "kill-live":
            extra.append(f"- kill -9 of `live`: its three children were gone {r.get('children_gone_after_s')} s later "
                         f"(parent-death signal; still alive: {r.get('children_alive') or 'none'}), each with its trace "
                         f"or log written (nodes: {', '.join(str(r[s]['stopped_by']) for s in ('master', 'slave') if s in r)}).")
        if r["case"] == "flood":
            extra.append(f"- flood: {r.get('flood_sent')} random datagrams at {r.get('flood_rate_pps')} /s for "
                         f"{r.get('flood_s')} s to the slave's socket. Slave period statistics, 2 s before / during: "
                         f"{fmt_stats(r.get('before'))} / {fmt_stats(r.get('during'))}; the slave dropped, by reason: "
                         f"{(r.get('slave') or {}).get('dropped')} (datagrams the kernel dropped from a full socket "
                         "buffer are not counted).")
    return (BEGIN + f"Measured by `scripts/live_faults.py` on {date} (load average "
            f"{load:.1f} on {os.cpu_count()} cores. Longest gap: the longest time between two steps the node ran "
            "(a stall, injected or from the load); ΔF at resume: the change of its rendered force from the row before "
            "to the step after that gap (median change between consecutive steps: "
            f"{median_change(results)}); stopped by: how the node ended -- a killed node's trace is its row stream "
            "up to its last flush):\n\n" + "\n".join(rows) + "\n\n" + "\n".join(extra) + "\n" + END)


def main(argv):
    quick = "--quick" in argv
    cases = CASES[:3] if quick else CASES
    if "--from-json" in argv:  # re-render the section from a saved run (--json), without running
        saved = json.loads(Path(argv[argv.index("--from-json") + 1]).read_text())
        text = render(DOC, BEGIN, END, section(saved["results"], saved["load"], saved["date"]))
        return section_main([], DOC, text, "live_faults.py")
    load = os.getloadavg()[0]
    results = []
    with tempfile.TemporaryDirectory(prefix="passivelink-faults-") as tmp:
        for name, act in cases:
            print(f"{name} ...", flush=True)
            r = run_case(name, act, Path(tmp))
            tr = r.pop("trace", None)
            if name == "flood" and tr is not None and "flood_from_row" in r:
                a = r["flood_from_row"] * 1e-3
                r["before"] = late_stats(tr, "slave", a - 2.0, a)
                r["during"] = late_stats(tr, "slave", a, a + FLOOD_S)
            results.append(r)
            print(json.dumps(r), flush=True)
    date = time.strftime("%Y-%m-%d")
    if "--json" in argv:
        Path(argv[argv.index("--json") + 1]).write_text(json.dumps({"date": date, "load": load, "results": results}, indent=1))
    if quick:
        return 0
    text = render(DOC, BEGIN, END, section(results, load, date))
    return section_main([], DOC, text, "live_faults.py")


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
