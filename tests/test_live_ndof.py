"""The live nodes on n axes: safety limits per axis and as a norm, the watchdog hold on every axis,
the handshake refusing a peer of another dof / passivity mode, the dry run and bad values.

(The n-D node pair in lockstep equal to simulate() bit for bit is in tests/test_live_lockstep.py;
the real `passivelink live` run of the oblique wall in tests/test_live_run.py.)

Oracles: the norm limit scales the impedance command by s = F_max/|F|, so the force it renders at
the sample instant, F = f0 - c v - k x, has norm F_max and F's direction (to 1e-12, rounding of a
few products); the per-axis limit is each axis's actuator saturation: under sampled rendering the
command is (F, 0, 0) and the applied force is clip(F_i, -F_max,i, F_max,i) exactly; the brake
engages on |v| although no |v_i| alone exceeds its limit.
"""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from passivelink.live import session as ss
from passivelink.live.dryrun import LoopbackSocket, dry_run
from passivelink.live.node import (LIMIT_FORCE, LIMIT_FORCE_NORM, LIMIT_VELOCITY, LIMIT_VELOCITY_NORM, Node,
                                   NodeConfig)
from passivelink.live.safety import (Limits, LimitsError, brake_command, hold_command, impedance_force, norm_limit,
                                     velocity_exceeded)
from passivelink.plants.base import Plant
from passivelink.trace.trace import read_trace
from test_live_lockstep import oblique_scenario

KEY = bytes(range(32))
TOL = 1e-12


# --- the safety functions -----------------------------------------------------------------------------
vec3 = st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3).map(np.array)
pos3 = st.lists(st.floats(0.0, 1e3), min_size=3, max_size=3).map(np.array)


@settings(max_examples=300, deadline=None)
@given(f0=vec3, c=pos3, k=pos3, x=vec3, v=vec3, limit=st.floats(1e-3, 1e3))
def test_norm_limit_keeps_the_direction_and_gives_the_limit_as_norm(f0, c, k, x, v, limit):
    x, v = x * 1e-3, v * 1e-3  # mm and mm/s scale states: forces of all sizes around the limit
    cmd = (f0, c, k)
    f = impedance_force(cmd, x, v)
    out, s = norm_limit(cmd, x, v, limit)
    g = impedance_force(out, x, v)
    norm = np.linalg.norm(f)
    if norm <= limit:
        assert s == 1.0 and all(np.array_equal(a, b) for a, b in zip(out, cmd))
        return
    assert 0.0 < s < 1.0
    assert abs(np.linalg.norm(g) - limit) <= TOL * limit
    assert np.max(np.abs(g / np.linalg.norm(g) - f / norm)) <= TOL  # the same direction
    assert np.all(out[1] >= 0.0) and np.all(out[2] >= 0.0)  # a passive impedance stays passive


def test_norm_limit_on_one_axis_is_the_magnitude_limit():
    out, s = norm_limit((-30.0, 2.0, 100.0), 0.01, -0.5, 10.0)
    assert impedance_force(out, 0.01, -0.5) == pytest.approx(-10.0, rel=TOL) and s == pytest.approx(10 / 30.0)
    assert norm_limit((3.0, 0.0, 0.0), 0.0, 0.0, math.inf) == ((3.0, 0.0, 0.0), 1.0)


def test_velocity_limit_per_axis_and_as_a_norm():
    v = np.array([0.8, -0.8, 0.0])  # |v| = 1.13 m/s, along the diagonal
    assert velocity_exceeded(v, [1.0, 1.0, 1.0], 1.0) == (False, True)  # no axis alone exceeds 1 m/s
    assert velocity_exceeded(v, [1.0, 0.7, 1.0], math.inf) == (True, False)
    assert velocity_exceeded(v, [1.0] * 3, 1.2) == (False, False)


def test_limits_per_axis_are_one_value_for_every_axis_or_one_per_axis():
    assert Limits(force_N=5.0, velocity_m_per_s=(1.0, 2.0, 3.0)).axes(3) == ((5.0,) * 3, (1.0, 2.0, 3.0))
    for bad, match in ((Limits(force_N=(1.0, 2.0)), "2 values for 3 axes"), (Limits(velocity_m_per_s=0.0), "> 0"),
                       (Limits(force_norm_N=-1.0), "force_norm_limit_N"), (Limits(force_N=(1.0, math.nan, 1.0)), "> 0")):
        with pytest.raises(LimitsError, match=match):
            bad.axes(3)


