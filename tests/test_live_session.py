"""Sessions bind packets (live/session.py): HKDF against RFC 5869's vectors, the handshake, and an
earlier session's datagrams, a reflected stream and an authentic far-ahead sequence number fed to
the node code in lockstep -- where a run is deterministic, so "no effect" is checked bit for bit.
"""

import math

import numpy as np
import pytest

from passivelink.live.dryrun import LoopbackSocket

from passivelink.channel.schedule import arrival_steps
from passivelink.controllers import get_controller
from passivelink.engine.prepare import prepare
from passivelink.live import packets as pk
from passivelink.live.node import Node, NodeConfig
from passivelink.live.orchestrate import merge_traces
from passivelink.live.session import (ACCEPT, CONFIRM, HELLO, HS_SIZE, ClockEstimate, Handshake, Session, derive_keys,
                                      hkdf_expand, hkdf_extract)
from passivelink.scenario import config as cfg

KEY = bytes(range(32))


@pytest.mark.parametrize("ikm,salt,info,length,prk,okm", [
    # RFC 5869, appendix A, test case 1
    ("0b" * 22, "000102030405060708090a0b0c", "f0f1f2f3f4f5f6f7f8f9", 42,
     "077709362c2e32df0ddc3f0dc47bba6390b6c73bb50f9c3122ec844ad7c2b3e5",
     "3cb25f25faacd57a90434f64d0362f2a2d2d0a90cf1a5a4c5db02d56ecc4c5bf34007208d5b887185865"),
    # test case 3: empty salt and info
    ("0b" * 22, "", "", 42,
     "19ef24a32c717b167f33a91d6f648bdf96596776afdb6377ac434c1c293ccb04",
     "8da4e775a563c18f715f802a063c5a31b8a11f5c5ee1879ec3454e5f3c738d2d9d201395faa4b61a96c8"),
])
def test_hkdf_matches_the_rfc_5869_vectors(ikm, salt, info, length, prk, okm):
    p = hkdf_extract(bytes.fromhex(salt), bytes.fromhex(ikm))
    assert p.hex() == prk
    assert hkdf_expand(p, bytes.fromhex(info), length).hex() == okm


def test_session_keys_differ_by_direction_nonce_and_session():
    a = derive_keys(KEY, 1, b"m" * 16, b"s" * 16)
    assert a.forward != a.backward
    assert a.forward != derive_keys(KEY, 1, b"m" * 16, b"t" * 16).forward
    assert a.forward != derive_keys(KEY, 2, b"m" * 16, b"s" * 16).forward
    assert a == derive_keys(KEY, 1, b"m" * 16, b"s" * 16)
    assert HS_SIZE % 8 == 4  # no data packet (24 + 8 n + 32 bytes) has a handshake's size


def _pair(t=0.0):
    """A master and a slave Session joined by an in-memory handshake at time t."""
    m, s = Session("master", KEY, t0=t, dt=0.001), Session("slave", KEY, t0=t, dt=0.001)
    hello = m.hello(t)
    out, accept = s.on_handshake(hello, t, lambda: t)
    assert out == "handshake"
    out, confirm = m.on_handshake(accept, t, lambda: t)
    assert out == "handshake" and m.keys is not None
    assert s.on_handshake(confirm, t, lambda: t) == ("handshake", None)
    assert s.keys == m.keys
    return m, s, (hello, accept, confirm)


def test_a_replayed_handshake_changes_no_session():
    m1, s1, old = _pair()  # an earlier session, captured
    m2, s2, new = _pair()  # the running one (same long-term key)
    keys = (m2.keys, s2.keys)
    hello, accept, confirm = old
    # the slave answers an old HELLO (it cannot know it is old) but keeps its session ...
    out, reply = s2.on_handshake(hello, 1.0, lambda: 1.0)
    assert out == "handshake" and reply is not None and s2.keys == keys[1]
    # ... and its answer, like the old ACCEPT, names a session the master does not have
    assert m2.on_handshake(reply, 1.0, lambda: 1.0) == ("session", None)
    assert m2.on_handshake(accept, 1.0, lambda: 1.0) == ("session", None)
    # the old CONFIRM echoes a nonce this slave never chose
    assert s2.on_handshake(confirm, 1.0, lambda: 1.0) == ("session", None)
    # reflected: each side's own message type is refused
    assert m2.on_handshake(new[0], 1.0, lambda: 1.0)[0] == "malformed"
    assert s2.on_handshake(new[1], 1.0, lambda: 1.0)[0] == "malformed"
    assert (m2.keys, s2.keys) == keys and m2.resyncs == s2.resyncs == 0
    # a tampered handshake fails its tag
    bad = bytearray(new[0])
    bad[40] ^= 1
    assert s2.on_handshake(bytes(bad), 1.0, lambda: 1.0) == ("auth", None)


