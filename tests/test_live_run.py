"""Live runs: real processes, real UDP, real time (short runs; no wall-clock latency assertions).

What a live run is compared against: the simulation of the same scenario. The proxy gives packet k
the simulator's delay and loss for packet k, so the channel is the same packet for packet; what
differs is timing -- a packet whose delay ends close to a period boundary is picked up one period
later (or earlier) than in the simulation because of proxy and scheduler latency, the delay-rate
estimate sees real timestamps, and a stall skips control steps. Those shift the tracking metrics
by a few per cent on a quiet machine, and by no more than 5 % (positions) / 15 % (forces) with two
CPU burners running, when 40-50 % of the steps were skipped in stalls of up to 35 ms.

The tests share the machine with other work, so they judge each run by what it recorded, not by
a plan that presumes a quiet CPU: which steps each node ran (ran_m/ran_s) and at what time of its
own clock (t + late), which packets it accepted (rx_seq), what the proxy did with every datagram
(nodes/proxy.parquet) and the longest stalls (timing.json). A bound that a stall can legitimately
move is widened only by what the stall the run recorded explains.
"""

import json
import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path
from signal import SIGINT

import numpy as np
import pytest

from conftest import sigint_as_a_terminal_gives_it
from passivelink.controllers import get_controller
from passivelink.engine.simulate import simulate
from passivelink.live import packets as pk
from passivelink.live.keys import read_key_file, write_key_file
from passivelink.live.orchestrate import LiveOptions, netns_unavailable, run_live
from passivelink.live.proxy import FATE_LOST, FATE_OUTAGE, FATE_PENDING, FATE_RELAYED, read_proxy_log
from passivelink.scenario import config as cfg
from passivelink.scenario.loader import to_toml
from passivelink.trace.trace import read_trace

pytestmark = pytest.mark.live  # every test here runs processes in real time (make test-fast skips them)

BIN = Path(sys.executable).parent
EPS_W = 1e-9
SYNC_TOL_M = 0.008  # |x_m - x_s| on a run without long stalls (the simulation reaches 4.4 mm)
V_REF_MAX = 2 * np.pi * 0.5 * 0.012  # peak speed of the operator reference of live_scenario [m/s]
WATCHDOG_S, RAMP_S = 0.25, 0.1  # the nodes' defaults


def live_scenario(duration_s=3.0, loss=0.05, seed=4):
    link = cfg.Link(delay=cfg.UniformDelay(low_s=0.05, high_s=0.15), loss=cfg.BernoulliLoss(probability=loss))
    # A 1 kHz rig (the live loop's period is 1 ms): sampled control then needs K_pr below the
    # devices' 21.6 N s/m ZOH limit, so the 1 kHz point of docs/results.md ("Choosing zeta and
    # K_pr"): K_pr = 16 N s/m, zeta = 0.03 m^2/s^2; physics at 10 kHz.
    return cfg.Scenario(
        name="live-test", controller="proposed",
        simulation=cfg.Simulation(dt_s=1e-3, physics_substeps=10, duration_s=duration_s, seed=seed),
        operator=cfg.Operator(reference=cfg.Sinusoid(amplitude_m=0.012, frequency_hz=0.5)),
        environment=cfg.Environment(walls=[cfg.Wall(position_m=0.006)]),  # in contact 20 % of the time
        channel=cfg.Channel(forward=link, backward=link),
        gains=cfg.Gains(k_pr_Ns_per_m=16.0, zeta_m2_per_s2=0.03),
    )


def assert_bounded_and_passive(tr, x_max_m=0.03):
    assert not tr.diverged
    assert np.all(np.isfinite(tr["x_m"])) and np.all(np.isfinite(tr["x_s"]))
    assert np.max(np.abs(tr["x_s"])) < x_max_m  # the reference stays within 12 mm; the wall is at 6 mm
    # Observed slave power after the PC is never negative (where the controller, not the watchdog,
    # commands the slave). Tolerance EPS_W: the PC makes P_s exactly 0 when it acts.
    normal = (tr["watchdog_s"] == 0) & (tr["gain_s"] == 1.0)
    assert np.nanmin(tr["P_s"][normal]) >= -EPS_W


def assert_took_packets(node_timing):
    """The node took packets as a run of its length does: with 50-150 ms uniform delay ~85 % of the
    packets are overtaken in flight, so about 15 % of the steps that ran take a newer one (~300 of
    2000 when all run); a node that takes almost none fails. Judged on the steps it ran (a loaded
    machine skips many: 1331 of 2000 seen), not on the plan."""
    ran = node_timing["timing"]["steps_run"]
    assert node_timing["packets"]["accepted"] >= max(10, 0.05 * ran), (node_timing["packets"], ran)
    return True


def longest_stall_s(timing):
    """The longest time the run recorded one side not acting on time: a node's longest stall, or
    the proxy releasing a packet late."""
    worst = [timing[side]["timing"]["longest_stall_s"] for side in ("master", "slave")]
    for leg in (timing.get("proxy") or {}).get("legs", {}).values():
        worst.append(leg["release_late_s"]["max"] or 0.0)
    return max(worst)


def settled_hold(tr, start, stop, dt, timing):
    """The rows of a hold (rows start:stop) after the slave's hold PD has had 0.1 s to settle,
    counted in periods the slave node ran: a period it did not run (its process stalled) did not
    step its plant either. None if the slave ran less than 0.15 s of the hold, which only a
    recorded stall may explain."""
    ran = np.flatnonzero(tr["ran_s"][start:stop] == 1) + start
    settle = int(round(0.1 / dt))
    if ran.size <= settle + int(round(0.05 / dt)):
        assert longest_stall_s(timing) >= 0.05, (ran.size, start, stop)
        return None
    return slice(int(ran[settle]), stop)


