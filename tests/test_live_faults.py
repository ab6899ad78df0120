"""Faults keep data (real processes, real time): a killed node, a killed orchestrator, SIGTERM, a
stall longer than the watchdog, an injected clock offset between the nodes, and a long node run
whose memory must not grow. Judged on what the runs recorded (a loaded machine skips steps)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from passivelink.live.orchestrate import _host_t0, LiveOptions, run_live
from passivelink.live.stream import read_stream
from passivelink.scenario.loader import to_toml
from passivelink.trace.trace import read_trace
from test_live_run import BIN, assert_bounded_and_passive, assert_watchdog_follows_the_node_clock, \
    live_scenario

pytestmark = [pytest.mark.live, pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")]


def children(pid):
    """PIDs of the direct children of `pid` (Linux /proc)."""
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out += [int(x) for x in (task / "children").read_text().split()]
        except OSError:
            pass
    return out


def cmdline(pid):
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def alive(pid):
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[1].split()[0] != "Z"
    except OSError:
        return False


def start_live(tmp_path, duration_s):
    sc = live_scenario(duration_s=duration_s)
    (tmp_path / "sc.toml").write_text(to_toml(sc))
    out = tmp_path / "out"
    proc = subprocess.Popen([str(BIN / "passivelink"), "live", str(tmp_path / "sc.toml"), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return sc, out, proc


def wait_for_rows(out, side, rows, proc, timeout_s=120):
    """Until the node's row stream holds `rows` rows (its flushes: the run is under way)."""
    path = out / "nodes" / f"{side}.arrows"
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and proc.poll() is None:
        if path.exists():
            try:
                if read_stream(path)[0].shape[0] >= rows:
                    return
            except Exception:
                pass
        time.sleep(0.1)
    raise AssertionError(f"{side} never streamed {rows} rows")


def node_pids(proc):
    kids = {}
    for pid in children(proc.pid):
        c = cmdline(pid)
        for name in ("node master", "node slave", " proxy "):
            if name in c:
                kids[name.strip().split()[-1]] = pid
    return kids


def test_a_killed_node_keeps_every_trace_up_to_the_fault_and_live_merges_what_exists(tmp_path):
    sc, out, proc = start_live(tmp_path, duration_s=8.0)
    try:
        wait_for_rows(out, "slave", 2000, proc)  # two flushes: the slave has run >= 2 s
        os.kill(node_pids(proc)["slave"], signal.SIGKILL)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 2, err
    line = err.strip().splitlines()[-1]
    assert line.startswith("error: slave died (exit -9)") and "kept and merged what was recorded" in line, err
    timing = json.loads((out / "timing.json").read_text())
    assert [f["process"] for f in timing["faults"]] == ["slave"] and timing["faults"][0]["exit"] == -9
    # the killed slave: its rows up to its last flush, kept as its trace
    slave = read_trace(out / "nodes" / "slave.parquet")
    assert slave.info["recovered"]["rows"] == slave.array.shape[0] >= 2000
    assert slave.array.shape[0] % 1000 == 0  # whole flushes of 1 s (1000 rows) each
    # the master was stopped (SIGTERM) and wrote its full trace and report
    master = read_trace(out / "nodes" / "master.parquet")
    assert master.info["stopped_by"] == "SIGTERM" and master.array.shape[0] >= slave.array.shape[0]
    # the merge: what both have, up to the fault
    tr = read_trace(out / "trace.parquet")
    assert tr.array.shape[0] == slave.array.shape[0] < sc.n_steps
    assert np.array_equal(tr["x_s"], slave["x_s"]) and np.array_equal(tr["x_m"], master["x_m"][:tr.array.shape[0]])
    assert (out / "metrics.json").exists() and (out / "figure.png").exists()


def test_killing_live_stops_its_children_and_they_write_their_traces(tmp_path):
    sc, out, proc = start_live(tmp_path, duration_s=60.0)
    try:
        wait_for_rows(out, "master", 1000, proc)
        kids = node_pids(proc)
        assert set(kids) == {"master", "slave", "proxy"}
        proc.kill()  # kill -9: no chance to clean up; the children get SIGTERM from the kernel
        proc.wait()
        end = time.monotonic() + 60
        while any(alive(p) for p in kids.values()) and time.monotonic() < end:
            time.sleep(0.1)
        assert not any(alive(p) for p in kids.values())  # before: they ran on for their whole duration
    finally:
        for p in children(proc.pid):
            os.kill(p, signal.SIGKILL)
        proc.stdout.close()
        proc.stderr.close()
    for side in ("master", "slave"):
        tr = read_trace(out / "nodes" / f"{side}.parquet")
        assert tr.info["stopped_by"] == "SIGTERM" and 1000 <= tr.array.shape[0] < sc.n_steps
        assert not (out / "nodes" / f"{side}.arrows").exists()  # converted, then removed
    assert (out / "nodes" / "proxy.parquet").exists()


