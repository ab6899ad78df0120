"""The live node code, driven on simulated time through the simulator's channel schedule, is the
simulator: same halves, same devices, same order of operations, same receiver -- so the merged live
trace equals simulate() exactly. Whatever differs in a real live run is timing, nothing else."""

import math

import numpy as np
import pytest

from passivelink.live.dryrun import LoopbackSocket, handshake  # the session handshake of two lockstep nodes

from passivelink.core import layout as L
from passivelink.controllers import CONTROLLERS
from passivelink.channel.schedule import arrival_steps
from passivelink.engine.prepare import prepare
from passivelink.engine.simulate import simulate
from passivelink.live.node import Node, NodeConfig
from passivelink.live.orchestrate import merge_traces
from passivelink.scenario import config as cfg

KEY = bytes(range(32))


FakeSocket = LoopbackSocket  # the dry run's socket: deliveries scheduled by the caller


def drive_lockstep(sc, controller):
    """Run both nodes step by step on simulated time; packets arrive at the simulator's steps."""
    inp = prepare(sc, controller)
    dt = sc.simulation.dt_s
    n = sc.n_steps
    now = [0.0]
    nodes = {}
    socks = {}
    for side in ("master", "slave"):
        socks[side] = FakeSocket()
        c = NodeConfig(side=side, scenario=sc, controller=controller, key=KEY, peer=("127.0.0.1", 9))
        nodes[side] = Node(c, sock=socks[side])
        nodes[side].clock = lambda: now[0]
        nodes[side].begin(0.0)
    handshake(nodes, socks)
    arrive = {"master": arrival_steps(inp.delay_bwd, dt, inp.ring_n),  # backward packets reach the master
              "slave": arrival_steps(inp.delay_fwd, dt, inp.ring_n)}
    due = {"master": {}, "slave": {}}
    for k in range(n):
        now[0] = k * dt
        for side in ("master", "slave"):
            socks[side].inbox.extend(due[side].pop(k, []))
        for side, other in (("master", "slave"), ("slave", "master")):
            nodes[side]._step(k, now[0])
            pkt = socks[side].sent.pop()
            a = arrive[other][k]
            if a >= 0:
                due[other].setdefault(int(a), []).append(pkt)
            nodes[side].rows_valid = k + 1
    return merge_traces(nodes["master"].trace(), nodes["slave"].trace(), None, sc, controller)


LINK = cfg.Link(delay=cfg.UniformDelay(low_s=0.02, high_s=0.08), loss=cfg.BernoulliLoss(probability=0.1))


@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_node_code_in_lockstep_reproduces_the_simulator_exactly(scenario_factory, controller):
    sc = scenario_factory(duration_s=0.6, walls=[cfg.Wall(position_m=0.004)], fwd=LINK, bwd=LINK)
    sim = simulate(sc, controller, engine="reference")
    live = drive_lockstep(sc, controller)
    cols = [c for c in L.TRACE_COLUMNS if c not in ("delay_fwd", "delay_bwd")]  # the proxy fills those live
    a = np.column_stack([sim[c] for c in cols])
    b = np.column_stack([live[c] for c in cols])
    assert a.shape == b.shape
    # Tolerance: none -- the same functions on the same doubles in the same order.
    mismatch = [c for i, c in enumerate(cols) if not np.array_equal(a[:, i], b[:, i], equal_nan=True)]
    assert mismatch == []
    assert np.all(live["watchdog_m"] == 0) and np.all(live["watchdog_s"] == 0)
    assert math.isclose(live["t"][-1], sim["t"][-1])