def stall_slack_m(timing):
    """How much further apart a recorded stall can put master and slave: while one side is stalled
    (or its packets are held), the other moves on, at most at the reference's peak speed."""
    return V_REF_MAX * longest_stall_s(timing)


# Periods skipped in a row of short stalls add up: a node that skips most periods of a stretch
# renders its held command for all of them (its plant coasts) and so controls less often than
# every period. The time either side did not run within this window before a row counts as one
# stall there (about three round trips of the 150 ms delay: what the controller takes to pull the
# two back together; seen on a loaded host: 226 and 265 of 400 periods skipped by the two nodes
# before a 9.6 mm error, whose longest single stall was 41 ms; with a 0.4 s window a run on a
# slower host failed by 0.1 mm at 16.0 mm, 0.15 s before its nodes were starved, below).
SKIP_WINDOW_S = 1.0


def trailing_count(flags, w):
    """Per row i: how many of flags[i - w + 1 .. i] are true (fewer rows at the start)."""
    c = np.concatenate([[0], np.cumsum(flags)])
    n = np.arange(1, c.size)
    return c[n] - c[np.maximum(n - w, 0)]


def not_run_in_window(tr, w):
    """Per row: the most periods either node did not run (ran_m/ran_s == 0) in the w rows to it."""
    return np.maximum(*(trailing_count(tr[f"ran_{side}"] == 0, w) for side in ("m", "s")))


def skipped_slack_m(tr, dt=1e-3):
    """Per row, the slack of stall_slack_m for the periods either node did not run (ran_m/ran_s
    == 0) in the SKIP_WINDOW_S before it, as if they were one stall."""
    return V_REF_MAX * dt * not_run_in_window(tr, int(round(SKIP_WINDOW_S / dt)))


# A node that did not run more than STARVED_FRACTION of its periods within STARVED_WINDOW_S was starved
# by the host, not merely delayed: its 1 kHz controller then acts every few milliseconds,
# irregularly, with its plant coasting on held commands in between -- another sampled-data system,
# which can oscillate (seen on a host running Python 3x slower than usual: from 1.4 s of a 2 s netns
# run the slave did not run 62-82 % of its periods in each 0.4 s, and |x_m - x_s| swung between 4 and
# 54 mm where the simulation stays within 4.7 mm; runs on the same host that skipped up to 59 % in a
# window stayed within the sync bound). What such a stretch shows is the host, so the sync checks
# judge the rows before it and those RECOVERY_S after it (the controller pulls the devices back
# together within about three round trips of the 50-150 ms delay, ~1 s).
STARVED_WINDOW_S = 0.4
STARVED_FRACTION = 0.6
RECOVERY_S = 1.0


def starved_rows(tr, dt=1e-3):
    """Per row: True if, at it or in the RECOVERY_S before it, either node had not run more than
    STARVED_FRACTION of its periods in the STARVED_WINDOW_S before (ran_m/ran_s == 0)."""
    w = int(round(STARVED_WINDOW_S / dt))
    starved = not_run_in_window(tr, w) / w > STARVED_FRACTION
    return trailing_count(starved, int(round(RECOVERY_S / dt))) > 0


def assert_synchronised(tr, timing):
    # Catches a live loop that loses synchronisation or becomes unstable; a stall the run recorded
    # can add its own slack (see stall_slack_m and skipped_slack_m), nothing else can. Rows where
    # the host starved a node (starved_rows) are not judged.
    err = np.abs(tr["x_m"] - tr["x_s"])
    allowed = SYNC_TOL_M + np.maximum(stall_slack_m(timing), skipped_slack_m(tr))
    judged = ~starved_rows(tr)
    if not judged.any():
        return
    worst = int(np.argmax(np.where(judged, err - allowed, -np.inf)))
    assert err[worst] < allowed[worst], (worst, err[worst], allowed[worst])


def node_clock(t, ran, late):
    """Time of each step on the node's own clock since its step 0 (when it woke); NaN if skipped."""
    return np.where(ran == 1, t + late, np.nan)


def accepted_rows(rx_seq):
    """Rows in which the node accepted a packet (its newest accepted sequence number went up)."""
    seq = np.where(np.isfinite(rx_seq), rx_seq, -1.0)
    return np.flatnonzero(np.diff(np.concatenate(([-1.0], seq))) > 0)


def assert_watchdog_follows_the_node_clock(t, ran, late, rx_seq, watchdog, gain):
    """The watchdog as the node's own record shows it, on every step the node ran: tripped exactly
    when no packet was accepted for more than WATCHDOG_S of its clock (since step 0 before the
    first packet) or its own loop had not run for more than WATCHDOG_S (a stall), and the gain moved towards 0 (tripped) or 1 by the elapsed time / RAMP_S, so a
    stall counts as time. Returns the number of trips (rising edges)."""
    clk = node_clock(t, ran, late)
    got = np.zeros(len(t), dtype=bool)
    got[accepted_rows(rx_seq)] = True
    last_valid, prev, trips, was = 0.0, None, 0, False
    for k in np.flatnonzero(ran == 1):
        if got[k]:
            last_valid = clk[k]
        age = clk[k] - last_valid
        gap = clk[k] - clk[prev] if prev is not None else 0.0
        if abs(age - WATCHDOG_S) > 1e-9 and abs(gap - WATCHDOG_S) > 1e-9:  # exactly at the timeout rounding decides
            assert bool(watchdog[k]) == (age > WATCHDOG_S or gap > WATCHDOG_S), (t[k], age, gap)
        tripped = bool(watchdog[k])
        if prev is not None:
            step = (clk[k] - clk[prev]) / RAMP_S
            expected = max(0.0, gain[prev] - step) if tripped else min(1.0, gain[prev] + step)
            assert gain[k] == pytest.approx(expected, abs=1e-9), t[k]
        trips += tripped and not was
        was, prev = tripped, k
    return trips