# --- a node on a plant whose state the test sets -------------------------------------------------------
class HeldPlant(Plant):
    """An n-axis plant at a fixed state that renders F = f0 - c v - k x at the sample instant and
    records every command (the node's full command, after its safety layer)."""

    port_model = False

    def __init__(self, nd, x, v):
        self.ndof = nd
        self.x, self.v = np.array(x, dtype=float), np.array(v, dtype=float)
        self.commands = []

    def read(self, k):
        self._last_read = (self.x.copy(), self.v.copy())
        return self._last_read

    def contact(self, k):
        z = np.zeros(self.ndof)
        return z, z.copy(), z.copy()

    def command(self, k, f0, c, k_):
        cmd = tuple(np.broadcast_to(np.asarray(a, dtype=float), (self.ndof,)).copy() for a in (f0, c, k_))
        self.commands.append(cmd)
        self._last_force = impedance_force(cmd, self.x, self.v)
        return self._last_force

    def log_values(self):
        return self._last_read

    def state(self):
        return self.x, self.v


def lone_node(side, plant, limits, controller="direct", steps=20, **cfg_extra):
    """A node without a peer (no packets: its watchdog trips after the timeout) driven `steps`
    periods on simulated time against `plant`; returns the node and its report."""
    sc = oblique_scenario("per-axis", duration_s=1.0)
    cfg = NodeConfig(side=side, scenario=sc, controller=controller, key=KEY, peer=("127.0.0.1", 9), limits=limits,
                     **cfg_extra)
    node = Node(cfg, device=plant, sock=LoopbackSocket())
    now = [0.0]
    node.clock = lambda: now[0]
    node.begin(0.0)
    for k in range(steps):
        now[0] = k * node.dt
        node._step(k, now[0])
    node.rows_valid = steps
    return node, node.report(_Timing(), False, "test")


class _Timing:
    def report(self, steps):
        return {"steps": steps}


X_FAR = (0.2, 0.1, 0.0)  # the slave far from where the (silent) master holds it: |F| ~ 56 N under direct


def test_node_scales_a_force_vector_beyond_the_norm_limit_to_the_limit_keeping_its_direction():
    free, _ = lone_node("slave", HeldPlant(3, X_FAR, (0.0, 0.0, 0.0)), Limits(force_N=math.inf))
    limited_plant = HeldPlant(3, X_FAR, (0.0, 0.0, 0.0))
    node, rep = lone_node("slave", limited_plant, Limits(force_N=math.inf, force_norm_N=10.0))
    assert len(limited_plant.commands) == 20
    for (a, b) in zip(free.dev.commands, limited_plant.commands):
        f, g = impedance_force(a, free.dev.x, free.dev.v), impedance_force(b, node.dev.x, node.dev.v)
        assert np.linalg.norm(f) > 50.0  # far beyond the limit: the case under test
        assert abs(np.linalg.norm(g) - 10.0) <= TOL * 10.0
        assert np.max(np.abs(g / np.linalg.norm(g) - f / np.linalg.norm(f))) <= TOL
    rows = node.trace()
    assert np.all(rows["limited"].astype(int) & LIMIT_FORCE_NORM)
    assert rep["limits"]["force_norm_limited_periods"] == 20 and rep["limits"]["force_limited_periods"] == 0
    assert rep["limits"]["force_norm_N"] == 10.0
    # the node logs the command it sent, per axis: f0.i - c.i v_i - k.i x_i is the limited force
    g = np.column_stack([rows[f"f0.{i}"] - rows[f"c.{i}"] * node.dev.v[i] - rows[f"k.{i}"] * node.dev.x[i]
                         for i in range(3)])
    assert np.allclose(np.linalg.norm(g, axis=1), 10.0, rtol=TOL, atol=0)


def test_node_brakes_on_the_speed_although_no_axis_alone_exceeds_its_limit():
    v = (0.8, 0.8, 0.0)  # |v| = 1.13 m/s obliquely; 0.8 m/s on each moving axis
    node, rep = lone_node("slave", HeldPlant(3, (0.001, 0.0, 0.0), v),
                          Limits(velocity_m_per_s=1.0, velocity_norm_m_per_s=1.0))
    brake = brake_command(node.brake_b, node.local_b, node.local_k)
    for cmd in node.dev.commands:
        assert all(np.array_equal(a, np.broadcast_to(b, (3,))) for a, b in zip(cmd, brake))
    bits = node.trace()["limited"].astype(int)
    assert np.all(bits & LIMIT_VELOCITY_NORM) and not np.any(bits & LIMIT_VELOCITY)
    assert rep["limits"]["velocity_norm_limited_periods"] == 20 and rep["limits"]["velocity_limited_periods"] == 0
    # per axis only (no norm limit): no brake at 0.8 m/s an axis; an axis limit of 0.7 m/s brakes
    node, rep = lone_node("slave", HeldPlant(3, (0.001, 0.0, 0.0), v), Limits(velocity_m_per_s=1.0))
    assert rep["limits"]["velocity_limited_periods"] == 0 and rep["limits"]["velocity_norm_limited_periods"] == 0
    node, rep = lone_node("master", HeldPlant(3, (0.0, 0.0, 0.0), v), Limits(velocity_m_per_s=(1.0, 0.7, 1.0)))
    assert rep["limits"]["velocity_limited_periods"] == 20
    assert np.all(node.trace()["limited"].astype(int) & LIMIT_VELOCITY)


