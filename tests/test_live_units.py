"""Pieces of the live layer that need no real time: watchdog, blending, proxy delay schedule,
simulated devices, CLI input errors; and the proxy relay (in-process, loopback), which does run the
proxy's real-time loop (marked `live`)."""

import signal
import socket
import threading

import numpy as np
import pytest

from passivelink.channel.models import link_delays
from passivelink.cli.main import main as cli_main
from passivelink.live import packets as pk
from passivelink.live.net import open_socket, parse_addr, parse_window
from passivelink.controllers import get_controller
from passivelink.live.node import node_columns
from passivelink.live.proxy import FATE_LOST, FATE_RELAYED, LOG_ROWS_DEFAULT, DelaySchedule, Leg, LogRing, Proxy, make_leg
from passivelink.live.safety import Watchdog, blend, hold_command
from passivelink.live.session import SessionBook, derive_keys
from passivelink.live.signals import stop_on_signals
from passivelink.scenario import config as cfg


def test_watchdog_trips_after_timeout_ramps_down_and_recovers():
    wd = Watchdog(timeout_s=0.25, ramp_s=0.1, last_valid=0.0)
    dt = 0.001
    trips = []
    gains = []
    for k in range(1200):
        t = k * dt
        got = t < 0.3 or t >= 0.8  # packets stop at 0.3 s and come back at 0.8 s
        if wd.update(t, got):
            trips.append(t)
        gains.append(wd.gain)
    g = np.array(gains)
    assert trips == [pytest.approx(0.549, abs=1.5e-3)]  # first period more than 0.25 s after the last packet (0.299 s)
    assert g[540] == 1.0 and g[int(0.66 / dt)] == 0.0  # fully safe 0.1 s after tripping
    assert np.all(np.diff(g[540:700]) <= 0) and np.max(np.abs(np.diff(g))) <= dt / 0.1 + 1e-12  # a ramp, no step
    assert g[int(0.85 / dt)] < 1.0 and g[-1] == 1.0  # resumes smoothly once packets are back
    assert wd.trips == 1 and wd.tripped_time_s == pytest.approx(0.8 - 0.549, abs=2e-3)


def test_blend_interpolates_impedance_commands():
    cmd, safe = (1.0, 2.0, 3.0), hold_command(0.01, 250.0, 31.0, 0.0, 0.0)
    assert blend(1.0, cmd, safe) == cmd and blend(0.0, cmd, safe) == safe
    assert blend(0.25, cmd, safe) == pytest.approx(tuple(0.25 * a + 0.75 * b for a, b in zip(cmd, safe)))
    assert safe == (2.5, 31.0, 250.0)


def test_delay_schedule_chunk0_is_the_simulators_channel_and_later_chunks_are_seeded():
    link = cfg.Link(delay=cfg.UniformDelay(low_s=0.05, high_s=0.15), loss=cfg.BernoulliLoss(probability=0.05))
    n, dt = 500, 0.001
    ref = link_delays(link, 3, 1, n, dt)
    s = DelaySchedule(link, 3, 1, dt, chunk=n, max_delay_s=2.0)
    got = np.array([s.delay(k) for k in range(n)])
    assert np.array_equal(got, ref, equal_nan=True)
    later = [s.delay(k) for k in range(n, 3 * n)]
    again = DelaySchedule(link, 3, 1, dt, chunk=n, max_delay_s=2.0)
    assert np.array_equal(later, [again.delay(k) for k in range(n, 3 * n)], equal_nan=True)
    assert np.nanmin(later) >= 0.05 and np.nanmax(later) <= 0.15
    sine = cfg.Link(delay=cfg.SinusoidalDelay(mean_s=0.1, amplitude_s=0.05, frequency_hz=1.0))
    s = DelaySchedule(sine, 0, 1, dt, chunk=100, max_delay_s=2.0)
    k = 1234  # time-varying delays follow the packet's send time, chunk or not
    assert s.delay(k) == pytest.approx(0.1 + 0.05 * np.sin(2 * np.pi * k * dt))