def test_clock_estimate_brackets_the_true_offset():
    """Oracle: a peer clock ahead by theta, one-way delays d1, d2 >= 0 (asymmetric): every sample's
    interval theta_hat +- delta/2 contains theta (NTP's bound), and the best is the narrowest."""
    rng = np.random.default_rng(3)
    theta = 12.345
    est = ClockEstimate()
    for _ in range(50):
        ta = rng.uniform(0, 100)
        d1, d2, proc = rng.exponential(1e-3), rng.exponential(5e-3), rng.uniform(0, 1e-4)
        tb = ta + d1 + theta
        tc = tb + proc
        td = tc - theta + d2
        est.add(ta, tb, tc, td)
        assert abs(est.offset - theta) <= est.uncertainty + 1e-9
    assert est.count == 50 and len(est.samples) == 8


FakeSocket = LoopbackSocket  # the dry run's socket: deliveries scheduled by the caller


def drive(sc, controller, inject=None):
    """Both nodes in lockstep on simulated time (as tests/test_live_lockstep.py), handshake first.
    Data packets arrive at the simulator's steps; handshake messages at the next step. `inject(k,
    side, nodes, sent)` returns datagrams to put in front of `side`'s inbox at step k. Returns the
    merged trace, the nodes and every datagram each side sent, as (step, bytes)."""
    inp = prepare(sc, controller)
    dt, n = sc.simulation.dt_s, sc.n_steps
    now = [0.0]
    nodes, socks, sent = {}, {}, {"master": [], "slave": []}
    for side in ("master", "slave"):
        socks[side] = FakeSocket()
        nodes[side] = Node(NodeConfig(side=side, scenario=sc, controller=controller, key=KEY, peer=("127.0.0.1", 9)),
                           sock=socks[side])
        nodes[side].clock = lambda: now[0]
        nodes[side].begin(0.0)
    for _ in range(3):
        for side, other in (("master", "slave"), ("slave", "master")):
            nodes[side].poll_handshake(0.0)
            sent[side] += [(-1, d) for d in socks[side].sent]
            socks[other].inbox.extend(socks[side].sent)
            socks[side].sent.clear()
    arrive = {"master": arrival_steps(inp.delay_bwd, dt, inp.ring_n), "slave": arrival_steps(inp.delay_fwd, dt, inp.ring_n)}
    due = {"master": {}, "slave": {}}
    for k in range(n):
        now[0] = k * dt
        for side in ("master", "slave"):
            extra = inject(k, side, nodes, sent) if inject else []
            socks[side].inbox[:0] = list(extra)
            socks[side].inbox.extend(due[side].pop(k, []))
        for side, other in (("master", "slave"), ("slave", "master")):
            nodes[side]._step(k, now[0])
            out = socks[side].sent
            sent[side] += [(k, d) for d in out]
            data = out.pop()  # the step's data packet is its last datagram
            for d in out:  # handshake messages: at the other side's next step
                due[other].setdefault(k + 1, []).append(d)
            out.clear()
            a = arrive[other][k]
            if a >= 0:
                due[other].setdefault(int(a), []).append(data)
            nodes[side].rows_valid = k + 1
    return merge_traces(nodes["master"].trace(), nodes["slave"].trace(), None, sc, controller), nodes, sent


LINK = cfg.Link(delay=cfg.UniformDelay(low_s=0.02, high_s=0.08), loss=cfg.BernoulliLoss(probability=0.1))