def test_sigterm_to_live_exits_143_and_keeps_what_was_recorded(tmp_path):
    sc, out, proc = start_live(tmp_path, duration_s=30.0)
    try:
        wait_for_rows(out, "slave", 1000, proc)
        proc.terminate()
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    timing = json.loads((out / "timing.json").read_text())
    assert timing["signal"] == "SIGTERM" and timing["faults"] == []
    assert read_trace(out / "trace.parquet").array.shape[0] >= 1000


def test_a_stall_longer_than_the_watchdog_resumes_through_the_ramp(tmp_path):
    """The slave's own loop blocked for 2 s (> the 0.25 s timeout): the packets queued meanwhile look
    fresh, but the watchdog trips at the resuming step, and the command goes on from the one
    rendered through the stall (no force step), ramping over RAMP_S."""
    sc = live_scenario(duration_s=4.0, loss=0.0)
    res = run_live(sc, "proposed", tmp_path / "out", LiveOptions(stalls={"slave": ["1.0:2.0"]}))
    tr = res.trace
    ran = tr["ran_s"]
    clk = np.where(ran == 1, tr.t + tr["late_s"], np.nan)
    executed = np.flatnonzero(ran == 1)
    gaps = np.diff(clk[executed])
    i = int(np.argmax(gaps))
    before, resume = executed[i], executed[i + 1]
    assert gaps[i] >= 1.9  # the injected stall, as the node's clock recorded it
    assert tr["watchdog_s"][resume] == 1 and tr["gain_s"][resume] == 0.0
    # the rendered command at resume is the one of the last step before the stall (exactly) ...
    slave = read_trace(res.out / "nodes" / "slave.parquet")
    f0, c, k = slave["f0"], slave["c"], slave["k"]
    assert (f0[resume], c[resume], k[resume]) == (f0[before], c[before], k[before])
    # ... so the force the device renders moves by no more than one period of motion there
    f = slave["f_act"]
    assert abs(f[resume] - f[resume - 1]) < 0.05  # the issue measured 0.69 N; normal is ~0.002 N
    # and the watchdog did what its clock and packets say, the stall included, on every step
    trips = assert_watchdog_follows_the_node_clock(tr.t, ran, tr["late_s"], tr["rx_seq_s"], tr["watchdog_s"],
                                                   tr["gain_s"])
    assert trips == res.timing["slave"]["watchdog"]["trips"] >= 1
    # bounded, though not within the 30 mm of an undisturbed run: after 2 s frozen the slave catches
    # up with a master that kept moving (measured 35.8 mm once on the 1 kHz live scenario)
    assert_bounded_and_passive(tr, x_max_m=0.06)