@pytest.fixture(scope="module")
def loopback_run(tmp_path_factory):
    """`passivelink live` through the proxy: proposed, 50-150 ms uniform delay, 5 % loss, 3 s."""
    d = tmp_path_factory.mktemp("live")
    sc = live_scenario()
    (d / "sc.toml").write_text(to_toml(sc))
    r = subprocess.run([str(BIN / "passivelink"), "live", str(d / "sc.toml"), "--duration", "3", "--out", str(d / "out"),
                        "--json", "--compare-sim"], capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr
    # a status line about every second (live_cmd.progress_interval(3) = 1 s): the run cannot end
    # before its 3 s of real time, so the first one (due at 1 s) is there whatever the load
    status = [x for x in r.stderr.splitlines() if x.startswith("live: ")]
    assert status and all(re.fullmatch(r"live: \d+ s of 3 s", x) for x in status), r.stderr
    return d / "out", json.loads(r.stdout), sc


def test_live_run_through_the_proxy_stays_bounded_and_passive(loopback_run):
    out, rows, sc = loopback_run
    tr = read_trace(out / "trace.parquet")
    assert tr.source == "live" and tr.array.shape[0] == sc.n_steps
    assert_bounded_and_passive(tr)
    for name in ("metrics.json", "timing.json", "figure.png"):
        assert (out / name).exists()
    timing = json.loads((out / "timing.json").read_text())
    assert_synchronised(tr, timing)
    for side in ("master", "slave"):
        t = timing[side]
        assert t["stopped_by"] == "duration" and t["timing"]["steps"] == sc.n_steps
        assert set(t["timing"]["wake_late_s"]) == {"p50", "p99", "max"}
        assert_took_packets(t) and t["packets"]["auth"] == 0
        # Skipped steps are what the trace logs with ran = 0, counted the same in the report.
        s = side[0]
        assert t["timing"]["steps_run"] == int(np.sum(tr[f"ran_{s}"] == 1))
        assert t["timing"]["steps_skipped"] == int(np.sum(tr[f"ran_{s}"] == 0))
        trips = assert_watchdog_follows_the_node_clock(tr.t, tr[f"ran_{s}"], tr[f"late_{s}"], tr[f"rx_seq_{s}"],
                                                       tr[f"watchdog_{s}"], tr[f"gain_{s}"])
        assert trips == t["watchdog"]["trips"]


def assert_metrics_close_to_the_simulation(live, sim, timing, tr):
    """Live metrics against the simulation's, relative tolerances (module docstring: why not zero).
    The position errors are compared unless the host starved a node at some point of trace `tr`
    (starved_rows; seen on a slow host: 505 and 744 of 3,000 periods skipped, 25 % in a row of short
    stalls, the longest 64 ms, and a 14.3 mm maximum error against the simulation's 5.3 mm), and may
    in addition grow by what the longest recorded stall explains (stall_slack_m). The force metrics
    are compared when no stall reached 0.1 s and each node ran at least 90 % of its steps, the force
    tracking error's tolerance widening with the skipped steps:
    measured on the netns scenario (2 s, proposed; 10 runs on two trees at load 1-2), 4-9 % of
    steps skipped gave a force tracking error 0.74-1.55 x the simulation's (and a CI run under 5 %
    skipped 1.32 x, which failed the 30 % this used to allow up to 5 %), so 30 % below 2 % skipped
    and 75 % up to 10 %. Longer stalls or more skipped periods (18-24 % under two CPU burners)
    change the contact forces in ways no simple bound captures, and such a run is then judged by
    positions, passivity and packets."""
    slack = stall_slack_m(timing)
    if not starved_rows(tr).any():  # a stretch the host starved (starved_rows) moves them without bound
        for key in ("rms_position_error_m", "max_position_error_m"):
            assert abs(live[key] - sim[key]) <= 0.15 * sim[key] + slack, key
    skipped = max(timing[s]["timing"]["steps_skipped"] / max(1, timing[s]["timing"]["steps"]) for s in ("master", "slave"))
    if longest_stall_s(timing) < 0.1 and skipped < 0.10:
        # (a peak is one instant: 29 % off once with two CPU burners on the 1 kHz sampled scenario;
        # measured 1.00-1.13 x with 4-24 % skipped)
        for key, rel in (("peak_free_motion_feedback_N", 0.4), ("force_tracking_rmse_N", 0.3 if skipped < 0.02 else 0.75)):
            assert live[key] == pytest.approx(sim[key], rel=rel), key
    assert not live["diverged"]


def test_live_metrics_land_close_to_the_simulation(loopback_run):
    out, rows, sc = loopback_run
    live, sim = rows["proposed (live)"], rows["proposed (simulation)"]
    assert sim == json.loads((out / "metrics-sim.json").read_text())
    assert_metrics_close_to_the_simulation(live, sim, json.loads((out / "timing.json").read_text()),
                                           read_trace(out / "trace.parquet"))


def test_live_channel_is_the_simulators_packet_for_packet(loopback_run):
    """Judged on the packets the nodes actually sent (a skipped step sends none), not on the plan."""
    out, rows, sc = loopback_run
    tr = read_trace(out / "trace.parquet")
    ref = simulate(sc, "proposed", engine="reference")
    log, _ = read_proxy_log(out / "nodes" / "proxy.parquet")
    timing = json.loads((out / "timing.json").read_text())
    n = sc.n_steps
    for leg, (name, col, ran) in enumerate((("forward", "delay_fwd", "ran_m"), ("backward", "delay_bwd", "ran_s"))):
        sent = np.flatnonzero(tr[ran] == 1)
        rows_ = log[log[:, 0] == leg]
        seq, fate = rows_[:, 2].astype(np.int64), rows_[:, 6]
        # Catches a skipped step that sends, a packet sent twice or lost on loopback: the proxy
        # read, in order, exactly the packets the node sent -- all of them up to the last one it
        # read (the last few may still sit in its socket when it is stopped). A proxy that stops
        # reading early leaves the nodes without packets: the metrics test catches that.
        assert np.array_equal(seq, sent[:len(seq)]), name
        assert np.sum(fate == FATE_RELAYED) > 100, name
        # Catches a mis-seeded or mis-indexed channel: the proxy loses packet k exactly when the
        # simulation does, and no packet for any other reason (no outage, none beyond max delay).
        lost_sim = np.isnan(ref[col][seq])
        assert np.array_equal(fate == FATE_LOST, lost_sim), name
        assert np.all((fate[~lost_sim] == FATE_RELAYED) | (fate[~lost_sim] == FATE_PENDING)), name
        assert timing["proxy"]["legs"][name]["lost"] == int(lost_sim.sum()) > 0
        # Catches a merge that puts delays on the wrong rows: the trace has a delay exactly for the
        # packets the proxy relayed ...
        relayed = np.zeros(n, dtype=bool)
        relayed[seq[fate == FATE_RELAYED]] = True
        assert np.array_equal(np.isfinite(tr[col]), relayed), name
        # ... and never shorter than the simulator's (late is the proxy's latency; early is a bug).
        assert np.all(tr[col][relayed] >= ref[col][relayed] - 1e-9), name


def test_live_run_across_two_network_namespaces(tmp_path):
    reason = netns_unavailable()
    if reason:
        pytest.skip(f"network-namespace test skipped: {reason}")
    sc = live_scenario(duration_s=2.0)
    res = run_live(sc, "proposed", tmp_path / "out", LiveOptions(netns=True))
    assert res.timing["mode"] == "netns+proxy"
    assert_bounded_and_passive(res.trace)
    assert_synchronised(res.trace, res.timing)
    for side in ("master", "slave"):
        assert_took_packets(res.timing[side])
    sim = simulate(sc, "proposed", engine="reference")
    from passivelink.analysis.metrics import metrics

    assert_metrics_close_to_the_simulation(res.metrics, metrics(sim), res.timing, res.trace)


def test_watchdog_holds_on_a_cut_link_and_the_run_recovers(tmp_path):
    """A 1 s outage from 1.0 s on the proxy's clock. On a quiet machine the last packets before the
    cut arrive by 1.15 s (150 ms delay), both watchdogs trip 0.25 s later, the gains reach 0 by
    ~1.5 s and packets are back from ~2.05 s. A stall moves those instants, so the test takes them
    from what the run recorded."""
    sc = live_scenario(duration_s=3.5, loss=0.0)
    res = run_live(sc, "proposed", tmp_path / "out", LiveOptions(outage="1.0:1.0"))
    tr, timing = res.trace, res.timing
    log, _ = read_proxy_log(res.out / "nodes" / "proxy.parquet")
    # The outage as the proxy logged it: every datagram it received in [1.0, 2.0) of its clock was
    # dropped for the outage, no other (catches an outage window applied at the wrong times).
    assert np.array_equal(log[:, 6] == FATE_OUTAGE, (log[:, 3] >= 1.0) & (log[:, 3] < 2.0))
    dropped = {leg: set(log[(log[:, 0] == leg) & (log[:, 6] == FATE_OUTAGE), 2].astype(int)) for leg in (0, 1)}
    assert min(len(d) for d in dropped.values()) > 100  # the cut happened, each way (~1000 packets quiet)
    for side, leg in (("master", 1), ("slave", 0)):  # the master receives the backward leg
        s = side[0]
        rx = tr[f"rx_seq_{s}"]
        # None of them reached the node ...
        assert not dropped[leg] & set(rx[accepted_rows(rx)].astype(int)), side
        # ... and its watchdog did what its own clock and packets say (timeout, ramp), on every step.
        trips = assert_watchdog_follows_the_node_clock(tr.t, tr[f"ran_{s}"], tr[f"late_{s}"], rx,
                                                       tr[f"watchdog_{s}"], tr[f"gain_{s}"])
        # A 1 s cut is longer than the timeout whatever the load: at least one trip, as reported.
        assert trips == timing[side]["watchdog"]["trips"] >= 1, side
    # The hold: the rows where both sides command the safe state (gain 0), the longest stretch.
    both = np.concatenate(([0], ((tr["gain_m"] == 0.0) & (tr["gain_s"] == 0.0)).astype(int), [0]))
    edges = np.flatnonzero(np.diff(both))
    start, stop = max(zip(edges[::2], edges[1::2]), key=lambda ab: ab[1] - ab[0])
    hold = slice(start, stop)
    # Quiet machine: ~0.58 s. Shorter only if a stall delayed the trip or ate into the hold.
    long_hold = (stop - start) * sc.simulation.dt_s >= 0.2
    assert long_hold or longest_stall_s(timing) >= 0.2
    # Safe force: the operator feels nothing (no local loop in this scenario) ...
    assert np.max(np.abs(tr["f_fb"][hold])) < 1e-9
    # ... and the slave holds, with damping, the position it had when its watchdog tripped (the
    # ramp's blended command moves it by up to ~0.7 mm, the hold PD brings it back within ~0.1 s:
    # measured 1e-8 m off at the end of a quiet hold), while the master keeps moving with the hand
    # (the reference moves > 5 mm in any 0.2 s of 1.4-2.1 s).
    trip_s = max(k for k in range(1, start + 1) if tr["watchdog_s"][k] == 1 and tr["watchdog_s"][k - 1] == 0)
    settled = settled_hold(tr, start, stop, sc.simulation.dt_s, timing) if long_hold else None
    if settled is not None:
        assert np.ptp(tr["x_s"][settled]) < 0.2e-3, (longest_stall_s(timing), start, stop)
        assert abs(tr["x_s"][stop - 1] - tr["x_s"][trip_s]) < 0.05e-3
        assert np.ptp(tr["x_m"][hold]) > 2e-3
    # Recovery: after the hold both sides are back to normal and the run ends synchronised (the
    # watchdog check above holds the exact instants; loss = 0, so only a stall can trip it again).
    after = np.arange(len(tr.t)) >= stop
    normal = (tr["watchdog_m"] == 0) & (tr["gain_m"] == 1.0) & (tr["watchdog_s"] == 0) & (tr["gain_s"] == 1.0)
    assert np.any(normal & after)
    assert_bounded_and_passive(tr)
    if not starved_rows(tr)[-1]:
        assert abs(tr["x_m"][-1] - tr["x_s"][-1]) < 0.006 + max(stall_slack_m(timing), skipped_slack_m(tr)[-1])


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
    assert_synchronised(tr, timing)  # the injected 50 ms count among the recorded stalls
    # 50 ms < the 0.25 s timeout: neither watchdog trips for the stalls (it trips only when the
    # node's own clock and packets say so; a longer stall from the load could trip it legitimately).
    for side in ("master", "slave"):
        s = side[0]
        trips = assert_watchdog_follows_the_node_clock(tr.t, tr[f"ran_{s}"], tr[f"late_{s}"], tr[f"rx_seq_{s}"],
                                                       tr[f"watchdog_{s}"], tr[f"gain_{s}"])
        assert trips == timing[side]["watchdog"]["trips"]
        if longest_stall_s(timing) < 0.1:  # the 50 ms stalls alone never starve a side for 0.25 s
            assert trips == 0, side


def _ready(proc):
    line = proc.stdout.readline()
    assert line.startswith("ready"), line + proc.stderr.read()
    return json.loads(line[len("ready"):])


def test_forged_replayed_truncated_and_random_packets_are_rejected_and_counted(tmp_path):
    """The test plays the master against a real slave node process and attacks its socket."""
    key_file = write_key_file(tmp_path / "key")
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
        sess = handshake_as_master(tx, sink, dest, read_key_file(key_file), sc.simulation.dt_s)
        codec = sess.tx  # the session's forward key
        rng = np.random.default_rng(0)
        sent = {"forged": 0, "replayed": 0, "truncated": 0, "random": 0, "version": 0, "oversized": 0}
        captured = []
        payload = (0.0,) * get_controller(sc.controller).forward.width  # what the slave's controller expects
        # 600 packets at ~1 ms (a loaded machine sends fewer in the 1.5 s); the node runs 2 s.
        t_end = time.monotonic() + 1.5
        k = 0
        while k < 600 and time.monotonic() < t_end and proc.poll() is None:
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
        t_last_sent = time.monotonic()
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    rep = json.loads(out[out.index("{"):out.rindex("}") + 1])
    pkts = rep["packets"]
    assert rep["stopped_by"] == "duration" and rep["timing"]["steps"] == sc.n_steps  # kept running
    saved = json.loads((tmp_path / "slave-timing.json").read_text())
    assert saved["packets"] == pkts
    tr = read_trace(tmp_path / "slave.parquet")
    assert tr.array.shape[0] == sc.n_steps and np.all(np.isfinite(tr["x_s"]))
    assert sent["forged"] >= 10  # each kind of attack sent at least 10 times (55 on a quiet machine)
    got = (pkts["auth"], pkts["stale"], pkts["truncated"], pkts["malformed"], pkts["version"], pkts["oversized"],
           pkts["accepted"] + pkts["superseded"])
    want = (sent["forged"], sent["replayed"], sent["truncated"], sent["random"], sent["version"], sent["oversized"], k)
    # Did the node read its socket after our last datagram? Its last step that ran, on the shared
    # monotonic clock, says so (a node stalled through its end leaves the tail unread).
    clk = node_clock(tr.t, tr["ran"], tr["late"])
    if rep["t0_monotonic"] + np.nanmax(clk) > t_last_sent:
        # Direct loopback keeps the order, so every count is exact; every genuine packet is
        # accepted or superseded by a newer one within a drain (the replays are the stale ones).
        assert got == want
    else:
        assert all(g <= w for g, w in zip(got, want))  # nothing counted that was not sent


def handshake_as_master(tx, sink, dest, key, dt, timeout_s=30.0):
    """Play the master's side of the session handshake (live/session.py) against a node at `dest`
    whose packets come to `sink`, until the node's first data packet shows it took the session;
    returns the established Session (its t0: now, step 0)."""
    from passivelink.live.session import HS_SIZE, Session

    sess = Session("master", key, t0=time.monotonic(), dt=dt)
    sink.settimeout(0.05)
    end = time.monotonic() + timeout_s
    while True:
        assert time.monotonic() < end, "the node took no session"
        tx.sendto(sess.hello(time.monotonic()), dest)
        try:
            while True:
                data = sink.recv(65536)
                if len(data) == HS_SIZE:
                    sess.new_period()
                    outcome, reply = sess.on_handshake(data, time.monotonic(), time.monotonic)
                    if reply is not None:
                        tx.sendto(reply, dest)
                elif sess.keys is not None and sess.rx.decode(data).__class__ is not str:
                    sess.t0 = time.monotonic()  # the sequence numbers count from here
                    return sess
        except (socket.timeout, BlockingIOError):
            pass


def test_sigterm_stops_a_node_cleanly_with_its_trace(tmp_path):
    key_file = write_key_file(tmp_path / "key")
    proc = subprocess.Popen([str(BIN / "passivelink"), "node", "master", "free-motion", "--listen", "127.0.0.1:0",
                             "--peer", "127.0.0.1:9", "--key-file", str(key_file), "--out", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _ready(proc)
    time.sleep(1.0)
    proc.terminate()
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 143, err  # 128 + SIGTERM, after writing what it recorded
    rep = json.loads((tmp_path / "master-timing.json").read_text())
    assert rep["stopped_by"] == "SIGTERM"
    tr = read_trace(tmp_path / "master.parquet")
    assert 0 < tr.array.shape[0] == rep["timing"]["steps"] < 10000
    # Nobody answers: the watchdog trips 0.25 s into the run on the node's clock, once, and the
    # felt force ramps to zero over 0.1 s (checked on every step the node ran).
    trips = assert_watchdog_follows_the_node_clock(tr.t, tr["ran"], tr["late"], tr["rx_seq"], tr["watchdog"], tr["gain"])
    assert trips == rep["watchdog"]["trips"]
    last = np.nanmax(node_clock(tr.t, tr["ran"], tr["late"]))  # the last step ran (SIGTERM is seen there)
    if last > WATCHDOG_S + RAMP_S:  # ran past the timeout and the ramp (quiet: ~1 s in 1 s)
        assert trips == 1 and tr["gain"][-1] == 0.0 and tr["watchdog"][-1] == 1


def _in_the_run_loop(pid: int) -> bool:
    """The orchestrator's main thread sleeps in its wait-for-the-nodes loop: the one sleep of
    live/orchestrate.py, entered after every process reported ready and was started."""
    try:
        return "nanosleep" in Path(f"/proc/{pid}/wchan").read_text()
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/wchan").exists(), reason="needs Linux /proc/PID/wchan")
def test_ctrl_c_stops_a_live_run_keeps_what_was_recorded_and_exits_130(tmp_path):
    sc = live_scenario(duration_s=9.0)
    (tmp_path / "sc.toml").write_text(to_toml(sc))
    out = tmp_path / "out"
    proc = subprocess.Popen([str(BIN / "passivelink"), "live", str(tmp_path / "sc.toml"), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=sigint_as_a_terminal_gives_it)
    try:
        while proc.poll() is None and not _in_the_run_loop(proc.pid):
            time.sleep(0.02)
        proc.send_signal(SIGINT)  # the nodes run their 9 s in real time: the run is under way
        proc.wait(timeout=120)
        err = proc.stderr.read()
    finally:
        proc.kill()
        proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    assert proc.returncode == 130, err
    assert err.splitlines()[-1].startswith("interrupted: kept what the nodes recorded")
    timing = json.loads((out / "timing.json").read_text())
    assert timing["interrupted"] is True
    # stopped early (possibly before step 0: the nodes start 0.5 s after the loop is entered)
    assert timing["master"]["timing"]["steps"] < sc.n_steps
    assert read_trace(out / "trace.parquet").source == "live"
    assert set(json.loads((out / "metrics.json").read_text())) >= {"rms_position_error_m", "diverged"}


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
    assert "f_cmd" in tr.columns and tr.array.shape[0] == 2500  # 0.5 s at the preset's 5 kHz
    ran = tr["ran"] == 1  # a period the loop skipped (a stall on a loaded machine) is coasted, not commanded
    np.testing.assert_array_equal(tr["f_cmd"][ran], tr["f_act"][ran])
    # No master: the watchdog trips 0.25 s into the run on the node's clock (checked on every step
    # it ran; a stall through the end may leave the last steps coasting) ...
    rep = json.loads((tmp_path / "slave-timing.json").read_text())
    trips = assert_watchdog_follows_the_node_clock(tr.t, tr["ran"], tr["late"], tr["rx_seq"], tr["watchdog"], tr["gain"])
    assert trips == rep["watchdog"]["trips"] == (np.nanmax(node_clock(tr.t, tr["ran"], tr["late"])) > WATCHDOG_S)
    # ... and holds the slave where it is, so it stays at rest (on the periods that read the device:
    # a first period the loop skipped has read nothing, NaN)
    assert np.all(np.abs(tr["x_s"][ran]) < 1e-9)


def test_compare_accepts_a_live_trace(loopback_run, tmp_path, capsys):
    from passivelink.cli.main import main as cli_main

    out, rows, sc = loopback_run
    (tmp_path / "sc.toml").write_text(to_toml(sc))
    with pytest.raises(SystemExit) as exc:
        cli_main(["compare", str(tmp_path / "sc.toml"), "--controllers", "proposed", "--trace", str(out / "trace.parquet"),
                  "--out", str(tmp_path / "cmp"), "--json"])
    assert exc.value.code == 0
    got = json.loads(capsys.readouterr().out)["metrics"]
    live_key = next(k for k in got if "live" in k)
    assert got[live_key]["rms_position_error_m"] == pytest.approx(rows["proposed (live)"]["rms_position_error_m"])


def test_live_merge_rebuilds_the_trace_from_node_files_without_a_shared_clock(loopback_run, tmp_path, capsys):
    """Two machines have unrelated monotonic clocks: packet ages then come from sequence numbers."""
    from passivelink.cli.main import main as cli_main

    out, rows, sc = loopback_run
    nodes = out / "nodes"
    with pytest.raises(SystemExit) as exc:
        cli_main(["live-merge", "--master", str(nodes / "master.parquet"), "--slave", str(nodes / "slave.parquet"),
                  "--proxy-log", str(nodes / "proxy.parquet"), "--ages", "steps", "--out", str(tmp_path), "--json"])
    assert exc.value.code == 0
    merged, ref = read_trace(tmp_path / "trace.parquet"), read_trace(out / "trace.parquet")
    for c in ("x_m", "x_s", "f_fb", "f_s", "delay_fwd"):
        assert np.array_equal(merged[c], ref[c], equal_nan=True)
    # Step ages vs clock ages, row by row, from what the nodes recorded. At a slave step k that
    # holds master packet j: clock age = step age + (wake lateness of slave step k) - (wake
    # lateness of master step j) - (master's time from waking to sending j) + (t0_s - t0_m). The
    # lateness of a step that ran is below a period (a later wake skips steps), so the stalls of a
    # loaded machine do not widen this; a step-age off by one period would break it.
    timing = json.loads((out / "timing.json").read_text())
    ok = np.flatnonzero(np.isfinite(ref["T1"]) & (ref["ran_s"] == 1))
    j = ref["rx_seq_s"][ok].astype(np.int64)
    assert np.array_equal(merged["T1"][ok], (ok - j) * sc.simulation.dt_s)  # the step age itself
    assert np.all(ref["ran_m"][j] == 1)  # a packet comes from a step the master ran
    diff = ref["T1"][ok] - merged["T1"][ok]
    skew, send_max = timing["start_skew_s"], timing["master"]["timing"]["compute_s"]["max"]
    assert np.all(diff <= ref["late_s"][ok] + skew + 1e-9)
    assert np.all(diff >= -ref["late_m"][j] - send_max - skew - 1e-9)


# --- n-DOF: the oblique wall live ---------------------------------------------------------------------
OBLIQUE_1KHZ = [  # oblique-wall-200ms as a 1 kHz rig (the gains of live_scenario), 3 s: reach x into the wall
    "simulation.duration_s=3", "simulation.dt_s=0.001", "simulation.physics_substeps=5",
    "gains.k_pr_Ns_per_m=16.0", "gains.zeta_m2_per_s2=0.03", "passivity.mode=vector",
    'channel.forward.loss={kind="bernoulli", probability=0.05}', 'channel.backward.loss={kind="bernoulli", probability=0.05}',
    'operator.reference={kind="moves", segments=[{duration_s=0.3}, {duration_s=1.2, to_m=0.015}, {duration_s=1.5}]}']


def test_live_oblique_wall_on_three_axes_through_the_proxy_with_loss(tmp_path):
    """`passivelink live oblique-wall-200ms` (3 axes, vector mode, 200 ms each way, 5 % loss): the
    run completes and merges into the simulator's n-D columns, and is judged by what it recorded:
    the proxy lost packets exactly where the simulation does and delayed the others by >= 200 ms;
    the wall force is along the wall's normal on every row (a frictionless wall, whatever the
    timing); bounded and synchronised when the run's own timing record shows no long stall."""
    import passivelink as pl
    from passivelink.live.merge import EXTRA_COLUMNS, run_columns

    sets = [a for s in OBLIQUE_1KHZ for a in ("--set", s)]
    r = subprocess.run([str(BIN / "passivelink"), "live", "oblique-wall-200ms", "-c", "proposed", *sets,
                        "--out", str(tmp_path / "out"), "--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    sc = pl.scenario("oblique-wall-200ms", *OBLIQUE_1KHZ)
    out = tmp_path / "out"
    tr = read_trace(out / "trace.parquet")
    assert tr.columns == run_columns("proposed", sc) + EXTRA_COLUMNS and "x_s.2" in tr.columns
    assert tr.source == "live" and tr.array.shape[0] == sc.n_steps or tr.diverged
    timing = json.loads((out / "timing.json").read_text())
    for side in ("master", "slave"):
        assert timing[side]["axes"] == {"dof": 3, "passivity_mode": "vector"}
        assert timing[side]["packets"]["config"] == 0 and timing[side]["peer_error"] is None
        assert_took_packets(timing[side])
    assert {"f0.0", "f0.2", "f_act.1", "st.f.2", "st.beta"} <= set(read_trace(out / "nodes" / "slave.parquet").columns)
    # the channel: lost where the simulation loses packet k, else delayed by at least its 200 ms
    ref = simulate(sc, "proposed", engine="reference")
    log, _ = read_proxy_log(out / "nodes" / "proxy.parquet")
    for leg, col in enumerate(("delay_fwd", "delay_bwd")):
        rows_ = log[log[:, 0] == leg]
        seq, fate = rows_[:, 2].astype(np.int64), rows_[:, 6]
        seq_ok = seq < tr.array.shape[0]
        assert np.array_equal(fate[seq_ok] == FATE_LOST, np.isnan(ref[col][seq[seq_ok]])) and np.any(fate == FATE_LOST)
        d = tr[col][np.isfinite(tr[col])]
        assert d.size > 100 and np.all(d >= 0.2 - 1e-9)
    # the wall pushes along its normal: f_e x n = 0 on every row. Tolerance: 1e-9 relative plus
    # 1e-12 N, the rounding of k d n_i with the penetration d from positions of ~1e-2 m (eps k |x| ~ 1e-14 N)
    n = np.array([0.8660254037844387, 0.5, 0.0])
    f_e = np.column_stack([tr[f"f_e.{i}"] for i in range(3)])
    touching = np.linalg.norm(f_e, axis=1) > 1e-6
    assert np.all(np.isfinite(f_e[touching]))
    cross = np.linalg.norm(np.cross(f_e[touching], n), axis=1)
    assert np.all(cross <= 1e-9 * np.linalg.norm(f_e[touching], axis=1) + 1e-12)
    skipped = max(timing[s]["timing"]["steps_skipped"] / timing[s]["timing"]["steps"] for s in ("master", "slave"))
    stall = longest_stall_s(timing)
    print(f"oblique live: skipped {skipped:.1%} of the steps, longest stall {stall * 1e3:.1f} ms, "
          f"contact rows {int(touching.sum())}, diverged {tr.diverged}")
    if skipped < 0.05 and stall < 0.05:  # a run the record shows on time: it must behave like the simulation
        assert not tr.diverged and touching.sum() > 100
        x_m = np.column_stack([tr[f"x_m.{i}"] for i in range(3)])
        x_s = np.column_stack([tr[f"x_s.{i}"] for i in range(3)])
        assert np.max(np.linalg.norm(x_m - x_s, axis=1)) < 0.01 + 0.02 * stall / 0.05  # the simulation: 6.3 mm


def test_watchdog_holds_every_axis_on_a_cut_link_in_three_dof(tmp_path):
    """The oblique wall on 3 axes (vector mode), a 1 s proxy outage from 1.0 s: both watchdogs trip,
    the felt force is zero on every axis, the slave holds on every axis the position it had at the
    trip while the master moves on, and the run recovers -- judged on the rows the run recorded (a
    stall moves the instants; a hold shorter than 0.2 s is accepted only with a stall that explains it)."""
    import passivelink as pl

    sets = [s for s in OBLIQUE_1KHZ if "loss" not in s and "duration" not in s and "reference" not in s]
    # the hand moves obliquely in x-y, so that the slave moves on two axes when its watchdog trips
    sc = pl.scenario("oblique-wall-200ms", *sets, "simulation.duration_s=3.5", "operator.direction=[0.8, 0.6, 0.0]")
    res = run_live(sc, "proposed", tmp_path / "out", LiveOptions(outage="1.0:1.0"))
    tr, timing = res.trace, res.timing
    log, _ = read_proxy_log(res.out / "nodes" / "proxy.parquet")
    assert np.array_equal(log[:, 6] == FATE_OUTAGE, (log[:, 3] >= 1.0) & (log[:, 3] < 2.0))
    for side in ("master", "slave"):
        s = side[0]
        trips = assert_watchdog_follows_the_node_clock(tr.t, tr[f"ran_{s}"], tr[f"late_{s}"], tr[f"rx_seq_{s}"],
                                                       tr[f"watchdog_{s}"], tr[f"gain_{s}"])
        assert trips == timing[side]["watchdog"]["trips"] >= 1, side
    both = np.concatenate(([0], ((tr["gain_m"] == 0.0) & (tr["gain_s"] == 0.0)).astype(int), [0]))
    edges = np.flatnonzero(np.diff(both))
    start, stop = max(zip(edges[::2], edges[1::2]), key=lambda ab: ab[1] - ab[0])
    long_hold = (stop - start) * sc.simulation.dt_s >= 0.2
    assert long_hold or longest_stall_s(timing) >= 0.2
    for i in range(3):  # the operator feels nothing on any axis (no local loop in this scenario)
        assert np.max(np.abs(tr[f"f_fb.{i}"][start:stop])) < 1e-9
    trip_s = max(k for k in range(1, start + 1) if tr["watchdog_s"][k] == 1 and tr["watchdog_s"][k - 1] == 0)
    settled = settled_hold(tr, start, stop, sc.simulation.dt_s, timing) if long_hold else None
    if settled is not None:
        for i in range(3):  # the same hold PD on every axis, to the position of that axis at the trip
            assert np.ptp(tr[f"x_s.{i}"][settled]) < 0.2e-3, (i, longest_stall_s(timing), start, stop)
            assert abs(tr[f"x_s.{i}"][stop - 1] - tr[f"x_s.{i}"][trip_s]) < 0.05e-3, i
        assert np.ptp(tr["x_m.0"][start:stop]) > 1.5e-3 and np.ptp(tr["x_m.1"][start:stop]) > 1e-3  # the hand moves on
        assert np.ptp(tr["x_s.1"][trip_s - 200:trip_s]) > 0.2e-3  # the slave was moving on y before the trip
    after = np.arange(len(tr.t)) >= stop
    normal = (tr["watchdog_m"] == 0) & (tr["gain_m"] == 1.0) & (tr["watchdog_s"] == 0) & (tr["gain_s"] == 1.0)
    assert np.any(normal & after) and not tr.diverged