def test_an_earlier_session_a_reflected_stream_and_a_far_sequence_number_change_nothing(scenario_factory):
    """The issue's attack: the datagrams of an earlier run with the same key, replayed 100 steps early
    (so their sequence numbers are ahead of the genuine stream), each side's own packets reflected
    back at it, and one packet that authenticates under the running session with a sequence number
    10^6 ahead. Oracle: the attacked run equals the clean run bit for bit (slave motion, felt
    force, every column), and every injected datagram is counted by its reason, none accepted."""
    sc = scenario_factory(duration_s=0.8, walls=[cfg.Wall(position_m=0.004)], fwd=LINK, bwd=LINK)
    controller = "proposed"
    _, _, earlier = drive(sc, controller)  # session A, captured
    clean, clean_nodes, _ = drive(sc, controller)
    width = get_controller(controller).forward.width
    injected = {"master": {"data": 0, "hs": []}, "slave": {"data": 0, "hs": []}}
    far_at = 300

    early = {"master": {}, "slave": {}}  # side -> step -> session A's datagrams from the other side
    for side, other in (("master", "slave"), ("slave", "master")):
        for step, d in earlier[other]:
            early[side].setdefault(max(0, step - 100), []).append(d)  # 100 steps ahead of their time

    def inject(k, side, nodes, sent):
        out = list(early[side].get(k, []))
        own = [d for step, d in sent[side] if step == k - 1 and len(d) != HS_SIZE]  # reflected: its own last packet
        out += own
        for d in out:
            if len(d) == HS_SIZE:
                injected[side]["hs"].append(d)
            else:
                injected[side]["data"] += 1
        if side == "slave" and k == far_at:  # authentic under the running session, 10^6 ahead
            out.append(nodes["slave"].session.rx.encode(pk.TYPE_FORWARD, k + 10**6, k * sc.simulation.dt_s,
                                                         (0.0,) * width))
        return out

    attacked, nodes, _ = drive(sc, controller, inject)
    assert injected["slave"]["data"] > 1000 and injected["master"]["data"] > 1000
    cols = [c for c in attacked.columns if c not in ("delay_fwd", "delay_bwd")]
    differ = [c for c in cols if not np.array_equal(attacked[c], clean[c], equal_nan=True)]
    assert differ == []  # x_s, f_fb (the felt force), f_s, gains, watchdogs, rx_seq, ...
    for side in ("master", "slave"):
        got, ref = nodes[side].counts, clean_nodes[side].counts
        for key in ("accepted", "superseded", "stale"):
            assert got[key] == ref[key], (side, key)
        assert got["auth"] == ref["auth"] + injected[side]["data"], side  # A's data and the reflections
    hs_types = {side: [Handshake(KEY).decode(d)[0] for d in injected[side]["hs"]] for side in injected}
    # the slave: A's CONFIRMs name no nonce it chose; A's HELLOs are answered (with a new nonce) and
    # change nothing; the master: A's ACCEPTs and those answers name another session
    assert nodes["slave"].counts["session"] == hs_types["slave"].count(CONFIRM) > 0
    assert nodes["slave"].counts["handshake"] == clean_nodes["slave"].counts["handshake"] + hs_types["slave"].count(HELLO)
    assert nodes["master"].counts["session"] == hs_types["master"].count(ACCEPT) + hs_types["slave"].count(HELLO)
    assert nodes["slave"].counts["ahead"] == 1 and clean_nodes["slave"].counts["ahead"] == 0
    assert nodes["slave"].session.keys == nodes["master"].session.keys and nodes["slave"].session.resyncs == 0


def test_the_window_bounds_what_an_authentic_high_sequence_can_lock_out(scenario_factory):
    """Within the window an authentic packet ahead of the stream is accepted (it might be genuine):
    the genuine packets are then stale until they pass it -- for at most the window (0.1 s), shorter
    than the watchdog's timeout, so the slave never drops into its hold."""
    sc = scenario_factory(duration_s=0.8, fwd=cfg.Link(delay=cfg.ConstantDelay(value_s=0.01)),
                          bwd=cfg.Link(delay=cfg.ConstantDelay(value_s=0.01)))
    width = get_controller("proposed").forward.width
    at = 300

    def inject(k, side, nodes, sent):
        if side == "slave" and k == at:
            limit = nodes["slave"].session.step_limit(k * sc.simulation.dt_s)
            return [nodes["slave"].session.rx.encode(pk.TYPE_FORWARD, int(math.floor(limit)), 0.3, (0.0,) * width),
                    nodes["slave"].session.rx.encode(pk.TYPE_FORWARD, int(math.floor(limit)) + 1, 0.3, (0.0,) * width)]
        return []

    tr, nodes, _ = drive(sc, "proposed", inject)
    c = nodes["slave"].counts
    assert c["ahead"] == 1  # one beyond the window: dropped
    rx = tr["rx_seq_s"]
    taken = int(np.nanmax(rx[at:at + 5]))
    window_steps = round(nodes["slave"].session.window_s / sc.simulation.dt_s)
    assert abs(taken - (at + window_steps)) <= 1  # the one at the edge: accepted
    fresh = np.flatnonzero(np.diff(rx[at:]) > 0)  # genuine packets taken again ...
    resumed = at + 1 + fresh[0]
    assert (resumed - at) * sc.simulation.dt_s <= nodes["slave"].session.window_s + 0.01 + 0.002  # ... within window + delay
    assert np.all(tr["watchdog_s"] == 0)