def test_an_injected_clock_offset_is_recovered_within_its_uncertainty(tmp_path):
    """The slave's clock reads OFFSET s ahead (a second machine). Oracle: NTP's bound -- the true
    offset lies within estimate +- uncertainty, for every estimate either node logged; and the
    merge with ages="offset" gives the packet ages a shared clock gives (checked against the
    sequence-number ages, as tests/test_live_run.py does for clock ages)."""
    offset = 0.37
    sc = live_scenario(duration_s=3.0)
    res = run_live(sc, "proposed", tmp_path / "out",
                   LiveOptions(side_args={"slave": ["--inject-clock-offset", offset]}, ages="offset"))
    tr, timing = res.trace, res.timing
    for side, truth in (("master", offset), ("slave", -offset)):  # estimate of (peer clock - own clock)
        est = timing[side]["session"]["clock_offset"]
        assert est["samples"] >= 1
        assert abs(est["offset_s"] - truth) <= est["uncertainty_s"], (side, est)
        s = side[0]
        logged = np.isfinite(tr[f"clock_offset_{s}"])
        assert logged[-1]  # an estimate from early on, on every later row
        assert np.all(np.abs(tr[f"clock_offset_{s}"][logged] - truth) <= tr[f"clock_unc_{s}"][logged] + 1e-12)
        assert np.nanmax(tr[f"clock_unc_{s}"]) < 0.05  # the handshake is relayed at once: a ms, not the 50-150 ms delay
    # corrected ages vs sequence-number ages (see test_live_merge_rebuilds_the_trace_...)
    ok = np.flatnonzero(np.isfinite(tr["T1"]) & (tr["ran_s"] == 1))
    j = tr["rx_seq_s"][ok].astype(np.int64)
    steps_age = (ok - j) * sc.simulation.dt_s
    diff = tr["T1"][ok] - steps_age
    skew, send_max = timing["start_skew_s"], timing["master"]["timing"]["compute_s"]["max"]
    unc = tr["clock_unc_s"][ok]
    assert np.all(diff <= tr["late_s"][ok] + skew + unc + 1e-9)
    assert np.all(diff >= -tr["late_m"][j] - send_max - skew - unc - 1e-9)
    # live-merge of the node files, as on two machines: its default (auto) takes the offset ages
    from passivelink.cli.main import main as cli_main

    nodes = res.out / "nodes"
    with pytest.raises(SystemExit) as exc:
        cli_main(["live-merge", "--master", str(nodes / "master.parquet"), "--slave", str(nodes / "slave.parquet"),
                  "--proxy-log", str(nodes / "proxy.parquet"), "--out", str(tmp_path / "merged"), "--json"])
    assert exc.value.code == 0
    merged = read_trace(tmp_path / "merged" / "trace.parquet")
    for c in ("T1", "T2", "x_s", "delay_fwd"):
        assert np.array_equal(merged[c], tr[c], equal_nan=True), c
    # --match time: the rows paired by the instant from t0 and the offset estimate. The slave's t0 is
    # on a clock 0.37 s ahead (1850 periods): the estimate takes that out, and what remains is this
    # host's real start skew, within the estimate's uncertainty + one period
    with pytest.raises(SystemExit) as exc:
        cli_main(["live-merge", "--master", str(nodes / "master.parquet"), "--slave", str(nodes / "slave.parquet"),
                  "--match", "time", "--out", str(tmp_path / "timed"), "--json"])
    assert exc.value.code == 0
    rm = read_trace(tmp_path / "timed" / "trace.parquet").info["row_match"]
    dt = sc.simulation.dt_s
    true_skew = _host_t0(timing["slave"]) - _host_t0(timing["master"])  # one host: one clock
    assert abs(rm["skew_s"] - true_skew) <= rm["uncertainty_s"] + 1e-9
    assert abs(rm["shift_steps"] * dt + true_skew) <= 2 * rm["uncertainty_s"] + dt


def test_a_long_node_run_streams_its_rows_and_its_memory_stays_flat(tmp_path):
    """A node with a 1-hour scenario, stopped after ~20 s. Memory must not depend on the duration
    (the rows were one preallocated array: ~0.5 GB an hour here) nor grow with the rows logged."""
    from passivelink.live.keys import write_key_file

    key = write_key_file(tmp_path / "key")
    # a 1 kHz rig (an hour at the preset's 5 kHz is beyond the 10 M-step cap of a run)
    proc = subprocess.Popen([str(BIN / "passivelink"), "node", "master", "free-motion", "--duration", "3600",
                             "--set", "simulation.dt_s=0.001", "--listen", "127.0.0.1:0", "--peer", "127.0.0.1:9", "--key-file", str(key),
                             "--out", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    samples = []
    try:
        assert proc.stdout.readline().startswith("ready")
        t_end = time.monotonic() + 20.0
        while time.monotonic() < t_end:
            rss_kb = int(next(x for x in Path(f"/proc/{proc.pid}/status").read_text().splitlines()
                              if x.startswith("VmRSS")).split()[1])
            samples.append((time.monotonic(), rss_kb))
            time.sleep(0.5)
        rows_on_disk = read_stream(tmp_path / "master.arrows")[0].shape[0]
        proc.terminate()
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    t = np.array([s[0] for s in samples])
    rss = np.array([s[1] for s in samples], dtype=float)
    late = t >= t[0] + 5.0  # after start-up (pyarrow, the writer thread, the first batches)
    slope_kb_s = np.polyfit(t[late], rss[late], 1)[0]
    print(f"RSS {rss[late].min():.0f}-{rss[late].max():.0f} kB, slope {slope_kb_s:.1f} kB/s, {rows_on_disk} rows on disk")
    assert rows_on_disk >= 5000  # streamed as it ran (a loaded machine runs fewer steps, all logged)
    # the rows alone are ~0.5 MB/s here; what grows now is allocator noise
    assert slope_kb_s < 50.0
    # the node's rows for 1 h, preallocated as before, were 3.6e6 x ~70 columns x 8 B = ~2 GB, and the
    # operator reference 86 MB more; nothing of the node is proportional to the duration now
    # (tests/test_live_memory.py checks that without timing; scripts/live_memory.py measured 195 MB)
    assert rss.max() < 1_000_000
    tr = read_trace(tmp_path / "master.parquet")
    assert tr.array.shape[0] >= rows_on_disk and tr.info["stopped_by"] == "SIGTERM"
