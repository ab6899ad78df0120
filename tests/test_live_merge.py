"""The streamed merge of node files (live/merge.py) against the in-memory merge (merge_traces).

Node files from the real node code in lockstep (tests/test_live_lockstep.py's harness, rows
streamed to disk and saved as a real node saves them), a proxy log written by a real Proxy with
duplicates, losses and two sessions; merged in batches far smaller than the run so that every
batch edge is crossed. Oracle: merge_traces on the same files, read whole (the merge before it
streamed), equal bit for bit. Row matching by time: a slave that started 37 periods late on a
clock 0.25 s ahead is matched back to the rows at the same instants.
"""

import socket

import numpy as np
import pytest

from passivelink.channel.schedule import arrival_steps
from passivelink.engine.prepare import prepare
from passivelink.live.clock import TimingLog
from passivelink.live.dryrun import LoopbackSocket, handshake
from passivelink.live.merge import NodeFile, merge_node_files, read_for_analysis
from passivelink.live.node import Node, NodeConfig
from passivelink.live.orchestrate import merge_traces
from passivelink.live.proxy import (FATE_LOST, FATE_RELAYED, LOG_COLUMNS, Proxy, ProxyLogError, make_leg, open_proxy_log,
                                    read_proxy_log)
from passivelink.analysis.metrics import metrics
from passivelink.scenario import config as cfg
from passivelink.trace.trace import read_trace

KEY = bytes(range(32))
LINK = cfg.Link(delay=cfg.UniformDelay(low_s=0.02, high_s=0.06), loss=cfg.BernoulliLoss(probability=0.1))


def node_files(sc, controller, out):
    """Both nodes in lockstep on simulated time, their rows streamed to `out` and saved."""
    inp = prepare(sc, controller)
    dt = sc.simulation.dt_s
    now = [0.0]
    nodes, socks = {}, {}
    for side in ("master", "slave"):
        socks[side] = LoopbackSocket()
        nodes[side] = Node(NodeConfig(side=side, scenario=sc, controller=controller, key=KEY, peer=("127.0.0.1", 9),
                                      out=out, flush_s=0.01), sock=socks[side])
        nodes[side].clock = lambda: now[0]
        nodes[side].begin(0.0)
    handshake(nodes, socks)
    arrive = {"master": arrival_steps(inp.delay_bwd, dt, inp.ring_n), "slave": arrival_steps(inp.delay_fwd, dt, inp.ring_n)}
    due = {"master": {}, "slave": {}}
    for k in range(sc.n_steps):
        now[0] = k * dt
        for side in ("master", "slave"):
            socks[side].inbox.extend(due[side].pop(k, []))
        for side, other in (("master", "slave"), ("slave", "master")):
            nodes[side]._step(k, now[0])
            a = arrive[other][k]
            pkt = socks[side].sent.pop()
            if a >= 0:
                due[other].setdefault(int(a), []).append(pkt)
    for nd in nodes.values():
        nd.rows_valid = sc.n_steps
        nd.store.finish(sc.n_steps)
        nd.stop_reason = "duration"
        nd.save(nd.report(TimingLog(sc.n_steps, dt), False, "lockstep"))
    return out / "master.parquet", out / "slave.parquet"