def test_watchdog_hold_on_every_axis_with_one_gain():
    """No packets: the slave's watchdog trips after 0.25 s; over the 0.1 s ramp its command goes to the
    hold PD at the position of the trip on every axis, with one gain g for all axes."""
    x = (0.003, -0.002, 0.001)
    plant = HeldPlant(3, x, (0.0, 0.0, 0.0))
    steps = int(0.45 / 0.0002)
    node, rep = lone_node("slave", plant, Limits(), steps=steps)
    tr = node.trace()
    assert rep["watchdog"]["trips"] == 1 and rep["watchdog"]["tripped_at_end"]
    g = tr["gain"]
    assert g[0] == 1.0 and g[-1] == 0.0 and np.all(np.diff(g) <= 0)  # one gain column: the same g on every axis
    hold = hold_command(np.array(x), node.hold_k, node.hold_b, node.local_b, node.local_k)
    for a, b in zip(plant.commands[-1], hold):
        assert np.array_equal(a, b)  # g = 0: exactly the hold PD, axis by axis
    assert np.all(hold[0] == node.hold_k * np.array(x)) and np.all(hold[2] == node.local_k + node.hold_k)
    # mid-ramp: command = g * controller + (1 - g) * hold on every axis with the row's one g
    j = int(np.flatnonzero((g > 0.3) & (g < 0.7))[0])
    ctrl = [tr[f"{p}.{i}"][0] for p in ("f0", "c", "k") for i in range(3)]  # before the trip: the controller's
    mix = np.array([tr[f"{p}.{i}"][j] for p in ("f0", "c", "k") for i in range(3)])
    safe = np.concatenate([np.broadcast_to(h, (3,)) for h in hold])
    assert np.allclose(mix, g[j] * np.array(ctrl) + (1 - g[j]) * safe, rtol=1e-12, atol=1e-12)


# --- the handshake --------------------------------------------------------------------------------------
def _pair(sc_master, sc_slave, controller="tdpa"):
    socks = {s: LoopbackSocket() for s in ("master", "slave")}
    nodes = {}
    for side, sc in (("master", sc_master), ("slave", sc_slave)):
        cfg = NodeConfig(side=side, scenario=sc, controller=controller, key=KEY, peer=("127.0.0.1", 9))
        nodes[side] = Node(cfg, sock=socks[side])
        nodes[side].clock = lambda: 0.0
        nodes[side].begin(0.0)
    for _ in range(3):
        for side, other in (("master", "slave"), ("slave", "master")):
            nodes[side].poll_handshake(0.0)
            socks[other].inbox.extend(socks[side].sent)
            socks[side].sent.clear()
    return nodes


@pytest.mark.parametrize("other", ["mode", "dof"])
def test_handshake_refuses_a_peer_of_another_dof_or_passivity_mode(other):
    a = oblique_scenario("vector")
    b = oblique_scenario("per-axis") if other == "mode" else oblique_scenario("vector", dof=2)
    nodes = _pair(a, b)
    for side, node in nodes.items():
        assert node.session.keys is None  # no session: no data packet of the other is ever accepted
        assert node.stop_reason == "peer-mismatch" and node.counts["config"] >= 1
        mine = f"simulation.dof = {node.nd}, passivity mode {node.mode}"
        assert mine in node.peer_error and "\n" not in node.peer_error
    want = "per-axis" if other == "mode" else "simulation.dof = 2"
    assert want in nodes["master"].peer_error.split(";")[0]
    ok = _pair(a, oblique_scenario("vector"))
    assert ok["master"].session.keys is not None and ok["master"].session.keys == ok["slave"].session.keys
    assert ok["master"].peer_error is None and ok["slave"].stop_reason is None


def test_configuration_word_of_a_one_dof_per_axis_node_is_the_old_reserved_zero():
    assert ss.config_word(1, "per-axis") == 0
    assert ss.config_word(3, "vector") == 0x102
    assert ss.describe_config(0x102) == "simulation.dof = 3, passivity mode vector"