def _play_master(sc, key_file, out, earlier=None):  # noqa: C901 (one scripted exchange)
    """The test plays the master against a real `passivelink node slave` process: the handshake, then
    a genuine stream for ~1.5 s. With `earlier` (datagrams captured from an earlier session), each
    period also sends the next of those and reflects every data packet the slave sent back at it.
    Returns (what the master sent, attack counts, the slave's report, its trace, whether the slave
    read its socket after the last datagram)."""
    import json
    import socket
    import subprocess
    import time

    from passivelink.live.keys import read_key_file
    from passivelink.trace.trace import read_trace
    from test_live_run import BIN, _ready, handshake_as_master, node_clock

    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    proc = subprocess.Popen([str(BIN / "passivelink"), "node", "slave", str(out.parent / "sc.toml"), "--listen", "127.0.0.1:0",
                             "--peer", f"127.0.0.1:{sink.getsockname()[1]}", "--key-file", str(key_file),
                             "--out", str(out), "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sent, attack = [], {"data": 0, "confirm": 0, "hello": 0, "reflected": 0}
    try:
        host, port = _ready(proc)["listen"].rsplit(":", 1)
        dest = (host, int(port))
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sess = handshake_as_master(tx, sink, dest, read_key_file(key_file), sc.simulation.dt_s)
        sent += [sess.hello(time.monotonic())]  # (what a capture of the handshake holds: HELLO ...)
        sent += [sess.hs.encode(CONFIRM, sess.sid, sess.nonce_m, sess.keys.nonce_s, 0.0, 0.0, 0.0, sess.t0)]  # ... CONFIRM
        tx.sendto(sent[0], dest)  # a probe: the slave answers it like any HELLO of its session
        attack["own_hello"] = 1
        sink.setblocking(False)
        width = get_controller(sc.controller).forward.width
        t_end, k = time.monotonic() + 1.5, 0
        while k < 1500 and time.monotonic() < t_end and proc.poll() is None:
            d = sess.tx.encode(pk.TYPE_FORWARD, k, time.monotonic(), (0.0,) * width)
            tx.sendto(d, dest)
            sent.append(d)
            if earlier is not None:
                if k < len(earlier):
                    old = earlier[k]
                    tx.sendto(old, dest)
                    if len(old) == HS_SIZE:
                        attack["hello" if Handshake(read_key_file(key_file)).decode(old)[0] == HELLO else "confirm"] += 1
                    else:
                        attack["data"] += 1
                while True:
                    try:
                        back = sink.recv(65536)
                    except BlockingIOError:
                        break
                    if len(back) != HS_SIZE:
                        tx.sendto(back, dest)  # the slave's own packet, reflected
                        attack["reflected"] += 1
            k += 1
            time.sleep(0.001)
        t_last = time.monotonic()
        stdout, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
        sink.close()
    assert proc.returncode == 0, err
    rep = json.loads(stdout[stdout.index("{"):stdout.rindex("}") + 1])
    tr = read_trace(out / "slave.parquet")
    read_all = rep["t0_monotonic"] + np.nanmax(node_clock(tr.t, tr["ran"], tr["late"])) > t_last
    return sent, k, attack, rep, tr, read_all


@pytest.mark.live
def test_a_running_slave_takes_nothing_from_an_earlier_session_or_its_own_reflected_stream(tmp_path):
    """Two runs of a real slave process with the same key file; the second gets, interleaved with
    its genuine stream, every datagram the master sent in the first (its HELLO and CONFIRM and
    1500 data packets, with the same sequence numbers) and each of its own packets reflected back.
    Exact when the slave read its socket to the end (it says so by its clock): none of them is
    accepted, each counted by its reason, and the genuine stream is taken as in a quiet run."""
    from passivelink.live.keys import write_key_file
    from passivelink.scenario.loader import to_toml
    from test_live_run import live_scenario

    key_file = write_key_file(tmp_path / "key")
    sc = live_scenario(duration_s=2.5)
    (tmp_path / "sc.toml").write_text(to_toml(sc))
    earlier, _, _, _, _, _ = _play_master(sc, key_file, tmp_path / "a")
    sent, genuine, attack, rep, tr, read_all = _play_master(sc, key_file, tmp_path / "b", earlier=earlier)
    p = rep["packets"]
    assert rep["stopped_by"] == "duration" and attack["data"] >= 100 and attack["reflected"] >= 100
    assert attack["hello"] == attack["confirm"] == 1
    got = (p["accepted"] + p["superseded"], p["auth"], p["session"])
    want = (genuine, attack["data"] + attack["reflected"], attack["confirm"])
    if read_all:
        assert got == want
        assert p["stale"] == 0 and p["ahead"] == 0  # nothing of session A got past its tag
    else:
        assert all(g <= w for g, w in zip(got, want))
    # the slave kept the session of its own master: no re-sync, and rx_seq only ever the genuine ones
    assert rep["session"]["resyncs"] == 0 and rep["session"]["established"]
    rx = tr["rx_seq"][np.isfinite(tr["rx_seq"])]
    assert np.all(np.diff(rx) >= 0) and (rx.size == 0 or rx.max() < genuine)