def proxy_log_file(path, n, seed=0):
    """A proxy log from a real Proxy: both legs, every fate, duplicated seqs, two sessions."""
    rng = np.random.default_rng(seed)
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    sc = cfg.Scenario(simulation=cfg.Simulation(duration_s=1.0))
    legs = [make_leg(name, name, s, ("127.0.0.1", 9), sc, KEY) for name, s in zip(("forward", "backward"), socks)]
    px = Proxy(legs)
    for li, leg in enumerate(legs):
        seqs = np.concatenate([np.arange(n + 20), rng.integers(0, n, n // 5)])  # past the end, and duplicates
        rng.shuffle(seqs[n // 2:])
        for seq in seqs:
            t = float(seq) * 2e-4 + rng.uniform(0, 1e-3)
            d = rng.uniform(0.02, 0.06)
            fate = FATE_LOST if rng.random() < 0.1 else FATE_RELAYED
            leg.log.append((li, seq, seq, t, d, t + d + rng.uniform(0, 1e-4) if fate == FATE_RELAYED else np.nan, fate,
                            int(rng.random() >= 0.2)))  # 1: the nodes' session
    for s in socks:
        s.close()
    px.save(path, {"sessions": ["old", "ours"]})
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    out = tmp_path_factory.mktemp("merge")
    sc = cfg.Scenario(simulation=cfg.Simulation(duration_s=0.3), channel=cfg.Channel(forward=LINK, backward=LINK),
                      environment=cfg.Environment(walls=[cfg.Wall(position_m=0.004)]))
    m, s = node_files(sc, "proposed", out)
    return sc, m, s, proxy_log_file(out / "proxy.parquet", sc.n_steps)


def _same(a, b):
    assert a.columns == b.columns
    assert a.array.shape == b.array.shape
    assert np.array_equal(a.array, b.array, equal_nan=True)
    assert a.meta() == b.meta()


@pytest.mark.parametrize("ages", ["clock", "steps", "offset"])
def test_the_streamed_merge_equals_the_in_memory_merge_bit_for_bit(files, tmp_path, ages):
    sc, m, s, plog_path = files
    plog, pmeta = read_proxy_log(plog_path)
    mt, st = read_trace(m), read_trace(s)
    sessions = ["old", mt.info["session"]["session_id"]]  # the nodes' session is the log's session 1
    info = {"live": {"ages": ages}}
    want = merge_traces(mt, st, plog, sc, "proposed", info=info, ages=ages, proxy_sessions=sessions)
    rows, _ = open_proxy_log(plog_path)
    got = merge_node_files(NodeFile(m), NodeFile(s), tmp_path / "trace.parquet", rows, info=info, ages=ages,
                           proxy_sessions=sessions, batch_rows=97)
    assert got.rows == sc.n_steps and got.row_match.shift_steps == 0
    tr = read_trace(tmp_path / "trace.parquet")  # read back (and verified) as any trace
    _same(tr, want)
    assert np.isfinite(tr["delay_fwd"]).sum() > 0.5 * sc.n_steps
    # what metrics and the figure get: the controller's columns, same metrics as the whole trace
    assert metrics(read_for_analysis(tmp_path / "trace.parquet", "proposed", batch_rows=113)) == metrics(want)


def test_rows_are_matched_by_time_when_the_slave_started_late_on_another_clock(files, tmp_path):
    """The slave started 37 periods after the master (their wall clocks disagreed at the rendezvous)
    and its clock reads 0.25 s ahead: its row j is master row j + 37. Its file is made from the
    lockstep one accordingly (rows dropped, t0 and clock-offset estimates shifted as the nodes
    would have logged them); --match time pairs the rows of the same instant again."""
    sc, m, s, _ = files
    dt, late, ahead = sc.simulation.dt_s, 37, 0.25
    st, mt = read_trace(s), read_trace(m)
    st.array = st.array[late:].copy()
    st.info = dict(st.info, t0_monotonic=st.info["t0_monotonic"] + late * dt + ahead)
    st.array[:, st.columns.index("clock_offset")] -= ahead  # the slave's estimate of clock_m - clock_s
    mt.array[:, mt.columns.index("clock_offset")] += ahead  # the master's of clock_s - clock_m
    mt.to_parquet(tmp_path / "master.parquet")
    st.to_parquet(tmp_path / "slave.parquet")
    ref = merge_traces(read_trace(m), read_trace(s), None, sc, "proposed")  # the true pairing
    got = merge_node_files(NodeFile(tmp_path / "master.parquet"), NodeFile(tmp_path / "slave.parquet"),
                           tmp_path / "timed.parquet", match="time", batch_rows=101)
    rm = got.row_match
    assert rm.shift_steps == -late and rm.skew_s == pytest.approx(late * dt, abs=rm.uncertainty_s + 1e-12)
    tr = read_trace(tmp_path / "timed.parquet")
    assert tr.info["row_match"]["shift_steps"] == -late
    keep = [c for c in tr.columns if c not in ("clock_offset_m", "clock_offset_s")]  # shifted above on purpose
    for c in keep:
        assert np.array_equal(tr[c], ref[c][late:], equal_nan=True), c
    assert tr.t[0] == ref.t[late]  # the master's time: the first pair is master step 37
    # by step index the same files pair rows 37 periods apart: the slave's motion lags
    steps = merge_node_files(NodeFile(tmp_path / "master.parquet"), NodeFile(tmp_path / "slave.parquet"),
                             tmp_path / "steps.parquet", match="steps")
    assert steps.rows == sc.n_steps - late
    assert not np.array_equal(read_trace(tmp_path / "steps.parquet")["x_s"], ref["x_s"][:sc.n_steps - late])


def test_a_start_skew_within_the_estimate_s_uncertainty_is_no_shift(files, tmp_path):
    sc, m, s, _ = files
    st = read_trace(s)
    unc = float(np.nanmin(st["clock_unc"]))
    st.info = dict(st.info, t0_monotonic=st.info["t0_monotonic"] + 0.4 * sc.simulation.dt_s)
    st.to_parquet(tmp_path / "slave.parquet")
    got = merge_node_files(NodeFile(m), NodeFile(tmp_path / "slave.parquet"), tmp_path / "t.parquet", match="time")
    assert unc < 0.5 * sc.simulation.dt_s and got.row_match.shift_steps == 0


# --- the proxy log's integrity -----------------------------------------------------------------------
def test_single_bit_flips_of_a_proxy_log_read_back_identical_or_fail_cleanly(files, tmp_path):
    """As tests/test_parquet_integrity.py for traces: page checksums cover the numbers, the sha256
    the footer's metadata, column names and row count."""
    import random

    _, _, _, path = files
    ref, ref_meta = read_proxy_log(path)
    raw = path.read_bytes()
    rng = random.Random(1)
    outcome = {"identical": 0, "error": 0, "different": 0}
    for _ in range(200):
        b = bytearray(raw)
        b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
        p = tmp_path / "flipped.parquet"
        p.write_bytes(bytes(b))
        try:
            arr, meta = read_proxy_log(p)
        except ProxyLogError as exc:
            assert len(str(exc).splitlines()) == 1
            outcome["error"] += 1
            continue
        same = arr.shape == ref.shape and np.array_equal(arr, ref, equal_nan=True) and meta == ref_meta
        outcome["identical" if same else "different"] += 1
    print(f"\n200 single-bit flips of a {len(raw)}-byte proxy log: {outcome}")
    assert outcome["different"] == 0
    assert outcome["error"] > 200 // 3


def test_a_corrupt_proxy_log_is_a_one_line_error_of_live_merge(files, tmp_path, capsys):
    import pyarrow.parquet as pq

    from passivelink.cli.main import main

    _, m, s, path = files
    col = pq.ParquetFile(path).metadata.row_group(0).column(3)  # t_recv's data page
    raw = bytearray(path.read_bytes())
    raw[col.data_page_offset + col.total_compressed_size - 5] ^= 0x01
    bad = tmp_path / "proxy.parquet"
    bad.write_bytes(bytes(raw))
    with pytest.raises(SystemExit) as exc:
        main(["live-merge", "--master", str(m), "--slave", str(s), "--proxy-log", str(bad), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and len(err.strip().splitlines()) == 1 and err.startswith("error: "), err
    assert not (tmp_path / "o").exists()
    assert tuple(pq.read_table(bad, page_checksum_verification=False).column_names) == LOG_COLUMNS  # unverified it reads


def test_the_streamed_merge_of_three_axis_node_files_equals_the_in_memory_merge_and_the_simulation(tmp_path):
    """n-DOF: the node files of a 3-axis vector-mode pair merge (in batches of 97 rows) into the
    simulator's n-D columns, equal to merge_traces bit for bit, the plant and controller columns
    equal to simulate()'s; the proxy's delays go to the one delay_fwd/delay_bwd column."""
    from passivelink.engine.simulate import simulate
    from passivelink.live.merge import EXTRA_COLUMNS, run_columns
    from test_live_lockstep import oblique_scenario

    sc = oblique_scenario("vector", duration_s=0.2)
    m, s = node_files(sc, "tdpa", tmp_path)
    plog_path = proxy_log_file(tmp_path / "proxy.parquet", sc.n_steps)
    mt, st = read_trace(m), read_trace(s)
    sessions = ["old", mt.info["session"]["session_id"]]
    plog, _ = read_proxy_log(plog_path)
    want = merge_traces(mt, st, plog, sc, "tdpa", ages="steps", proxy_sessions=sessions)
    rows, _ = open_proxy_log(plog_path)
    merge_node_files(NodeFile(m), NodeFile(s), tmp_path / "trace.parquet", rows, ages="steps",
                     proxy_sessions=sessions, batch_rows=97)
    tr = read_trace(tmp_path / "trace.parquet")
    _same(tr, want)
    assert tr.columns == run_columns("tdpa", sc) + EXTRA_COLUMNS and "f_e.2" in tr.columns
    sim = simulate(sc, "tdpa", engine="reference")
    for c in sim.columns:
        if c not in ("delay_fwd", "delay_bwd", "T1", "T2"):  # the proxy's / the step ages
            assert np.array_equal(tr[c], sim[c], equal_nan=True), c
    assert np.isfinite(tr["delay_fwd"]).sum() > 0.5 * sc.n_steps
    assert metrics(read_for_analysis(tmp_path / "trace.parquet", "tdpa", batch_rows=113)) == metrics(want)