@pytest.mark.live  # the proxy's relay loop in a thread, on the wall clock
def test_proxy_relays_with_the_models_delays_and_losses():
    link = cfg.Link(delay=cfg.ConstantDelay(value_s=0.02), loss=cfg.BernoulliLoss(probability=0.3))
    n = 200
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.settimeout(2.0)
    lsock = open_socket(("127.0.0.1", 0))
    keys = derive_keys(b"z" * 32, 7, b"m" * 16, b"s" * 16)  # a session the proxy knows (as from its handshake)
    codec = pk.Codec(keys.forward)
    book = SessionBook(b"z" * 32)
    book.add(keys)
    leg = Leg("forward", lsock, sink.getsockname(), DelaySchedule(link, 5, 1, 0.001, n, 2.0), book)
    px = Proxy([leg], duration_s=None)
    th = threading.Thread(target=px.run, daemon=True)
    th.start()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for k in range(n):
        tx.sendto(codec.encode(pk.TYPE_FORWARD, k, 0.0, (0.0,) * 5), lsock.getsockname())
    tx.sendto(b"garbage", lsock.getsockname())  # not a packet: rejected, counted, never relayed
    expected = link_delays(link, 5, 1, n, 0.001)
    keep = int(np.sum(np.isfinite(expected)))
    got = set()
    while len(got) < keep:
        data, _ = sink.recvfrom(4096)
        got.add(codec.decode(data, pk.TYPE_FORWARD).seq)  # only authenticated packets come through
    px.stop_reason = "test"
    th.join(2.0)
    assert got == set(np.nonzero(np.isfinite(expected))[0].tolist())
    assert leg.received == n + 1 and leg.rejected["truncated"] == 1 and sum(leg.rejected.values()) == 1
    rows = px.log_array()
    assert np.array_equal(rows[:, 2], np.arange(n))
    assert np.array_equal(rows[:, 6] == FATE_LOST, np.isnan(expected))
    relayed = rows[rows[:, 6] == FATE_RELAYED]
    assert np.all(relayed[:, 5] - relayed[:, 3] >= 0.02 - 1e-9)  # never early
    for s in (sink, lsock, tx):
        s.close()


def test_simulated_devices_log_the_documented_columns():
    from passivelink.engine.prepare import prepare
    from passivelink.live.device import make_device

    sc = cfg.Scenario(environment=cfg.Environment(walls=[cfg.Wall(position_m=0.0)]))
    inp = prepare(sc, "proposed")
    m = make_device("sim", "master", sc, inp, 50.0, {})
    s = make_device("sim", "slave", sc, inp, 1.0, {})
    m.read(0)
    m.command(0, 0.0, 0.0, 0.0)
    assert m.log_columns == ("x", "v", "f_h", "x_ref") and len(m.log_values()) == 4
    s.read(0)
    assert s.contact(0) == (0.0, 0.0, 0.0) and s.force_sensor(0) == 0.0  # the wall at 0 is not yet touched
    assert abs(s.command(0, 5.0, 0.0, 0.0)) == 1.0  # saturates at the node's force limit
    assert s.coast(1) == 1.0  # a stalled period keeps the last command
    cols, where = node_columns(get_controller("tdpa"), "master", m.log_columns)
    assert cols[where["x"]] == "x_m" and cols[where["f_h"]] == "f_h" and "st.e_in" in cols


def test_sigint_and_sigterm_only_record_the_stop_reason():
    class Loop:
        stop_reason = None

    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        for loop in (Loop(), Loop()):  # the node and the proxy share one handler
            stop_on_signals(loop)
            signal.raise_signal(signal.SIGTERM)
            assert loop.stop_reason == "SIGTERM"
        signal.raise_signal(signal.SIGINT)  # no KeyboardInterrupt: recorded on the last loop
        assert loop.stop_reason == "SIGINT"
    finally:
        for s, h in saved.items():
            signal.signal(s, h)


def test_address_and_window_parsing():
    assert parse_addr("127.0.0.1:9000") == ("127.0.0.1", 9000)
    assert parse_addr("[::1]:5") == ("::1", 5)
    assert parse_window("1.0:0.05") == (1.0, 0.05)
    for bad in ("nohost", "h:x", "h:70000"):
        with pytest.raises(ValueError):
            parse_addr(bad)
    with pytest.raises(ValueError):
        parse_window("1.0")


