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
@pytest.mark.parametrize("n_sent", [N_PROCESS, pytest.param(N_IN_PROCESS, marks=pytest.mark.slow)])
def test_a_running_proxy_process_survives_and_counts_hostile_datagrams(tmp_path, n_sent):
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
        items = corpus(session.forward, n_sent, ptype, width, seed=14 if n_sent == N_PROCESS else 17, far_seq=True)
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
    assert leg["received"] == n_sent + 2 - drops
    assert leg["received"] == sum(leg["rejected"].values()) + leg["datagrams"] + leg["handshakes"]
    print(f"\nproxy process: {n_sent} hostile + 1 probe, kernel dropped {drops}: rejected "
          f"{ {r: v for r, v in leg['rejected'].items() if v} }, logged {leg['datagrams']}, handshakes {leg['handshakes']}")
    if drops == 0:  # none lost in the kernel (the flow control above makes this the normal case)
        assert leg["rejected"] == want
        assert leg["datagrams"] == taken + 1
    else:
        assert all(leg["rejected"][r] <= want[r] for r in want)
    tx.close()
    out.close()


def _node_process(side, key_file, peer_port, tmp_path):
    """`python -m passivelink node SIDE` as a user starts it (1 kHz, 10 min at most; SIGTERM ends it)."""
    return subprocess.Popen([sys.executable, "-m", "passivelink", "node", side, "free-motion", "--duration", "600",
                             "--set", "simulation.dt_s=0.001", "--listen", "127.0.0.1:0",
                             "--peer", f"127.0.0.1:{peer_port}", "--key-file", str(key_file),
                             "--out", str(tmp_path / side), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _handshake_as_peer(side, key, dest, sock):
    """Be the node's peer for the session handshake (live/session.py); returns the session keys once
    the node has them. The peer's t0 is told as far in the past, so the node's sequence window
    (its estimate of the peer's current step) admits every sequence number below 2^53 the corpus uses."""
    from passivelink.live.session import ACCEPT, HELLO, HS_SIZE

    hs = Handshake(key)
    peer_t0 = clock() - 1e9
    if side == "slave":  # the test is the master: HELLO, the slave's ACCEPT, CONFIRM
        sid, nonce_m = 0x5E55, b"m" * 16
        deadline = time.monotonic() + 60.0
        while True:
            sock.sendto(hs.encode(HELLO, sid, nonce_m, bytes(16), clock(), 0.0, 0.0, peer_t0), dest)
            sock.settimeout(0.5)
            try:
                data = sock.recv(65536)
            except socket.timeout:
                assert time.monotonic() < deadline, "no ACCEPT from the slave"
                continue
            msg = hs.decode(data) if len(data) == HS_SIZE else None
            if msg and msg[0] == ACCEPT:
                break
        _, _, _, nonce_s, ta, tb, tc, _ = msg
        sock.sendto(hs.encode(CONFIRM, sid, nonce_m, nonce_s, tc, clock(), clock(), peer_t0), dest)
        return derive_keys(key, sid, nonce_m, nonce_s), 2  # handshake messages the node counts
    # the test is the slave: the master HELLOs until answered; one ACCEPT
    sock.settimeout(60.0)
    while True:
        data = sock.recv(65536)
        msg = hs.decode(data) if len(data) == HS_SIZE else None
        if msg and msg[0] == HELLO:
            break
    _, sid, nonce_m, _, ta, _, _, _ = msg
    nonce_s = b"s" * 16
    sock.sendto(hs.encode(ACCEPT, sid, nonce_m, nonce_s, ta, clock(), clock(), peer_t0), dest)
    return derive_keys(key, sid, nonce_m, nonce_s), 1


@pytest.mark.live  # two real node processes on the wall clock
@pytest.mark.slow
@pytest.mark.parametrize("side", ["master", "slave"])
def test_a_running_node_process_survives_and_counts_100k_hostile_datagrams(side, tmp_path):
    """`passivelink node master|slave` as a user starts it, the test its peer (a real session
    handshake), then 100k hostile datagrams under that session's key on its socket, paced by the
    kernel's view of its receive queue. It must still run, still accept a genuine packet, and its
    report count every datagram by the reason it was made for (exactly, when the kernel dropped none)."""
    key_file = write_key_file(tmp_path / "key")
    key = read_key_file(key_file)
    peer = sink()
    proc = _node_process(side, key_file, peer.getsockname()[1], tmp_path)
    try:
        line = proc.stdout.readline()
        assert line.startswith("ready"), line + proc.stderr.read()
        host, port = json.loads(line[len("ready"):])["listen"].rsplit(":", 1)
        dest = (host, int(port))
        keys, hs_count = _handshake_as_peer(side, key, dest, peer)
        rx_key = keys.forward if side == "slave" else keys.backward
        # the node runs with the session once its own data packets arrive (tagged with its tx key)
        tx_codec = pk.Codec(keys.backward if side == "slave" else keys.forward)
        tx_type = pk.TYPE_BACKWARD if side == "slave" else pk.TYPE_FORWARD
        peer.settimeout(30.0)
        while True:
            data = peer.recv(65536)
            if tx_codec.decode(data, tx_type, None).__class__ is not str:
                break
        ptype, width = widths()[side]
        items = corpus(rx_key, N_IN_PROCESS, ptype, width, seed=15 if side == "slave" else 16)
        want, fresh = node_expectation(items)
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for part in batches(items, SLICE, SLICE_BYTES // 2):
            t_wait = time.monotonic() + 30.0
            while (udp_socket_state(dest[1]) or (0, 0))[0] > SLICE_BYTES // 2 and time.monotonic() < t_wait:
                time.sleep(0.001)
            for data, _ in part:
                tx.sendto(data, dest)
        t_wait = time.monotonic() + 30.0
        while (udp_socket_state(dest[1]) or (0, 0))[0] > 0 and time.monotonic() < t_wait:
            time.sleep(0.01)
        time.sleep(0.05)  # the last slice read from the socket and counted (a period or two)
        state = udp_socket_state(dest[1])
        assert proc.poll() is None, proc.stderr.read()  # still running after all of it
        probe_seq = 10**9  # above every fresh sequence number of the corpus: accepted if the node still takes packets
        tx.sendto(pk.Codec(rx_key).encode(ptype, probe_seq, clock(), (0.0,) * width), dest)
        time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 143, stderr
    assert "Traceback" not in stderr
    rep = json.loads(stdout)  # the report (--json; the "ready" line was read above)
    got = rep["packets"]
    drops = state[1] if state is not None else 0
    counted = sum(got[r] for r in pk.DROP_REASONS) + got["accepted"] + got["superseded"]
    print(f"\n{side} process: {N_IN_PROCESS} hostile + 1 probe, kernel dropped {drops}; counted {counted}: "
          f"{ {r: got[r] for r in pk.DROP_REASONS if got[r]} }, accepted + superseded "
          f"{got['accepted'] + got['superseded']}, handshakes {got['handshake']}")
    assert got["handshake"] >= hs_count
    assert counted == N_IN_PROCESS + 1 - drops
    if drops == 0:
        assert {r: got[r] for r in pk.DROP_REASONS} == want
        assert got["accepted"] + got["superseded"] == fresh + 1  # + the probe
    else:
        assert all(got[r] <= want[r] for r in want)
    trace_rows = rep["timing"]["steps"]
    assert trace_rows > 0 and rep["stopped_by"] == "SIGTERM"
    tx.close()
    peer.close()
