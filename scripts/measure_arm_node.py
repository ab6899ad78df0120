"""Period statistics of a live 1 kHz slave node on the 7-DOF arm (docs/examples/arm-wall-contact.toml,
plants/mujoco_arm.py), measured; rewrites the generated section of docs/plants.md from them.

    PYTHONPATH=src python scripts/measure_arm_node.py [--duration 10]   # measure, save, rewrite
    PYTHONPATH=src python scripts/measure_arm_node.py --render            # rewrite from the saved file
    PYTHONPATH=src python scripts/measure_arm_node.py --check             # exit 1 if the doc is stale

Four measurements, saved with the date, the machine and its load in benchmarks/arm_node.json:
1. `passivelink live` of the example (master, proxy and slave as three processes on loopback, real
   time): the slave node's own timing report (wall-clock compute per period, wake-up lateness,
   skipped steps);
2. the slave node's period in lockstep (`node --dry-run` machinery, live/dryrun.py): the thread's
   CPU time of Node._step, the work of a period (packet decode, packed half, safety layer, packet
   encode, the arm plant, the row), without the preemptions that a shared machine adds to (1).
   This is the number the goal "p99 compute < 0.2 ms" is judged by; it is measured LOCKSTEP_RUNS
   times (each 10,000 periods) and the goal is judged on all periods pooled;
3. the same lockstep period split into its parts (each part timed by the CPU clock on its own, in
   one more run: the timers add about 0.3 us a part), to show where the time goes;
4. the arm plant alone (read, contact, command with 2 physics sub-steps), CPU clock.
Real time on a shared machine: (1) moves with the load, which is saved with it; so does the tail
of (2) (another process on the same core evicts the period's caches). Rerun to refresh.
No test asserts these times; tests/test_mujoco_arm.py checks that the doc shows the saved file.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
from generated_section import main as section_main, render  # noqa: E402

DOC = ROOT / "docs" / "plants.md"
DATA = ROOT / "benchmarks" / "arm_node.json"
EXAMPLE = ROOT / "docs" / "examples" / "arm-wall-contact.toml"
LOCKSTEP_RUNS = 3
BEGIN, END = "<!-- BEGIN measure_arm_node.py -->\n", "<!-- END measure_arm_node.py -->\n"


def _stats(a) -> dict:
    import numpy as np

    a = np.asarray(a)
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}


# the parts of the slave's period (live/node.Node._step) timed one by one in (3)
PARTS = (("drain", "node", "_drain", "receive + packet decode (HMAC) + session"),
         ("plant.read", "dev", "read", "mj_forward, site Jacobians, encoder model"),
         ("plant.contact", "dev", "contact", "the F/T sensor reading"),
         ("half", "node", "half", "the compiled packed half"),
         ("send", "node", "_send", "the datagram out"),
         ("plant.command", "dev", "command", "task-space torques (A1) + 2 physics sub-steps"),
         ("log", "node", "_log", "the row"))


def _lockstep(sc, parts: bool):
    """A dry run of the example (live/dryrun.py) whose slave node keeps the CPU time of each
    period (thread clock around Node._step, as dry_run times it) and, if `parts`, of each part of
    PARTS in it. Returns (the dry run's report, per-period totals, {part: per-period times})."""
    from passivelink.live import dryrun
    from passivelink.live.node import Node

    clk = time.thread_time
    per_step: dict[str, float] = {}
    series: dict[str, list] = {name: [] for name, *_ in PARTS} if parts else {}
    total: list = []

    def timed(fn, name):
        def run(*a, **k):
            t0 = clk()
            r = fn(*a, **k)
            per_step[name] = per_step.get(name, 0.0) + clk() - t0
            return r
        return run

    class TimedNode(Node):
        def __init__(self, cfg, *a, **k):
            super().__init__(cfg, *a, **k)
            if cfg.side == "slave" and parts:
                for name, owner, attr, _ in PARTS:
                    obj = self if owner == "node" else self.dev
                    setattr(obj, attr, timed(getattr(obj, attr), name))

        def _step(self, n, now):
            if self.cfg.side != "slave":
                return super()._step(n, now)
            per_step.clear()
            t0 = clk()
            super()._step(n, now)
            total.append(clk() - t0)
            for name in series:
                series[name].append(per_step.get(name, 0.0))

    saved = dryrun.Node
    dryrun.Node = TimedNode
    try:
        rep = dryrun.dry_run(sc, sc.controller, "slave", None, clock=clk)
    finally:
        dryrun.Node = saved
    return rep, total, series


def _parts(sc) -> dict:
    """(3): CPU time of each part of the slave's period in lockstep; "rest" is the period minus the
    parts (watchdog, safety layer, packet encode, node bookkeeping)."""
    import numpy as np

    _, total, series = _lockstep(sc, parts=True)
    t = np.array(total)
    rest = t - sum(np.array(v) for v in series.values())
    parts = {name: {"what": what, **_stats(series[name])} for name, _, _, what in PARTS}
    parts["rest"] = {"what": "watchdog, safety layer, packet encode, node bookkeeping", **_stats(rest)}
    slow = t >= np.percentile(t, 99)  # where the slowest 1 % of periods spend their time
    for name in series:
        parts[name]["mean_in_slowest_1pct"] = float(np.mean(np.array(series[name])[slow]))
    parts["rest"]["mean_in_slowest_1pct"] = float(np.mean(rest[slow]))
    return {"steps": len(total), "total": _stats(t), "total_mean_in_slowest_1pct": float(np.mean(t[slow])),
            "parts": parts}


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def measure(duration_s: float) -> dict:
    import mujoco

    from passivelink.engine.prepare import pack_params
    from passivelink.plants.mujoco_arm import MujocoArmPlant
    from passivelink.scenario.loader import load_scenario

    sc = load_scenario(str(EXAMPLE))
    out = {"date_utc": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "cpu": _cpu_model(),
           "cores": os.cpu_count(), "python": platform.python_version(), "mujoco": mujoco.__version__,
           "scenario": EXAMPLE.relative_to(ROOT).as_posix(), "controller": sc.controller,
           "period_s": sc.simulation.dt_s, "physics_substeps": sc.simulation.physics_substeps}
    # 1. live, real time
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "passivelink", "live", str(EXAMPLE), "--duration", f"{duration_s:g}",
               "--out", tmp]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        if r.returncode != 0:
            raise SystemExit(f"passivelink live failed:\n{r.stderr}")
        slave = json.loads((Path(tmp) / "nodes" / "slave-timing.json").read_text())
    load1 = os.getloadavg()
    t = slave["timing"]
    out["live"] = {"command": f"passivelink live {out['scenario']} --duration {duration_s:g}",
                   "load_average_1min_before_after": [round(load0[0], 2), round(load1[0], 2)],
                   "steps": t["steps"], "steps_run": t["steps_run"], "steps_skipped": t["steps_skipped"],
                   "overruns": t["overruns"], "compute_s": t["compute_s"], "wake_late_s": t["wake_late_s"],
                   "stopped_by": slave["stopped_by"]}
    # 2. the slave's period in lockstep, CPU time, LOCKSTEP_RUNS times; the goal on all periods pooled
    import numpy as np

    runs, pooled = [], []
    for _ in range(LOCKSTEP_RUNS):
        l0 = os.getloadavg()[0]
        rep, total, _ = _lockstep(sc, parts=False)
        pooled += total
        # compute_s: Node._step's thread CPU time, exact percentiles; the dry run's own report
        # (histogram quantiles, its period also counts the timing log's bookkeeping) kept beside it
        runs.append({"steps": rep["dry_run"]["steps"], "compute_s": _stats(np.array(total)),
                     "dry_run_report_compute_s": rep["timing"]["compute_s"],
                     "equal_to_simulate": rep["dry_run"]["equal_to_simulate"],
                     "load_average_1min_before_after": [round(l0, 2), round(os.getloadavg()[0], 2)]})
    out["lockstep_cpu"] = {"runs": runs, "steps": sum(r["steps"] for r in runs),
                           "compute_s": _stats(np.array(pooled)),
                           "equal_to_simulate": all(r["equal_to_simulate"] for r in runs)}
    # 3. the same period, by part
    out["lockstep_parts_cpu"] = _parts(sc)
    # 4. the arm plant alone, CPU time
    plant = MujocoArmPlant(sc.environment.mujoco, pack_params(sc), sc.simulation.physics_substeps)
    cpu = []
    for k in range(5000):
        t0 = time.thread_time()
        plant.read(k)
        plant.contact(k)
        plant.command(k, 5.0 if k < 2500 else -5.0, 0.0, 0.0)
        cpu.append(time.thread_time() - t0)
    out["plant_cpu"] = {"periods": len(cpu), "compute_s": _stats(cpu)}
    out["load_average_1min_end"] = round(os.getloadavg()[0], 2)
    return out


