"""Fuzzing the three live receive paths: 100k random and adversarial datagrams each, every one
counted by the reason tests/fuzzing.py worked out from how it was made.

In-process (fast): a real master node, a real slave node and a real proxy leg, each on a real
loopback UDP socket, driven through the functions their processes run (Node._step, whose drain
decodes and counts; Proxy._receive / _release). The datagrams go in slices that fit the socket
buffer, so the kernel drops none and every count is exact.

Real process (marker live): `python -m passivelink proxy` as a user starts it, attacked on its
socket with 20k datagrams; it must still be running and relaying, and its report must count each.
"""

import json
import signal
import socket
import subprocess
import sys
import time

import pytest

from fuzzing import FRESH, batches, corpus, node_expectation, proxy_expectation, udp_socket_state
from passivelink.controllers import get_controller
from passivelink.live import packets as pk
from passivelink.live.clock import clock
from passivelink.live.keys import read_key_file, write_key_file
from passivelink.live.node import Node, NodeConfig
from passivelink.live.proxy import make_leg, Proxy
from passivelink.live.session import CONFIRM, Handshake, derive_keys
from passivelink.scenario import config as cfg

KEY = bytes(range(32))
# The session the receivers are given (as their handshake would: live/session.py). The corpus signs
# with its direction key, so "authenticated" below means: under this session's key.
SESSION = derive_keys(KEY, 0x5E55, b"m" * 16, b"s" * 16)
N_IN_PROCESS = 100_000
N_PROCESS = 20_000
SLICE = 400  # datagrams per slice: below the node's max_drain (512), so one period reads a slice
SLICE_BYTES = 2 << 20  # well inside the 4 MB receive buffer (net.RECV_BUFFER_BYTES)
CONTROLLER = "proposed"


def sink():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def widths():
    c = get_controller(CONTROLLER)
    return {"slave": (pk.TYPE_FORWARD, c.forward.width), "master": (pk.TYPE_BACKWARD, c.backward.width)}


@pytest.mark.parametrize("side", ["master", "slave"])
def test_a_node_survives_and_counts_100k_hostile_datagrams(side):
    ptype, width = widths()[side]
    rx_key = SESSION.forward if side == "slave" else SESSION.backward
    items = corpus(rx_key, N_IN_PROCESS, ptype, width, seed=11 if side == "slave" else 12)
    want, fresh = node_expectation(items)
    out = sink()
    sc = cfg.Scenario(simulation=cfg.Simulation(duration_s=5.0))  # 5000 periods: more than the slices need
    node = Node(NodeConfig(side=side, scenario=sc, controller=CONTROLLER, key=KEY, peer=out.getsockname(),
                           listen=("127.0.0.1", 0)))
    dest = node.address()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    node.begin(clock())
    node.session.install(SESSION, peer_t0=float("nan"))  # no clock sample: no sequence window (not judged here)

    def counted():
        return sum(node.counts[r] for r in pk.DROP_REASONS) + node.counts["accepted"] + node.counts["superseded"]

    n, sent = 0, 0
    for part in batches(items, SLICE, SLICE_BYTES):
        for data, _ in part:
            tx.sendto(data, dest)
        sent += len(part)
        # Periods until the node has counted the slice (loopback delivers within sendto; a few
        # periods are allowed for a scheduler that lags, not a datagram that is never counted).
        for _ in range(20):
            if counted() >= sent or n >= node.n_steps:
                break
            node._step(n, clock())
            n += 1
        assert counted() == sent, (n, counted(), sent)
    assert sent == N_IN_PROCESS
    got = {r: node.counts[r] for r in pk.DROP_REASONS}
    assert got == want
    assert node.counts["accepted"] + node.counts["superseded"] == fresh
    assert node.counts["socket_errors"] == 0
    # the node went on working: it took the newest genuine packet and answered every period it ran
    newest = max(pk.HEADER.unpack_from(d, 0)[6] for d, why in items if why == FRESH)
    assert node.rx[0] == newest  # RX_SEQ
    for s in (out, tx, node.sock):
        s.close()


