"""Live runs: real processes, real UDP, real time (short runs; no wall-clock latency assertions).

What a live run is compared against: the simulation of the same scenario. The proxy gives packet k
the simulator's delay and loss for packet k, so the channel is the same packet for packet; what
differs is timing -- a packet whose delay ends close to a period boundary is picked up one period
later (or earlier) than in the simulation because of proxy and scheduler latency, the delay-rate
estimate sees real timestamps, and a stall skips control steps. Those shift the tracking metrics
by a few per cent on a quiet machine; the tolerances below are wider because these machines stall
and the test suite may share them with other work.
"""

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from passivelink.controllers import get_controller
from passivelink.engine.simulate import simulate
from passivelink.live import packets as pk
from passivelink.live.keys import read_key_file, write_key_file
from passivelink.live.orchestrate import LiveOptions, netns_unavailable, run_live
from passivelink.scenario import config as cfg
from passivelink.scenario.loader import to_toml
from passivelink.trace.trace import read_trace

pytestmark = pytest.mark.live  # every test here runs processes in real time (make test-fast skips them)

BIN = Path(sys.executable).parent
EPS_W = 1e-9


def live_scenario(duration_s=3.0, loss=0.05, seed=4):
    link = cfg.Link(delay=cfg.UniformDelay(low_s=0.05, high_s=0.15), loss=cfg.BernoulliLoss(probability=loss))
    return cfg.Scenario(
        name="live-test", controller="proposed",
        simulation=cfg.Simulation(duration_s=duration_s, seed=seed),
        operator=cfg.Operator(reference=cfg.Sinusoid(amplitude_m=0.012, frequency_hz=0.5)),
        environment=cfg.Environment(walls=[cfg.Wall(position_m=0.006)]),  # in contact 20 % of the time
        channel=cfg.Channel(forward=link, backward=link),
    )


def assert_bounded_and_passive(tr):
    assert not tr.diverged
    assert np.all(np.isfinite(tr["x_m"])) and np.all(np.isfinite(tr["x_s"]))
    assert np.max(np.abs(tr["x_s"])) < 0.03  # the reference stays within 12 mm; the wall is at 6 mm
    # Observed slave power after the PC is never negative (where the controller, not the watchdog,
    # commands the slave). Tolerance EPS_W: the PC makes P_s exactly 0 when it acts.
    normal = (tr["watchdog_s"] == 0) & (tr["gain_s"] == 1.0)
    assert np.nanmin(tr["P_s"][normal]) >= -EPS_W


