"""Single-run compiled speed of the n-DOF period: steps/s at n = 1 and n = 3 (per-axis, vector).

    python benchmarks/ndof_speed.py [--json] [--repeats 7]

This measures what n-DOF costs in a single run (the batch engine's n = 1 vs n = 3 figures are
benchmarks/run.py's batch_steps_per_s_ndof1/_ndof3): one compiled `simulate()` of `oblique-wall-200ms` (10 s at 5 kHz, 2 physics sub-steps) per
controller and mode, the best of --repeats after a warm-up (the machine's speed drifts; the best is
the least disturbed), against the same scenario on one axis (the wall along x). Wall-clock numbers
of a shared VM: read the ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from datetime import datetime, timezone

from passivelink.engine.simulate import simulate
from passivelink.scenario.loader import load_scenario


def best_steps_per_s(sc, controller: str, repeats: int) -> float:
    simulate(sc, controller)  # compile / load from the cache
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        simulate(sc, controller)
        best = min(best, time.perf_counter() - t0)
    return sc.n_steps / best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    three = load_scenario("oblique-wall-200ms")
    one = load_scenario("oblique-wall-200ms", ["simulation.dof=1", "environment.walls.0.normal=[1.0]",
                                               "environment.walls.0.point_m=[0.01]", "operator.direction=[1.0]"])
    out = {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"), "machine": platform.processor() or
           platform.machine(), "load_before": os.getloadavg()[0], "steps_per_s": {}}
    for c in ("direct", "tdpa", "proposed"):
        out["steps_per_s"][c] = {
            "ndof1": best_steps_per_s(one, c, args.repeats),
            "ndof3_per_axis": best_steps_per_s(three, c, args.repeats),
            "ndof3_vector": best_steps_per_s(three.with_({"passivity.mode": "vector"}), c, args.repeats),
        }
    out["load_after"] = os.getloadavg()[0]
    if args.json:
        print(json.dumps(out, indent=1))
        return
    print(f"{out['date']}  load {out['load_before']:.2f} -> {out['load_after']:.2f}")
    for c, d in out["steps_per_s"].items():
        print(f"{c:10s} n=1 {d['ndof1'] / 1e6:6.2f} M/s   n=3 per-axis {d['ndof3_per_axis'] / 1e6:6.2f} M/s"
              f"   n=3 vector {d['ndof3_vector'] / 1e6:6.2f} M/s")


if __name__ == "__main__":
    main()