def _us(s) -> str:
    return "-" if s is None else f"{s * 1e6:.0f} µs"


def section(d: dict) -> str:
    lv, ls, pl, pa = d["live"], d["lockstep_cpu"], d["plant_cpu"], d["lockstep_parts_cpu"]
    skipped = 100.0 * lv["steps_skipped"] / lv["steps"]
    goal = "meets" if ls["compute_s"]["p99"] < 2e-4 else "misses"
    row = lambda c: f"{_us(c['p50'])} | {_us(c['p99'])} | {_us(c['max'])}"  # noqa: E731
    lines = [
        f"Measured {d['date_utc']} on {d['cores']} cores ({d['cpu']}), Python {d['python']}, MuJoCo "
        f"{d['mujoco']}: `{d['scenario']}` ({d['controller']}, {1 / d['period_s']:g} Hz, "
        f"{d['physics_substeps']} physics sub-steps per period).\n",
        "| measurement | steps | compute p50 | compute p99 | compute max | other |",
        "|---|---|---|---|---|---|",
        f"| (1) live slave node, real time, wall clock (`{lv['command']}`; load average "
        f"{lv['load_average_1min_before_after'][0]:g} before, {lv['load_average_1min_before_after'][1]:g} after) | "
        f"{lv['steps']} | {row(lv['compute_s'])} | {lv['steps_skipped']} skipped ({skipped:.1f} %), "
        f"{lv['overruns']} overruns, wake late p50 {_us(lv['wake_late_s']['p50'])} / p99 {_us(lv['wake_late_s']['p99'])} |",
    ]
    for i, r in enumerate(ls["runs"], 1):
        la = r["load_average_1min_before_after"]
        lines.append(f"| (2) the slave's period in lockstep, CPU time, run {i} (load average {la[0]:g} before, "
                     f"{la[1]:g} after) | {r['steps']} | {row(r['compute_s'])} | merged trace "
                     f"{'equal to' if r['equal_to_simulate'] else 'differs from'} simulate(); the dry run's own "
                     f"report (its timing log's bookkeeping included): p99 {_us(r['dry_run_report_compute_s']['p99'])} |")
    lines += [
        f"| (2) all {len(ls['runs'])} lockstep runs pooled, CPU time | {ls['steps']} | {row(ls['compute_s'])} | |",
        f"| (4) the arm plant alone (read, contact, command), CPU time | {pl['periods']} | {row(pl['compute_s'])} | |",
        "",
        f"Where a lockstep period's CPU time goes, (3): one more run of {pa['steps']} periods, each part timed on "
        f"its own (period p50 {_us(pa['total']['p50'])}, p99 {_us(pa['total']['p99'])}; the slowest 1 % of "
        f"periods average {_us(pa['total_mean_in_slowest_1pct'])}):\n",
        "| part | what | p50 | p99 | mean in the slowest 1 % of periods |",
        "|---|---|---|---|---|",
    ]
    for name, q in pa["parts"].items():
        lines.append(f"| {name} | {q['what']} | {_us(q['p50'])} | {_us(q['p99'])} | {_us(q['mean_in_slowest_1pct'])} |")
    lines += [
        "",
        f"The goal \"p99 compute < 0.2 ms\" is judged on (2): the CPU time of the node's own work in a period "
        f"(packet decode, half, safety, packet encode, arm plant with its physics sub-steps, the row), "
        f"measured by the thread's CPU clock so that time the node spends preempted by other processes does "
        f"not count. Pooled over the {len(ls['runs'])} runs it {goal} the goal (p99 {_us(ls['compute_s']['p99'])}). "
        f"The real-time node's compute (1) is wall-clock time from its wake-up to the end of the period's "
        f"work: it also counts every preemption inside the period on this shared {d['cores']}-core machine "
        f"(load average {d['load_average_1min_end']:g} at the end) -- p99 {_us(lv['compute_s']['p99'])}, reported "
        f"next to (2), not judged against the goal. Both tails move with the load (another process on the "
        f"same core evicts the period's caches), which is saved with each run.",
        "",
    ]
    return "\n".join(lines)


def doc_text(d: dict) -> str:
    return render(DOC, BEGIN, END, BEGIN + section(d) + END)


if __name__ == "__main__":
    args = sys.argv[1:]
    if "--render" in args or "--check" in args:
        data = json.loads(DATA.read_text())
    else:
        dur = float(args[args.index("--duration") + 1]) if "--duration" in args else 10.0
        data = measure(dur)
        DATA.write_text(json.dumps(data, indent=2) + "\n")
        print(f"wrote {DATA.relative_to(ROOT)}")
    sys.exit(section_main([a for a in args if a == "--check"], DOC, doc_text(data), "measure_arm_node.py"))