@pytest.fixture(scope="module")
def loopback_run(tmp_path_factory):
    """`passivelink live` through the proxy: proposed, 50-150 ms uniform delay, 5 % loss, 3 s."""
    d = tmp_path_factory.mktemp("live")
    sc = live_scenario()
    (d / "sc.toml").write_text(to_toml(sc))
    r = subprocess.run([str(BIN / "passivelink"), "live", str(d / "sc.toml"), "--duration", "3", "--out", str(d / "out"),
                        "--json", "--compare-sim"], capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr
    return d / "out", json.loads(r.stdout), sc


def test_live_run_through_the_proxy_stays_bounded_and_passive(loopback_run):
    out, rows, sc = loopback_run
    tr = read_trace(out / "trace.parquet")
    assert tr.source == "live" and tr.array.shape[0] == sc.n_steps
    assert_bounded_and_passive(tr)
    # Synchronisation error bounded: the simulation's maximum reaches 4.4 mm on this scenario.
    assert np.max(np.abs(tr["x_m"] - tr["x_s"])) < 0.008
    for name in ("metrics.json", "timing.json", "figure.png"):
        assert (out / name).exists()
    timing = json.loads((out / "timing.json").read_text())
    for side in ("master", "slave"):
        t = timing[side]
        assert t["stopped_by"] == "duration" and t["timing"]["steps"] == sc.n_steps
        assert set(t["timing"]["wake_late_s"]) == {"p50", "p99", "max"}
        assert t["packets"]["accepted"] > 100 and t["packets"]["auth"] == 0
    assert timing["proxy"]["legs"]["forward"]["lost"] > 0


def test_live_metrics_land_close_to_the_simulation(loopback_run):
    out, rows, sc = loopback_run
    live, sim = rows["proposed (live)"], rows["proposed (simulation)"]
    assert sim == json.loads((out / "metrics-sim.json").read_text())
    # Relative tolerances (see the module docstring for why they are not zero).
    for key, rel in (("rms_position_error_m", 0.15), ("max_position_error_m", 0.15),
                     ("peak_free_motion_feedback_N", 0.25), ("force_tracking_rmse_N", 0.3)):
        assert live[key] == pytest.approx(sim[key], rel=rel), key
    assert not live["diverged"]
    # The channel itself is the simulator's: every packet the simulation loses is lost live.
    tr = read_trace(out / "trace.parquet")
    ref = simulate(sc, "proposed", engine="reference")
    for col in ("delay_fwd", "delay_bwd"):
        lost_sim = np.isnan(ref[col])
        assert np.all(np.isnan(tr[col][lost_sim]))
        both = ~lost_sim & np.isfinite(tr[col])
        assert both.sum() > 0.8 * (~lost_sim).sum()  # the rest: steps skipped in a stall (never sent)
        assert np.all(tr[col][both] >= ref[col][both] - 1e-9)  # the proxy never releases early


def test_live_run_across_two_network_namespaces(tmp_path):
    reason = netns_unavailable()
    if reason:
        pytest.skip(f"network-namespace test skipped: {reason}")
    sc = live_scenario(duration_s=2.0)
    res = run_live(sc, "proposed", tmp_path / "out", LiveOptions(netns=True))
    assert res.timing["mode"] == "netns+proxy"
    assert_bounded_and_passive(res.trace)
    assert np.max(np.abs(res.trace["x_m"] - res.trace["x_s"])) < 0.008
    for side in ("master", "slave"):
        assert res.timing[side]["packets"]["accepted"] > 100
    sim = simulate(sc, "proposed", engine="reference")
    from passivelink.analysis.metrics import metrics

    assert res.metrics["rms_position_error_m"] == pytest.approx(metrics(sim)["rms_position_error_m"], rel=0.15)


def test_watchdog_holds_on_a_cut_link_and_the_run_recovers(tmp_path):
    sc = live_scenario(duration_s=3.5, loss=0.0)
    res = run_live(sc, "proposed", tmp_path / "out", LiveOptions(outage="1.0:1.0"))
    tr, timing = res.trace, res.timing
    t = tr.t
    assert timing["master"]["watchdog"]["trips"] >= 1 and timing["slave"]["watchdog"]["trips"] >= 1
    # Last packets before the cut arrive by 1.15 s (150 ms delay); trip 0.25 s later, ramp 0.1 s.
    hold = (t >= 1.55) & (t < 2.0)
    assert np.all(tr["watchdog_s"][hold] == 1) and np.all(tr["gain_s"][hold] == 0.0)
    assert np.all(tr["watchdog_m"][hold] == 1) and np.all(tr["gain_m"][hold] == 0.0)
    # Safe force: the operator feels nothing (no local loop in this scenario) ...
    assert np.max(np.abs(tr["f_fb"][hold])) < 1e-9
    # ... and the slave holds its position with damping while the master keeps moving.
    assert np.ptp(tr["x_s"][hold]) < 0.2e-3 and np.ptp(tr["x_m"][hold]) > 2e-3
    # Recovery: packets are back from ~2.05 s; by 2.6 s both are back to normal, synchronised again.
    after = t >= 2.6
    assert np.all(tr["watchdog_s"][after] == 0) and np.all(tr["gain_s"][after] == 1.0)
    assert np.all(tr["watchdog_m"][after] == 0) and np.all(tr["gain_m"][after] == 1.0)
    assert_bounded_and_passive(tr)
    assert abs(tr["x_m"][-1] - tr["x_s"][-1]) < 0.006


def test_a_50ms_stall_is_survived_without_instability(tmp_path):
    sc = live_scenario(duration_s=3.0)
    res = run_live(sc, "proposed", tmp_path / "out",
                   LiveOptions(stalls={"slave": ["1.0:0.05"], "master": ["1.8:0.05"]}))
    tr, timing = res.trace, res.timing
    for side, at in (("slave", 1.0), ("master", 1.8)):
        tm = timing[side]["timing"]
        assert tm["overruns"] >= 1 and tm["longest_stall_s"] >= 0.045 and tm["steps_skipped"] >= 40
        ran = tr[f"ran_{side[0]}"]
        window = (tr.t > at) & (tr.t < at + 0.06)
        assert np.sum(ran[window] == 0) >= 40  # skipped steps are logged (device coasting), not lost
    assert_bounded_and_passive(tr)
    assert np.max(np.abs(tr["x_m"] - tr["x_s"])) < 0.008
    assert timing["slave"]["watchdog"]["trips"] == 0  # 50 ms < the 0.25 s watchdog


def _ready(proc):
    line = proc.stdout.readline()
    assert line.startswith("ready"), line + proc.stderr.read()
    return json.loads(line[len("ready"):])


def test_forged_replayed_truncated_and_random_packets_are_rejected_and_counted(tmp_path):
    """The test plays the master against a real slave node process and attacks its socket."""
    key_file = write_key_file(tmp_path / "key")
    codec = pk.Codec(read_key_file(key_file))
    sc = live_scenario(duration_s=2.0)
    (tmp_path / "sc.toml").write_text(to_toml(sc))
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    proc = subprocess.Popen([str(BIN / "passivelink"), "node", "slave", str(tmp_path / "sc.toml"), "--listen", "127.0.0.1:0",
                             "--peer", f"127.0.0.1:{sink.getsockname()[1]}", "--key-file", str(key_file),
                             "--out", str(tmp_path), "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        host, port = _ready(proc)["listen"].rsplit(":", 1)
        dest = (host, int(port))
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rng = np.random.default_rng(0)
        sent = {"forged": 0, "replayed": 0, "truncated": 0, "random": 0, "version": 0, "oversized": 0}
        captured = []
        payload = (0.0,) * get_controller(sc.controller).forward.width  # what the slave's controller expects
        t_end = time.monotonic() + 1.5  # the node runs 2 s: it reads everything sent
        k = 0
        while time.monotonic() < t_end and proc.poll() is None:
            good = codec.encode(pk.TYPE_FORWARD, k, time.monotonic(), payload)
            tx.sendto(good, dest)
            captured.append(good)
            if k % 10 == 5 and k > 50:
                bad = bytearray(good)
                bad[20] ^= 0xFF  # tampered send time: tag no longer matches
                tx.sendto(bytes(bad), dest)
                sent["forged"] += 1
                tx.sendto(captured[k - 40], dest)  # an old, genuine packet
                sent["replayed"] += 1
                tx.sendto(good[: len(good) - 5], dest)
                sent["truncated"] += 1
                tx.sendto(b"\x00" + rng.bytes(95), dest)
                sent["random"] += 1
                tx.sendto(good[:2] + b"\x09" + good[3:], dest)
                sent["version"] += 1
                tx.sendto(good + bytes(2000), dest)
                sent["oversized"] += 1
            k += 1
            time.sleep(0.001)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    rep = json.loads(out[out.index("{"):out.rindex("}") + 1])
    pkts = rep["packets"]
    assert rep["stopped_by"] == "duration" and rep["timing"]["steps"] == sc.n_steps  # kept running
    # Direct loopback keeps the order, so every count is exact.
    assert sent["forged"] > 50
    assert (pkts["auth"], pkts["stale"], pkts["truncated"], pkts["malformed"], pkts["version"], pkts["oversized"]) == (
        sent["forged"], sent["replayed"], sent["truncated"], sent["random"], sent["version"], sent["oversized"])
    assert pkts["accepted"] > 100
    saved = json.loads((tmp_path / "slave-timing.json").read_text())
    assert saved["packets"] == pkts
    tr = read_trace(tmp_path / "slave.parquet")
    assert tr.array.shape[0] == sc.n_steps and np.all(np.isfinite(tr["x_s"]))


def test_sigterm_stops_a_node_cleanly_with_its_trace(tmp_path):
    key_file = write_key_file(tmp_path / "key")
    proc = subprocess.Popen([str(BIN / "passivelink"), "node", "master", "free-motion", "--listen", "127.0.0.1:0",
                             "--peer", "127.0.0.1:9", "--key-file", str(key_file), "--out", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _ready(proc)
    time.sleep(1.0)
    proc.terminate()
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    rep = json.loads((tmp_path / "master-timing.json").read_text())
    assert rep["stopped_by"] == "SIGTERM"
    tr = read_trace(tmp_path / "master.parquet")
    assert 0 < tr.array.shape[0] == rep["timing"]["steps"] < 10000
    if tr.array.shape[0] >= 400:  # ran past the 0.25 s timeout + 0.1 s ramp (not guaranteed under load)
        assert rep["watchdog"]["trips"] == 1  # nobody answers: the master's felt force went to zero
        assert tr["gain"][-1] == 0.0 and tr["watchdog"][-1] == 1


PLUGIN = '''
from passivelink.live.device import ForceDevice


class PointMass(ForceDevice):
    """A driver as a user would write one: force in, position/velocity out (here a 10 g mass)."""

    log_columns = ("x", "v", "f_cmd")

    def __init__(self, mass_kg, dt, force_limit_N):
        super().__init__(force_limit_N)
        self.m, self.dt, self.x, self.v, self.f = mass_kg, dt, 0.0, 0.0, 0.0

    def read_raw(self):
        return self.x, self.v

    def write_force(self, force_N):
        self.f = force_N
        self.v += self.dt * force_N / self.m
        self.x += self.dt * self.v

    def log_values(self):
        return (*self._last_read, self.f)


def make(side, scenario, params, force_limit_N, mass_kg=0.01):
    return PointMass(mass_kg, scenario.simulation.dt_s, force_limit_N)
'''


def test_a_plugin_device_driver_runs_in_a_node(tmp_path):
    (tmp_path / "mydriver.py").write_text(PLUGIN)
    key_file = write_key_file(tmp_path / "key")
    # the driver's folder in front of the inherited path (replacing it would run another passivelink)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, (str(tmp_path), os.environ.get("PYTHONPATH")))))
    r = subprocess.run([str(BIN / "passivelink"), "node", "slave", "free-motion", "--duration", "0.5",
                        "--listen", "127.0.0.1:0", "--peer", "127.0.0.1:9", "--key-file", str(key_file),
                        "--device", "mydriver:make", "--device-arg", "mass_kg=0.02", "--out", str(tmp_path)],
                       capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 0, r.stderr
    tr = read_trace(tmp_path / "slave.parquet")
    # the device's x, v are the trace's x_s, v_s; its own column f_cmd is kept under its name
    assert "f_cmd" in tr.columns and tr.array.shape[0] == 500
    np.testing.assert_array_equal(tr["f_cmd"], tr["f_act"])
    # No master: the watchdog holds the slave where it is, so it stays at rest.
    assert np.all(np.abs(tr["x_s"]) < 1e-9) and tr["watchdog"][-1] == 1


def test_compare_accepts_a_live_trace(loopback_run, tmp_path, capsys):
    from passivelink.cli.main import main as cli_main

    out, rows, sc = loopback_run
    (tmp_path / "sc.toml").write_text(to_toml(sc))
    with pytest.raises(SystemExit) as exc:
        cli_main(["compare", str(tmp_path / "sc.toml"), "--controllers", "proposed", "--trace", str(out / "trace.parquet"),
                  "--out", str(tmp_path / "cmp"), "--json"])
    assert exc.value.code == 0
    got = json.loads(capsys.readouterr().out)
    live_key = next(k for k in got if "live" in k)
    assert got[live_key]["rms_position_error_m"] == pytest.approx(rows["proposed (live)"]["rms_position_error_m"])


def test_live_merge_rebuilds_the_trace_from_node_files_without_a_shared_clock(loopback_run, tmp_path, capsys):
    """Two machines have unrelated monotonic clocks: packet ages then come from sequence numbers."""
    from passivelink.cli.main import main as cli_main

    out, rows, sc = loopback_run
    nodes = out / "nodes"
    with pytest.raises(SystemExit) as exc:
        cli_main(["live-merge", "--master", str(nodes / "master.parquet"), "--slave", str(nodes / "slave.parquet"),
                  "--proxy-log", str(nodes / "proxy.parquet"), "--out", str(tmp_path), "--json"])
    assert exc.value.code == 0
    merged, ref = read_trace(tmp_path / "trace.parquet"), read_trace(out / "trace.parquet")
    for c in ("x_m", "x_s", "f_fb", "f_s", "delay_fwd"):
        assert np.array_equal(merged[c], ref[c], equal_nan=True)
    ok = np.isfinite(ref["T1"]) & (ref["ran_s"] == 1)
    # Step ages and clock ages differ by the nodes' scheduling jitter: at most about a period.
    assert np.median(np.abs(merged["T1"][ok] - ref["T1"][ok])) < 1.5e-3