def test_a_proxy_leg_survives_and_counts_100k_hostile_datagrams():
    ptype, width = widths()["slave"]
    items = corpus(SESSION.forward, N_IN_PROCESS, ptype, width, seed=13, far_seq=True)
    want, taken = proxy_expectation(items)
    out = sink()
    sc = cfg.Scenario(simulation=cfg.Simulation(duration_s=5.0))
    lsock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    lsock.bind(("127.0.0.1", 0))
    lsock.setblocking(False)
    lsock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    leg = make_leg("forward", "forward", lsock, out.getsockname(), sc, KEY)
    leg.book.add(SESSION)
    px = Proxy([leg])
    px.t0 = clock()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent = 0
    for part in batches(items, SLICE, SLICE_BYTES):
        for data, _ in part:
            tx.sendto(data, lsock.getsockname())
        sent += len(part)
        for _ in range(20):
            if leg.received >= sent:
                break
            px._receive(0, clock())
            px._release(clock())
        assert leg.received == sent
    assert leg.rejected == want
    assert len(leg.log) == taken
    rep = px.report()["legs"]["forward"]
    assert rep["received"] == N_IN_PROCESS == sum(rep["rejected"].values()) + rep["datagrams"]
    for s in (out, tx, lsock):
        s.close()


@pytest.mark.live  # a real proxy process, on the wall clock
def test_a_running_proxy_process_survives_and_counts_hostile_datagrams(tmp_path):
    key_file = write_key_file(tmp_path / "key")
    key = read_key_file(key_file)
    out = sink()
    out.settimeout(10.0)
    proc = subprocess.Popen([sys.executable, "-m", "passivelink", "proxy", "--listen", "127.0.0.1:0",
                             "--to", f"127.0.0.1:{out.getsockname()[1]}", "--key-file", str(key_file), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith("ready"), line + proc.stderr.read()
        host, port = json.loads(line[len("ready"):])["proxy"][0].rsplit(":", 1)
        dest = (host, int(port))
        ptype, width = widths()["slave"]
        # the session, as the proxy learns it: from a CONFIRM it relays (tagged with the long-term key)
        session = derive_keys(key, 0x5E55, b"m" * 16, b"s" * 16)
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        tx.sendto(Handshake(key).encode(CONFIRM, session.sid, session.nonce_m, session.nonce_s, 0.0, 0.0, 0.0, 0.0), dest)
        assert len(out.recv(65536)) == 116  # relayed at once
        items = corpus(session.forward, N_PROCESS, ptype, width, seed=14, far_seq=True)
        want, taken = proxy_expectation(items)
        for part in batches(items, SLICE, SLICE_BYTES // 2):
            # Flow control from the kernel's view of the proxy's socket: send the next slice once
            # the proxy has read most of the last one (a loaded machine stalls it now and then).
            t_wait = time.monotonic() + 30.0
            while (udp_socket_state(dest[1]) or (0, 0))[0] > SLICE_BYTES // 2 and time.monotonic() < t_wait:
                time.sleep(0.001)
            for data, _ in part:
                tx.sendto(data, dest)
        t_wait = time.monotonic() + 30.0
        while (udp_socket_state(dest[1]) or (0, 0))[0] > 0 and time.monotonic() < t_wait:
            time.sleep(0.01)
        state = udp_socket_state(dest[1])
        assert proc.poll() is None, proc.stderr.read()  # still running after all of it
        # ... and still relaying: a genuine packet sent now comes out at the other end.
        while True:
            try:
                out.settimeout(0.2)
                out.recv(65536)
            except (socket.timeout, BlockingIOError):
                break
        out.settimeout(10.0)
        probe_seq = 10**9  # above every fresh sequence number of the corpus
        probe = pk.Codec(session.forward).encode(ptype, probe_seq, 0.0, (0.0,) * width)
        tx.sendto(probe, dest)
        seen = None
        while seen != probe:
            seen = out.recv(65536)
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, stderr  # stopped by SIGTERM, its report and log written first
    assert "Traceback" not in stderr
    rep = json.loads(stdout[stdout.index("{"):stdout.rindex("}") + 1])
    assert rep["stopped_by"] == "SIGTERM"
    leg = rep["legs"]["forward"]
    drops = state[1] if state is not None else 0
    # every datagram the kernel handed over is counted: rejected by reason, or logged (+ the probe),
    # or relayed as a handshake (the CONFIRM)
    assert leg["handshakes"] == 1
    assert leg["received"] == N_PROCESS + 2 - drops
    assert leg["received"] == sum(leg["rejected"].values()) + leg["datagrams"] + leg["handshakes"]
    if drops == 0:  # none lost in the kernel (the flow control above makes this the normal case)
        assert leg["rejected"] == want
        assert leg["datagrams"] == taken + 1
    else:
        assert all(leg["rejected"][r] <= want[r] for r in want)
    tx.close()
    out.close()