# --- the dry run and per-axis force limits ---------------------------------------------------------------
def test_dry_run_on_three_axes_equals_simulate_and_clamps_each_axis_at_its_own_limit(tmp_path):
    sc = oblique_scenario("vector")
    rep = dry_run(sc, "proposed", "slave", tmp_path / "free")
    assert rep["dry_run"]["equal_to_simulate"] and rep["dry_run"]["steps"] == sc.n_steps
    node_tr = read_trace(tmp_path / "free" / "slave.parquet")
    assert {"x_s.0", "x_s.2", "f_e.1", "f0.2", "f_act.2", "limited"} <= set(node_tr.columns)
    # per-axis force limits well inside the forces of that run: each axis saturates on its own
    lim = (0.3, 0.03, math.inf)
    rep = dry_run(sc, "proposed", "slave", tmp_path / "lim", limits=Limits(force_N=lim))
    tr = read_trace(tmp_path / "lim" / "slave.parquet")
    f0 = np.column_stack([tr[f"f0.{i}"] for i in range(3)])
    fa = np.column_stack([tr[f"f_act.{i}"] for i in range(3)])
    assert np.all(tr["c.0"] == 0.0) and np.all(tr["k.1"] == 0.0)  # sampled rendering: the command is (F, 0, 0)
    assert np.array_equal(fa, np.clip(f0, -np.array(lim), np.array(lim)))  # each axis clamped at its own limit
    at = np.abs(fa) >= np.array(lim) * (1 - 1e-12)
    assert at[:, 0].any() and at[:, 1].any() and (at[:, 0] & ~at[:, 1]).any() and (at[:, 1] & ~at[:, 0]).any()
    bits = tr["limited"].astype(int)
    assert np.array_equal((bits & LIMIT_FORCE) > 0, at.any(axis=1))
    assert rep["limits"]["force_limited_periods"] == int(at.any(axis=1).sum())
    assert rep["limits"]["force_N"] == [0.3, 0.03, None]
    assert not rep["dry_run"]["equal_to_simulate"]  # the limits changed the run: the comparison sees it


def _cli(args, cwd):
    return subprocess.run([sys.executable, "-m", "passivelink", *args], cwd=cwd, capture_output=True, text=True,
                          stdin=subprocess.DEVNULL, timeout=300, env=dict(os.environ))


def test_cli_dry_run_of_an_oblique_wall_pair_in_vector_mode(tmp_path):
    sc_sets = ["--set", "simulation.duration_s=0.3", "--set", "passivity.mode=vector"]
    r = _cli(["node", "master", "oblique-wall-200ms", "-c", "tdpa", *sc_sets, "--dry-run", "--json", "--out", "o"],
             tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    rep = json.loads(r.stdout[r.stdout.index("{"):])
    assert rep["dry_run"]["equal_to_simulate"] and rep["axes"] == {"dof": 3, "passivity_mode": "vector"}
    assert "x_m.2" in read_trace(tmp_path / "o" / "master.parquet").columns


BAD = [
    (["--set", "live.safety.force_limit_N=[1.0, 2.0]"], "live.safety.force_limit_N"),
    (["--set", "live.safety.velocity_limit_m_per_s=[1.0, -2.0, 1.0]"], "live.safety.velocity_limit_m_per_s"),
    (["--set", "live.safety.force_norm_limit_N=0"], "live.safety.force_norm_limit_N"),
    (["--force-norm-limit", "-1"], "--force-norm-limit"),
    (["--velocity-norm-limit", "nan"], "--velocity-norm-limit"),
]


@pytest.mark.parametrize("extra,names", BAD, ids=[b[1] for b in BAD])
def test_bad_limits_are_one_line_exit_2(tmp_path, monkeypatch, capsys, extra, names):
    from passivelink.cli.main import main as cli_main

    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        cli_main(["node", "slave", "oblique-wall-200ms", "--dry-run", "--out", "out", *extra])
    out, err = capsys.readouterr()
    err = err.strip()
    assert exc.value.code == 2 and err.startswith("error: ") and "\n" not in err and names in err, err
    assert "Traceback" not in err + out and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("mode", ["--dry-run", "real"])
def test_a_one_axis_driver_for_a_three_axis_scenario_is_refused_before_it_is_opened(tmp_path, monkeypatch, capsys,
                                                                                     mode):
    from passivelink.cli.main import main as cli_main
    from passivelink.live.keys import write_key_file

    monkeypatch.chdir(tmp_path)
    write_key_file(tmp_path / "K")
    args = ["--dry-run"] if mode == "--dry-run" else ["--peer", "127.0.0.1:9", "--key-file", "K", "--listen", "127.0.0.1:0"]
    with pytest.raises(SystemExit) as exc:
        cli_main(["node", "slave", "oblique-wall-200ms", "--device", "sim-force", "--out", "out", *args])
    out, err = capsys.readouterr()
    err = err.strip()
    assert exc.value.code == 2 and "\n" not in err and "drives 1 axis(es)" in err and "simulation.dof = 3" in err, err
    assert out == "" and sorted(p.name for p in tmp_path.iterdir()) == ["K"]
