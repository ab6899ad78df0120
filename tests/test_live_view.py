"""The live view (live/view.py) spoken to by a real WebSocket client (`websockets`, subprotocol
foxglove.sdk.v1, the Foxglove WebSocket protocol's current name): it advertises one channel per signal group, a subscription receives the
samples the node feed sent, values intact; a full queue drops and counts instead of blocking; and
`passivelink live --view` serves a real three-process run (marked live)."""

import asyncio
import json
import struct
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("foxglove", reason="optional extra 'view' (foxglove-sdk) not installed")
websockets = pytest.importorskip("websockets", reason="optional extra 'view' (websockets) not installed")

from passivelink.controllers import get_controller  # noqa: E402
from passivelink.live.node import node_columns  # noqa: E402
from passivelink.live.view import ViewFeed, ViewServer, view_columns  # noqa: E402
from passivelink.trace.signal_groups import SIGNAL_GROUPS  # noqa: E402

# foxglove-sdk >= 0.x speaks the Foxglove WebSocket protocol under its current name, foxglove.sdk.v1
# (the messages are those of foxglove.websocket.v1, renamed)
SUBPROTOCOL = "foxglove.sdk.v1"


async def _collect(port, topics, want, timeout_s=20.0, on_subscribed=None, until=None):
    """Connect, subscribe to `topics`, return {topic: [(log_time_ns, message dict)]} once `want`
    messages arrived per topic and `until(got)` holds, if given (or the timeout passed)."""
    got = {t: [] for t in topics}
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], open_timeout=10) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        channels, sub_topic = {}, {}
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not (all(len(v) >= want for v in got.values())
                                                   and (until is None or until(got))):
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=max(0.05, deadline - time.monotonic()))
            except (asyncio.TimeoutError, websockets.ConnectionClosed):
                break
            if isinstance(raw, str):
                msg = json.loads(raw)
                if msg["op"] == "advertise":
                    for ch in msg["channels"]:
                        channels[ch["topic"]] = ch
                    subs = []
                    for t in topics:
                        if t in channels and t not in sub_topic.values():
                            sid = len(sub_topic) + 1
                            sub_topic[sid] = t
                            subs.append({"id": sid, "channelId": channels[t]["id"]})
                    if subs:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                        if on_subscribed is not None and len(sub_topic) == len(topics):
                            on_subscribed()
                continue
            assert raw[0] == 0x01  # MessageData
            sid, log_time = struct.unpack_from("<IQ", raw, 1)
            got[sub_topic[sid]].append((log_time, json.loads(raw[13:])))
    return got, channels


def _row(columns, n):
    row = np.full(len(columns), np.nan)
    for i, c in enumerate(columns):
        if c in ("x_m", "x_s", "f_fb", "E_m", "T2", "B_act"):
            row[i] = n * 1e-3 + i
    return row


def test_a_websocket_client_subscribes_and_receives_the_feeds_samples():
    ctrl = get_controller("proposed")
    server = ViewServer(ctrl.columns, 0.001, port=0)
    try:
        host, port = server.feed_address.split(":")
        m_cols, _ = node_columns(ctrl, "master", ("x", "v", "f_h", "f_fb"))
        feed = ViewFeed((host, int(port)), m_cols, "master", every=10)
        topics = ["/passivelink/positions", "/passivelink/energies"]

        def send():
            # paced: each sample offered once the sender thread has taken the previous one, so a
            # loaded machine (a slow sender thread) does not turn this test of the data path into a
            # test of the queue's drop policy (test_a_full_queue_drops_and_counts_and_never_blocks tests that)
            # (60 samples: on a loaded machine the server can forward the first ones before it has
            # handled the subscription, and those are not sent to the client)
            for n in range(0, 600):
                deadline = time.monotonic() + 5.0
                while not feed.queue.empty() and time.monotonic() < deadline:
                    time.sleep(0.0005)
                feed.offer(n, _row(m_cols, n))

        got, channels = asyncio.run(_collect(server.port, topics, want=40, on_subscribed=send))
        feed.close()
    finally:
        counts = server.close()
    assert {g.topic for g in SIGNAL_GROUPS} - {"/passivelink/waves"} <= set(channels)  # proposed has no waves
    assert channels["/passivelink/positions"]["encoding"] == "json"
    assert json.loads(channels["/passivelink/positions"]["schema"])["properties"]["x_m"]["description"].startswith("[m]")
    pos = got["/passivelink/positions"]
    assert len(pos) == 40 and feed.report()["dropped_queue_full"] == 0
    i_xm = m_cols.index("x_m")
    first = round(pos[0][1]["t"] / 1e-3)
    assert first % 10 == 0 and first <= 100  # consecutive samples from near the start
    for k, (_, msg) in enumerate(pos):
        n = first + 10 * k
        assert msg["side"] == "master" and msg["t"] == pytest.approx(n * 1e-3)
        assert msg["x_m"] == _row(m_cols, n)[i_xm]  # float64 through the datagram and JSON, exact
        assert "x_s" not in msg  # the slave's field comes in the slave's messages
    energies = got["/passivelink/energies"][0][1]
    n_e = round(energies["t"] / 1e-3)
    assert energies["e_m"] == _row(m_cols, n_e)[m_cols.index("E_m")] and energies["e_m_obs"] is None  # NaN -> null
    assert "e_s" not in energies
    assert counts["bad"] == 0 and counts["received"] >= 40


