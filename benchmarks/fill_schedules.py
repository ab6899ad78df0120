"""Throughput of the channel schedules (engine/batch.ensure_schedules -> channel/batch.fill_schedules).

    PYTHONPATH=TREE/src python benchmarks/fill_schedules.py

200 channel rows prepared in NumPy (random-delay-loss, 20 s, a normal forward delay), their held
sequences filled again 7 times on all Numba threads; prints the best rate in held steps (both
directions) per wall-clock second and per CPU-second, and the load average. Run it with each
tree's src/ first on PYTHONPATH to compare two trees.
"""
import os, time, warnings
warnings.simplefilter("ignore")
from passivelink.engine.batch import ChunkSpec, ensure_schedules, prepare_chunk
from passivelink.scenario.loader import load_scenario
sc = load_scenario("random-delay-loss", ["simulation.duration_s=20"]).with_(
    {"channel.forward.delay": {"kind": "normal", "mean_s": 0.05, "std_s": 0.01}})
inp = prepare_chunk(ChunkSpec(points=(sc,), runs=tuple((0, "proposed", s) for s in range(200)), draw_in_kernel=False))
ensure_schedules(inp)
best_w = best_c = 1e9
for _ in range(7):
    inp.scheduled = False
    w, c = time.perf_counter(), time.process_time()
    ensure_schedules(inp)
    best_w = min(best_w, time.perf_counter() - w); best_c = min(best_c, time.process_time() - c)
steps = int(inp.n_steps[inp.crow].sum()) * 2
print(f"rows {inp.crow.shape[0]}, {steps/best_w/1e6:.0f} M held steps/s wall, {steps/best_c/1e6:.0f} M per CPU-s, load {os.getloadavg()[0]:.1f}")