@pytest.mark.parametrize("argv,needle", [
    (["node", "master", "free-motion", "--peer", "127.0.0.1:9", "--key-file", "/nonexistent/k", "--listen", "127.0.0.1:0"], "cannot read"),
    (["node", "slave", "free-motion", "--peer", "127.0.0.1:9", "--key-file", "K", "--listen", "127.0.0.1:0", "-c", "nope"], "controller 'nope'"),
    (["node", "slave", "free-motion", "--peer", "nowhere", "--key-file", "K", "--listen", "127.0.0.1:0"], "HOST:PORT"),
    (["node", "slave", "free-motion", "--peer", "127.0.0.1:9", "--key-file", "K"], "exactly one of --listen"),
    (["node", "slave", "free-motion", "--peer", "127.0.0.1:9", "--key-file", "K", "--listen", "127.0.0.1:0", "--device", "nomodule:x"], "cannot load"),
    (["proxy", "--listen", "127.0.0.1:0", "--to", "127.0.0.1:9", "--key-file", "K", "--back-to", "127.0.0.1:9"], "backward leg"),
    (["proxy", "--listen", "127.0.0.1:0", "--to", "127.0.0.1:9", "--key-file", "K", "--outage", "soon"], "--outage"),
    (["live", "free-motion", "--inject-stall", "proxy:1:1"], "SIDE"),
    (["keygen", "--out", "K"], "exists"),
])
def test_live_commands_reject_bad_input_in_one_line(tmp_path, monkeypatch, capsys, argv, needle):
    monkeypatch.chdir(tmp_path)
    from passivelink.live.keys import write_key_file

    write_key_file(tmp_path / "K")
    with pytest.raises(SystemExit) as exc:
        cli_main(argv)
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2
    assert err.startswith("error:") and needle in err and "\n" not in err


def test_log_ring_keeps_the_newest_rows_and_counts_the_rest():
    ring = LogRing(3)
    nums = [ring.append((0, k, k, 0.0, 0.0, np.nan, 4, 0)) for k in range(5)]
    assert nums == [0, 1, 2, 3, 4] and len(ring) == 3 and ring.dropped == 2
    ring.update(0, 9.0, FATE_RELAYED)  # overwritten long ago: nothing happens
    ring.update(4, 1.5, FATE_RELAYED)
    a = ring.array()
    assert a[:, 1].tolist() == [2, 3, 4] and a[2, 5] == 1.5 and a[2, 6] == FATE_RELAYED
    assert np.all(a[:2, 6] == 4)
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError):
            LogRing(bad)


def test_proxy_memory_stays_bounded_once_its_log_is_full():
    """The proxy's log grew ~220 B per datagram without bound; with log_rows it stops growing, and
    the report still counts every datagram's fate."""
    import tracemalloc

    from passivelink.live.clock import clock
    from passivelink.cli.live_cmd import proxy as proxy_command
    import inspect

    # the CLI spells the default out (it must not import the proxy at start-up): keep them equal
    assert inspect.signature(proxy_command).parameters["log_rows"].default.default == LOG_ROWS_DEFAULT
    key = b"m" * 32
    keys = derive_keys(key, 7, b"m" * 16, b"s" * 16)
    codec = pk.Codec(keys.forward)
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    out.bind(("127.0.0.1", 0))
    lsock = open_socket(("127.0.0.1", 0))
    # 1 s scenario: delay chunks of 1000 packets, so the schedule's chunk cache (4 chunks) is full early
    sc = cfg.Scenario(simulation=cfg.Simulation(duration_s=1.0))
    leg = make_leg("forward", "forward", lsock, out.getsockname(), sc, key, log_rows=1000)
    leg.book.add(keys)
    px = Proxy([leg])
    px.t0 = clock()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def feed(a, b):
        for k in range(a, b, 200):
            for j in range(k, min(b, k + 200)):
                tx.sendto(codec.encode(pk.TYPE_FORWARD, j, 0.0, (0.0,)), lsock.getsockname())
            while leg.received < min(b, k + 200):
                px._receive(0, clock())
            px._release(clock() + 10.0)  # the default channel's delay has passed: relay them all

    feed(0, 30000)
    tracemalloc.start()
    try:
        m0 = tracemalloc.get_traced_memory()[0]
        feed(30000, 60000)
        grown = tracemalloc.get_traced_memory()[0] - m0
    finally:
        tracemalloc.stop()
    # measured: 33 kB here; unbounded, 30k more datagrams were 3.7 MB (this ring) / ~6.6 MB (the old lists)
    assert grown < 256 * 1024, grown
    rep = px.report()["legs"]["forward"]
    assert rep["received"] == rep["datagrams"] == rep["relayed"] == 60000 and rep["log_rows_dropped"] == 59000
    assert px.log_array()[:, 2].tolist() == list(range(59000, 60000))  # the newest rows, in order
    for s in (out, lsock, tx):
        s.close()