def test_a_full_queue_drops_and_counts_and_never_blocks():
    """The sender thread stuck in sendto (a wedged network stack): the loop's offers still return at
    once; what the 4-sample queue cannot take is dropped and counted."""
    import threading

    cols = node_columns(get_controller("tdpa"), "slave", ("x", "v", "f_e"))[0]
    feed = ViewFeed(("127.0.0.1", 9), cols, "slave", every=1, max_samples=4)
    release = threading.Event()
    real = feed.sock

    class Wedged:
        def sendto(self, data, addr):
            release.wait(10.0)
            return real.sendto(data, addr)

        def close(self):
            real.close()

    feed.sock = Wedged()
    row = np.zeros(len(cols))
    for n in range(1000):
        feed.offer(n, row)
    rep = feed.report()
    assert rep["offered"] == 1000 and rep["dropped_queue_full"] >= 1000 - 4 - 1  # 4 queued, 1 in sendto
    release.set()
    feed.close()
    rep = feed.report()
    assert rep["sent"] + rep["send_errors"] + rep["dropped_queue_full"] == 1000


def test_view_columns_split_by_owner():
    cols = get_controller("proposed").columns
    m, s = view_columns(cols, "master"), view_columns(cols, "slave")
    assert "x_m" in m and "x_s" in s and "T2" in m and "T1" in s and not set(m) & set(s)
    assert "t" not in m + s and "delay_fwd" not in m + s  # the proxy's columns are not the nodes'


@pytest.mark.parametrize("args, word", [(["--view", "--view-port", "70000"], "--view-port 70000"),
                                        (["--view", "--netns"], "--netns")])
def test_bad_view_options_are_one_line_errors_before_anything_runs(args, word, tmp_path, capsys):
    from test_cli import cli

    code, _, err = cli(["live", "wall-contact", "--duration", "0.5", "--out", tmp_path / "l", *args], capsys)
    assert code == 2 and word in err and err.count("\n") == 1
    assert not (tmp_path / "l").exists()


@pytest.mark.live
def test_passivelink_live_view_serves_a_real_run(tmp_path):
    port_probe = ViewServer(get_controller("proposed").columns, 0.001, port=0)
    port = port_probe.port
    port_probe.close()
    p = subprocess.Popen([sys.executable, "-m", "passivelink", "live", "wall-contact", "-c", "proposed",
                          "--duration", "4", "--out", str(tmp_path / "live"), "--view", "--view-port", str(port)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        async def connect_when_up():
            for _ in range(200):
                try:
                    # until both nodes have published: under load one may start seconds after the other
                    return await _collect(port, ["/passivelink/positions", "/passivelink/forces"], want=20, timeout_s=30,
                                          until=lambda got: {m["side"] for _, m in got["/passivelink/positions"]}
                                          == {"master", "slave"})
                except OSError:
                    await asyncio.sleep(0.1)
            raise AssertionError("the view never came up")

        got, channels = asyncio.run(connect_when_up())
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    assert "live view: ws://127.0.0.1:" in err
    sides = {m["side"] for _, m in got["/passivelink/positions"]}
    assert sides == {"master", "slave"} and len(got["/passivelink/forces"]) >= 20, {t: len(v) for t, v in got.items()}
    timing = json.loads((tmp_path / "live" / "timing.json").read_text())
    for side in ("master", "slave"):
        v = timing[side]["view"]
        assert v["offered"] > 0 and v["sent"] + v["dropped_queue_full"] + v["send_errors"] == v["offered"]
