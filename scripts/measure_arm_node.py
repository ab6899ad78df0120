"""Period statistics of a live 1 kHz slave node on the 7-DOF arm (docs/examples/arm-wall-contact.toml,
plants/mujoco_arm.py), measured; rewrites the generated section of docs/plants.md from them.

    PYTHONPATH=src python scripts/measure_arm_node.py [--duration 10]   # measure, save, rewrite
    PYTHONPATH=src python scripts/measure_arm_node.py --render            # rewrite from the saved file
    PYTHONPATH=src python scripts/measure_arm_node.py --check             # exit 1 if the doc is stale

Three measurements, saved with the date, the machine and its load in benchmarks/arm_node.json:
1. `passivelink live` of the example (master, proxy and slave as three processes on loopback, real
   time): the slave node's own timing report (compute per period, wake-up lateness, skipped steps);
2. the slave node's period in lockstep (`node --dry-run` machinery, live/dryrun.py) timed by the
   thread's CPU clock: the work of a period (packed half, safety layer, packet codec, the arm
   plant), without the preemptions that a shared machine adds to (1);
3. the arm plant alone (read, contact, command with 2 physics sub-steps), CPU clock.
Real time on a shared machine: (1) moves with the load, which is saved with it; rerun to refresh.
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
BEGIN, END = "<!-- BEGIN measure_arm_node.py -->\n", "<!-- END measure_arm_node.py -->\n"


def _stats(a) -> dict:
    import numpy as np

    a = np.asarray(a)
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}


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
    from passivelink.live.dryrun import dry_run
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
    # 2. the slave's period in lockstep, CPU time
    rep = dry_run(sc, sc.controller, "slave", None, clock=time.thread_time)
    out["lockstep_cpu"] = {"steps": rep["dry_run"]["steps"], "compute_s": rep["timing"]["compute_s"],
                           "equal_to_simulate": rep["dry_run"]["equal_to_simulate"]}
    # 3. the arm plant alone, CPU time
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
    lv, ls, pl = d["live"], d["lockstep_cpu"], d["plant_cpu"]
    skipped = 100.0 * lv["steps_skipped"] / lv["steps"]
    goal = "meets" if ls["compute_s"]["p99"] < 2e-4 else "misses"
    live_goal = "meets" if lv["compute_s"]["p99"] < 2e-4 else "misses"
    return (
        f"Measured {d['date_utc']} on {d['cores']} cores ({d['cpu']}), Python {d['python']}, MuJoCo "
        f"{d['mujoco']}: `{d['scenario']}` ({d['controller']}, {1 / d['period_s']:g} Hz, "
        f"{d['physics_substeps']} physics sub-steps per period).\n\n"
        "| measurement | steps | compute p50 | compute p99 | compute max | other |\n"
        "|---|---|---|---|---|---|\n"
        f"| live slave node, real time (`{lv['command']}`; load average {lv['load_average_1min_before_after'][0]:g} "
        f"before, {lv['load_average_1min_before_after'][1]:g} after) | {lv['steps']} | {_us(lv['compute_s']['p50'])} | "
        f"{_us(lv['compute_s']['p99'])} | {_us(lv['compute_s']['max'])} | {lv['steps_skipped']} skipped "
        f"({skipped:.1f} %), {lv['overruns']} overruns, wake late p50 {_us(lv['wake_late_s']['p50'])} / "
        f"p99 {_us(lv['wake_late_s']['p99'])} |\n"
        f"| the slave's period in lockstep, CPU time (half, safety, codec, arm plant) | {ls['steps']} | "
        f"{_us(ls['compute_s']['p50'])} | {_us(ls['compute_s']['p99'])} | {_us(ls['compute_s']['max'])} | "
        f"merged trace {'equal to' if ls['equal_to_simulate'] else 'differs from'} simulate() |\n"
        f"| the arm plant alone (read, contact, command), CPU time | {pl['periods']} | {_us(pl['compute_s']['p50'])} | "
        f"{_us(pl['compute_s']['p99'])} | {_us(pl['compute_s']['max'])} | |\n\n"
        f"Against the goal p99 compute < 0.2 ms: the period's own work {goal} it "
        f"(CPU-time p99 {_us(ls['compute_s']['p99'])}); the real-time node on this shared machine {live_goal} it "
        f"(wall-clock p99 {_us(lv['compute_s']['p99'])}, which counts the time the node was preempted "
        f"inside a period; load average {d['load_average_1min_end']:g} at the end on {d['cores']} cores).\n"
    )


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
