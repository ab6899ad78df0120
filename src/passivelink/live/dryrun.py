"""`passivelink node master|slave ... --dry-run`: the node's code against simulated plants, in lockstep.

Both nodes (this side's and its peer's) are built as a real run builds them (live/node.Node: the
compiled packed half, the safety layer, the packet codec with the run's key, the device path of
live/device.make_device) but on simulated time, without sockets: each datagram a node sends is
delivered to the other at the step the scenario's channel says (channel/schedule.arrival_steps),
as in the simulator. The devices are the simulated ones of the scenario -- on the slave its
environment: the analytic walls or the MuJoCo model -- never the hardware: the driver the
scenario or --device names is loaded and its options validated, not opened.

So a driver's configuration and a controller are checked together before anyone touches a robot:
the dry run writes the node's trace with the columns a real run writes, and compares the merged
trace with simulate() of the same scenario (equal to the last bit when no watchdog trips:
tests/test_live_lockstep.py holds that for every controller).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from ..channel.schedule import arrival_steps
from ..core import layout as L
from ..devices import check_period, load_driver
from ..devices.base import validate_options
from ..engine.prepare import prepare
from ..engine.simulate import simulate
from .clock import TimingLog
from .device import DeviceSpecError
from .node import Node, NodeConfig
from .orchestrate import merge_traces

DRY_KEY = bytes(range(32))  # no packet leaves the process: any valid key will do


class LoopbackSocket:
    """A datagram socket whose deliveries the dry run schedules."""

    def __init__(self):
        self.inbox: list[bytes] = []
        self.sent: list[bytes] = []

    def recv(self, n):
        if not self.inbox:
            raise BlockingIOError
        return self.inbox.pop(0)

    def sendto(self, data, addr):
        self.sent.append(data)

    def getsockname(self):
        return ("dry-run", 0)


def check_plants(sc) -> None:
    """Build (and drop) the scenario's slave plant if it is not a built-in one -- a MuJoCo model
    with a bad name is then a one-line DeviceSpecError before anything is printed or run (both
    nodes of a dry run are built, whichever side is asked for)."""
    from ..engine.prepare import pack_params
    from ..plants.base import PlantConfigError
    from ..plants.scenario_plants import object_plants_needed, slave_plant

    if not object_plants_needed(sc):
        return
    try:
        slave_plant(sc, pack_params(sc)).close()
    except PlantConfigError as exc:
        raise DeviceSpecError(str(exc)) from None


def check_driver_config(sc, side: str, device: str, device_args: dict) -> str:
    """Validate the scenario's plants (check_plants) and, without opening it, the driver a real run
    of `side` would use; returns a description of the driver."""
    check_plants(sc)
    section = sc.devices.master if side == "master" else sc.devices.slave
    name, opts, where = (section.driver, dict(section.options), f"devices.{side}") if device == "sim" else \
        (device, dict(device_args), "--device-arg")
    if name == "sim":
        return "the simulated device"
    if ":" in name:
        return f"factory {name} (not loaded in a dry run)"
    try:
        cls = load_driver(name, f"{where} driver")
        if getattr(cls, "ndof", 1) != sc.simulation.dof:
            raise ValueError(f"{'--device' if where == '--device-arg' else where + ' driver'} {name!r} drives {getattr(cls, 'ndof', 1)} axis(es); the scenario has "
                             f"simulation.dof = {sc.simulation.dof}")
        valid = validate_options(cls, opts, f"{where}.options" if where != "--device-arg" else where)
        check_period(cls, valid, sc.simulation.dt_s, f"{where} {name!r}")
    except ValueError as exc:
        raise DeviceSpecError(str(exc)) from None
    return f"driver {name!r} (options valid; not opened)"


def handshake(nodes, socks, now=0.0) -> None:
    """The session handshake before step 0 (live/session.py) between two lockstep nodes on loopback
    sockets, each message delivered at once."""
    for _ in range(3):
        for side, other in (("master", "slave"), ("slave", "master")):
            nodes[side].poll_handshake(now)
            socks[other].inbox.extend(socks[side].sent)
            socks[side].sent.clear()
    keys = nodes["master"].session.keys
    if keys is None or keys != nodes["slave"].session.keys:
        raise RuntimeError("the two nodes' session handshake did not complete")


def dry_run(sc, controller: str, side: str, out: Path | None, device: str = "sim",
            device_args: dict | None = None, clock=time.perf_counter, **node_options) -> dict:
    """Run both nodes in lockstep for the scenario's duration; write <out>/<side>.parquet and
    <out>/<side>-timing.json; return the node's report with a "dry_run" entry. `clock` times each
    period's compute (time.thread_time: the CPU time of the work, without the preemptions a
    loaded machine adds to wall-clock time)."""
    driver = check_driver_config(sc, side, device, device_args or {})
    sc = sc.model_copy(update={"devices": type(sc.devices)()})  # the nodes drive the simulated plants
    inp = prepare(sc, controller)
    dt = sc.simulation.dt_s
    socks = {s: LoopbackSocket() for s in ("master", "slave")}
    nodes = {}
    now = [0.0]
    for s in ("master", "slave"):
        # rows kept in memory (out=None: nothing is written until the end, so a plant that cannot be
        # built leaves no folder behind); device "sim": the scenario's simulated plant
        cfg = NodeConfig(side=s, scenario=sc, controller=controller, key=DRY_KEY, peer=("127.0.0.1", 9),
                         out=None, **node_options)
        nodes[s] = Node(cfg, sock=socks[s])
        nodes[s].clock = lambda: now[0]
        nodes[s].begin(0.0)
    handshake(nodes, socks)
    arrive = {"master": arrival_steps(inp.delay_bwd, dt, inp.ring_n),  # backward packets reach the master
              "slave": arrival_steps(inp.delay_fwd, dt, inp.ring_n)}
    due: dict[str, dict[int, list[bytes]]] = {"master": {}, "slave": {}}
    timing = TimingLog(sc.n_steps, dt)  # this side's: simulated wake-ups, measured compute
    stopped = None
    n_done = 0
    for k in range(sc.n_steps):
        now[0] = k * dt
        for s in ("master", "slave"):
            socks[s].inbox.extend(due[s].pop(k, []))
        for s, other in (("master", "slave"), ("slave", "master")):
            t0 = clock()
            nodes[s]._step(k, now[0])
            if s == side:
                timing.ran(k, now[0], 0.0)
                timing.computed(clock() - t0)
            pkt = socks[s].sent.pop()
            a = arrive[other][k]
            if a >= 0:
                due[other].setdefault(int(a), []).append(pkt)
        n_done = k + 1
        if any(nd._check_bounds() for nd in nodes.values()):
            stopped = "diverged"
            break
    for nd in nodes.values():
        nd.rows_valid = n_done
        nd.diverged = stopped == "diverged"
        nd.stop_reason = stopped or "duration"
        nd.dev.close()
    merged = merge_traces(nodes["master"].trace(), nodes["slave"].trace(), None, sc, controller)
    sim = simulate(sc, controller)
    # every column simulate() writes (x_m.0 ... on n axes) but the channel delays, which the proxy fills live
    cols = [c for c in sim.columns if c not in ("delay_fwd", "delay_bwd")]
    n = min(sim.array.shape[0], merged.array.shape[0])
    diff = 0.0
    for c in cols:
        a, b = sim[c][:n], merged[c][:n]
        both = np.isfinite(a) & np.isfinite(b)
        if np.any(np.isfinite(a) != np.isfinite(b)):
            diff = math.inf
        elif both.any():
            diff = max(diff, float(np.max(np.abs(a[both] - b[both]))))
    node = nodes[side]
    rep = node.report(timing, False, "dry-run")
    wd = int(np.nansum(merged["watchdog_m"][:n] + merged["watchdog_s"][:n])) if "watchdog_m" in merged.columns else 0
    rep["dry_run"] = {"device": driver, "steps": n_done, "max_abs_difference_to_simulate": diff,
                      "equal_to_simulate": diff == 0.0, "watchdog_periods": wd,
                      "rows_simulate": int(sim.array.shape[0]), "rows_nodes": int(merged.array.shape[0])}
    if out is not None:
        node.cfg.out = out
        node.save(rep)
    return rep


def format_dry_run(rep: dict) -> str:
    d = rep["dry_run"]
    same = "equal to simulate() to the last bit" if d["equal_to_simulate"] else \
        f"differs from simulate() by up to {d['max_abs_difference_to_simulate']:.3g}"
    cp = rep["timing"]["compute_s"]
    us = lambda v: "-" if v is None else f"{v * 1e6:.0f} us"  # noqa: E731
    lim = rep["limits"]
    return (f"dry run of the {rep['side']} node ({rep['controller']}): {d['steps']} steps in lockstep against "
            f"the simulated plants, stopped by {rep['stopped_by']}; device config: {d['device']}\n"
            f"  merged trace {same} (watchdog periods {d['watchdog_periods']})\n"
            f"  {rep['side']} limited periods: force {lim['force_limited_periods']}, velocity "
            f"{lim['velocity_limited_periods']}, force norm {lim['force_norm_limited_periods']}, velocity norm "
            f"{lim['velocity_norm_limited_periods']}\n"
            f"  {rep['side']} period compute (half, safety, device; not real time) p50 {us(cp.get('p50'))} "
            f"p99 {us(cp.get('p99'))} max {us(cp.get('max'))}")