def test_compiled_periods_of_different_controllers_never_share_code(tmp_path):
    """Regression: the period functions are generated per controller; with one shared name Numba
    linked a cached `direct` slave half into `tdpa`'s node (core/jit.specialise). In a fresh
    process: compile direct's loop first, then tdpa's node halves must still be tdpa's."""
    import subprocess
    import sys
    from pathlib import Path

    here = Path(__file__).resolve().parent
    code = (
        "import sys; sys.path.insert(0, %r)\n"
        "import numpy as np, conftest, test_live_lockstep as T\n"
        "from passivelink.engine.simulate import simulate\n"
        "from passivelink.scenario import config as cfg\n"
        "simulate(conftest.make_scenario(duration_s=0.05), 'direct')\n"
        "sc = conftest.make_scenario(duration_s=0.3, walls=[cfg.Wall(position_m=0.004)], fwd=T.LINK, bwd=T.LINK)\n"
        "a = simulate(sc, 'tdpa', engine='reference'); b = T.drive_lockstep(sc, 'tdpa')\n"
        "print(all(np.array_equal(a[c], b[c], equal_nan=True) for c in ('x_s', 'E_s', 'beta', 'x_sd', 'f_fb')))\n"
    ) % str(here)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip().splitlines()[-1] == "True"


# --- n-DOF (docs/ndof.md): the same node code on n axes ----------------------------------------------
def oblique_scenario(mode, dof=3, duration_s=0.3, **extra):
    """oblique-wall-200ms made short: the wall's surface 1 mm off the start along its 30 deg normal,
    a 3 Hz sinusoid along x into it (contact within 0.1 s), random delay and loss both ways."""
    import passivelink as pl

    sets = [f"simulation.duration_s={duration_s}", "environment.walls.0.point_m=[0.001, 0.0, 0.0]",
            'operator.reference={kind="sinusoid", amplitude_m=0.004, frequency_hz=3.0}',
            'channel.forward.delay={kind="uniform", low_s=0.02, high_s=0.05}',
            'channel.forward.loss={kind="bernoulli", probability=0.1}',
            'channel.backward.delay={kind="uniform", low_s=0.02, high_s=0.05}',
            'channel.backward.loss={kind="bernoulli", probability=0.1}', f"passivity.mode={mode}"]
    if dof == 2:
        sets += ["simulation.dof=2", "operator.direction=[1.0, 0.0]", "environment.walls.0.normal=[0.7071067811865476, 0.7071067811865476]",
                 "environment.walls.0.point_m=[0.001, 0.0]"]
    return pl.scenario("oblique-wall-200ms", *sets, *[f"{k}={v}" for k, v in extra.items()])


NDOF_CASES = [("proposed", "vector", 3), ("tdpa", "per-axis", 3), ("tdpa", "vector", 3), ("proposed", "per-axis", 3),
              ("wave", "per-axis", 2)]


@pytest.mark.parametrize("controller,mode,dof", NDOF_CASES, ids=[f"{c}-{m}-{d}dof" for c, m, d in NDOF_CASES])
def test_ndof_node_pair_in_lockstep_reproduces_the_simulator_exactly(controller, mode, dof):
    sc = oblique_scenario(mode, dof)
    sim = simulate(sc, controller, engine="reference")
    live = drive_lockstep(sc, controller)
    cols = [c for c in sim.columns if c not in ("delay_fwd", "delay_bwd")]  # the proxy fills those live
    assert "x_s.1" in cols and f"x_s.{dof - 1}" in live.columns and f"x_s.{dof}" not in cols
    a = np.column_stack([sim[c] for c in cols])
    b = np.column_stack([live[c] for c in cols])
    assert a.shape == b.shape
    # Tolerance: none -- the same functions on the same doubles in the same order.
    mismatch = [c for i, c in enumerate(cols) if not np.array_equal(a[:, i], b[:, i], equal_nan=True)]
    assert mismatch == []
    # not a vacuous equality: the slave pressed into the oblique wall, the axes coupled
    f_e = np.column_stack([sim[f"f_e.{i}"] for i in range(dof)])
    assert np.count_nonzero(np.linalg.norm(f_e, axis=1) > 1e-3) > 50
    assert np.max(np.abs(sim["x_s.1"])) > 1e-6  # the hand moves along x only: y moves through the wall
    assert np.all(live["watchdog_m"] == 0) and np.all(live["watchdog_s"] == 0)
