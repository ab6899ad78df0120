"""The real-time loop of one controller half: `passivelink node master|slave`.

Each period k (deadline t_k = t0 + k dt, absolute; see clock.py) follows the order of
engine/loop.py, so a live run is comparable to `simulate()` row by row:
  1. delivery: drain the non-blocking UDP socket; decode and authenticate every datagram (drops
     counted by reason, packets.py) and offer the newest valid one to channel/receiver.accept
     (send time = sender's monotonic clock from the packet, receive time = this node's clock);
  2. sensing: dev.read (the simulated devices apply the encoder model, blocks/sensors.py);
     the slave also gets its contact model for the period (dev.contact: the walls' impedance for
     the simulated slave, the force-sensor reading for a real one);
  3. the controller half (arch/halves.py, the simulator's code) computes the payload and the
     impedance command; the safety layer (safety.py) blends it with a safe command when the
     watchdog has tripped and brakes above the velocity limit; the packet with sequence number k
     and the current send time goes out;
  4-5. dev.command renders the command over the period (the simulated device steps its model by
     exactly dt, including the operator hand or the environment);
  6. logging: row k holds the device state at t_k, the force applied over the period and the
     half's state, as the simulator logs them.

Overrun policy. These machines stall for tens of milliseconds now and then. When a wake-up comes
more than one period after its deadline, the node does not run the missed controller steps back
to back (that would send a burst of stale packets and command forces computed for instants that
are gone). It skips them: the device coasts through each missed period with the last command
still rendered -- what the amplifier of a real device does -- so the simulated physics still
advances by dt per period and device time stays equal to wall time; their rows are logged with
ran = 0, and the node resumes with the step whose deadline is the latest one passed. Skipped
steps send no packet (the peer sees them as lost packets). Overruns, skipped steps and the
longest stall are counted; after a stall the velocity estimate divides by the real interval.

SIGINT/SIGTERM stop the loop at the next period; the rows so far are written (Parquet) and the
timing report saved, and the process exits 0.
"""

from __future__ import annotations

import gc
import json
import math
import signal
import socket
import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..arch import layout as L
from ..channel.receiver import accept
from ..scenario.config import Scenario
from . import packets as pk
from .clock import TimingLog, clock, set_timer_slack, start_time_from_unix, try_realtime, wait_until
from .device import Device, make_device
from .net import open_socket, resolve
from .safety import Limits, Watchdog, blend, brake_command, hold_command

SIDES = ("master", "slave")
# Columns every node logs, before its device's columns and its half's state (MS_* / SS_*).
NODE_COLUMNS = ("t", "ran", "late", "rx_seq", "age", "tdot", "watchdog", "gain", "peer_hold", "limited",
                "f0", "c", "k", "f_act")
LIMIT_FORCE = 1  # bits of the "limited" column
LIMIT_VELOCITY = 2


def state_names(side: str) -> tuple[str, ...]:
    """Names of the half's state entries in layout order (MS_* for master, SS_* for slave)."""
    prefix = "MS_" if side == "master" else "SS_"
    width = L.MS_WIDTH if side == "master" else L.SS_WIDTH
    names = {v: k for k, v in vars(L).items() if k.startswith(prefix) and k != prefix + "WIDTH"}
    return tuple(names[i].lower() for i in range(width))


@dataclass
class NodeConfig:
    side: str  # "master" or "slave"
    scenario: Scenario  # duration_s already set to the run's duration
    controller: str
    key: bytes
    peer: tuple[str, int]  # where this node's packets go (the peer node, or the proxy)
    listen: tuple[str, int] | None = None
    listen_fd: int | None = None  # an inherited bound socket (used by `passivelink live`)
    out: Path | None = None  # writes <side>.parquet and <side>-timing.json here
    spin_s: float = 0.0005  # spin this long before each deadline [s]
    watchdog_s: float = 0.25  # no valid packet for this long trips the watchdog [s]
    ramp_s: float = 0.1  # watchdog force ramp (down and back up) [s]
    hold_stiffness_N_per_m: float | None = None  # slave hold PD; default: scenario coupling gains
    hold_damping_Ns_per_m: float | None = None  # default: critical, 2 sqrt(K_hold m)
    limits: Limits = field(default_factory=Limits)
    stalls: tuple[tuple[float, float], ...] = ()  # injected stalls (at [s], duration [s]) for tests
    device: str = "sim"
    device_args: dict = field(default_factory=dict)
    rt_priority: int = 0
    max_drain: int = 512  # datagrams read per period at most: bounds a period's work under a flood


class Node:
    """One half, its device, its socket and its log. `run()` executes the real-time loop."""

    def __init__(self, cfg: NodeConfig, device: Device | None = None, sock: socket.socket | None = None):
        from ..arch.halves import master_step, slave_step_env
        from ..arch.registry import get_architecture
        from ..engine.loop import new_receiver
        from ..engine.prepare import prepare

        if cfg.side not in SIDES:
            raise ValueError(f"side {cfg.side!r}: expected master or slave")
        self.cfg = cfg
        self.master = cfg.side == "master"
        sc = cfg.scenario
        self.arch = get_architecture(cfg.controller).code
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the CLI reports r-passivity warnings once, up front
            inputs = prepare(sc, cfg.controller)
        # The node's force limit becomes the actuator limit of the parameters, so the half (which
        # predicts the force its command renders, saturation included) and the device agree.
        p = inputs.params.copy()
        fmax = L.P_M_FMAX if self.master else L.P_S_FMAX
        p[fmax] = min(p[fmax], cfg.limits.force_N)
        self.inputs = replace(inputs, params=p)
        self.p = p
        self.dt = float(self.p[L.P_DT])
        self.n_steps = sc.n_steps
        self.half = master_step if self.master else slave_step_env
        self.dev = device or make_device(cfg.device, cfg.side, sc, self.inputs, cfg.limits.force_N, cfg.device_args)
        self.f_limit = float(p[fmax])
        self.codec = pk.Codec(cfg.key)
        self.sock = sock if sock is not None else open_socket(cfg.listen, cfg.listen_fd)
        self.clock = clock  # send-time clock; a test may drive the node on simulated time
        self.peer = resolve(cfg.peer)
        self.tx_type = pk.TYPE_FORWARD if self.master else pk.TYPE_BACKWARD
        self.rx_type = pk.TYPE_BACKWARD if self.master else pk.TYPE_FORWARD
        self.rx = new_receiver()
        self.pay = np.zeros(L.PAYLOAD_WIDTH)
        self.tx = np.zeros(L.PAYLOAD_WIDTH)
        self.st = np.zeros(L.MS_WIDTH if self.master else L.SS_WIDTH)
        self.counts = pk.new_counters()
        self.counts.update(send_errors=0, socket_errors=0)
        self.peer_flags = 0
        o = L.P_M_LOC_B if self.master else L.P_S_LOC_B
        self.local_b, self.local_k = float(self.p[o]), float(self.p[o + 1])
        g = sc.gains
        self.hold_k = g.coupling_stiffness_N_per_m if cfg.hold_stiffness_N_per_m is None else cfg.hold_stiffness_N_per_m
        # Default hold damping: critical for the hold spring on the device mass (2 sqrt(K m)); the
        # coupling damping (31 N s/m on 10 g) would make the hold creep with a 0.16 s time constant.
        mass = float(self.p[L.P_M_MASS if self.master else L.P_S_MASS])
        self.hold_b = 2.0 * math.sqrt(self.hold_k * mass) if cfg.hold_damping_Ns_per_m is None else cfg.hold_damping_Ns_per_m
        self.brake_b = max(self.hold_b, g.coupling_damping_Ns_per_m)  # velocity-limit brake
        self.x_hold = 0.0
        self.cmd = (0.0, self.local_b, self.local_k)
        self.columns = NODE_COLUMNS + tuple(self.dev.log_columns) + state_names(cfg.side)
        self.rows = np.full((self.n_steps, len(self.columns)), np.nan)
        self.limit_counts = {"force": 0, "velocity": 0}
        self.stop_reason = None
        self.diverged = False
        self.rows_valid = 0
        self.watchdog = None

    # --- signals -----------------------------------------------------------------------------
    def install_signal_handlers(self):
        def handler(signum, frame):
            self.stop_reason = signal.Signals(signum).name

        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, handler)

    def address(self) -> tuple:
        return self.sock.getsockname()

    # --- one period ------------------------------------------------------------------------------
    def _drain(self, now: float) -> bool:
        """Step 1: read every queued datagram, accept the newest valid one. True if one was."""
        counts = self.counts
        newest = self.rx[L.RX_SEQ]
        best = None
        for _ in range(self.cfg.max_drain):
            try:
                data = self.sock.recv(pk.MAX_DATAGRAM + 1)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                counts["socket_errors"] += 1
                break
            pkt = self.codec.decode(data, self.rx_type, L.PAYLOAD_WIDTH)
            if pkt.__class__ is str:
                counts[pkt] += 1
            elif pkt.seq <= newest or (best is not None and pkt.seq <= best.seq):
                counts["stale"] += 1
            else:
                if best is not None:
                    counts["superseded"] += 1
                best = pkt
        if best is None:
            return False
        accept(self.rx, best.seq, best.send_t, now, self.p[L.P_TDOT_TAU], self.p[L.P_TDOT_MAX])
        self.pay[:] = best.payload
        self.peer_flags = best.flags
        counts["accepted"] += 1
        return True

    def _step(self, n: int, now: float) -> None:
        got = self._drain(now)
        wd = self.watchdog
        just_tripped = wd.update(now, got)
        dev = self.dev
        x, v = dev.read(n)
        rx = self.rx
        if self.master:
            cmd = self.half(self.arch, self.p, self.st, self.pay, rx[L.RX_TDOT], x, v, self.tx)
            safe = (0.0, self.local_b, self.local_k)
        else:
            e0, ec, ek = dev.contact(n)
            cmd = self.half(self.arch, self.p, self.st, self.pay, rx[L.RX_TDOT], x, v, e0, ec, ek, self.tx)
            if just_tripped:
                self.x_hold = x
            safe = hold_command(self.x_hold, self.hold_k, self.hold_b, self.local_b, self.local_k)
            if wd.gain < 1.0:
                self.tx[L.BW_F] *= wd.gain  # the master feels the slave's force fade with the hold
        cmd = blend(wd.gain, cmd, safe)
        limited = 0
        if abs(v) > self.cfg.limits.velocity_m_per_s:
            cmd = brake_command(self.brake_b, self.local_b, self.local_k)
            limited |= LIMIT_VELOCITY
            self.limit_counts["velocity"] += 1
        flags = pk.FLAG_HOLD if wd.tripped else 0
        try:
            self.sock.sendto(self.codec.encode(self.tx_type, n, self.clock(), self.tx, flags), self.peer)
        except OSError:
            self.counts["send_errors"] += 1
        self.cmd = cmd
        f_act = dev.command(n, *cmd)
        if abs(f_act) >= self.f_limit * (1.0 - 1e-12):
            limited |= LIMIT_FORCE
            self.limit_counts["force"] += 1
        self._log(n, 1.0, now - (self.t0 + n * self.dt), limited, f_act, now)

    def _log(self, n, ran, late, limited, f_act, now):
        rx = self.rx
        have = rx[L.RX_N_ACCEPTED] > 0.0
        wd = self.watchdog
        row = [n * self.dt, ran, late, rx[L.RX_SEQ] if have else math.nan,
               now - rx[L.RX_SEND_T] if have else math.nan, rx[L.RX_TDOT],
               1.0 if wd.tripped else 0.0, wd.gain, 1.0 if self.peer_flags & pk.FLAG_HOLD else 0.0, limited,
               self.cmd[0], self.cmd[1], self.cmd[2], f_act]
        row.extend(self.dev.log_values())
        row.extend(self.st)
        self.rows[n] = row

    def _coast(self, n: int) -> None:
        """A skipped period (overrun policy): the device keeps rendering the last command."""
        f_act = self.dev.coast(n)
        self._log(n, 0.0, math.nan, 0, f_act, self.t0 + n * self.dt)

    def _check_bounds(self) -> bool:
        st = self.dev.state()
        if st is None:
            return False
        x, v = st
        ok = math.isfinite(x) and math.isfinite(v) and abs(x) <= self.p[L.P_X_BOUND] and abs(v) <= self.p[L.P_V_BOUND]
        return not ok

    # --- the loop --------------------------------------------------------------------------------
    def begin(self, t0: float) -> None:
        """Set the time of step 0 (local monotonic clock) and arm the watchdog from it."""
        self.t0 = t0
        self.watchdog = Watchdog(self.cfg.watchdog_s, self.cfg.ramp_s, last_valid=t0)

    def run(self, start_at_unix: float | None = None) -> dict:
        """Run until the duration is over, a signal arrives or the device leaves its bounds."""
        cfg = self.cfg
        slack = set_timer_slack(1)
        sched = try_realtime(cfg.rt_priority)
        dt, n_steps = self.dt, self.n_steps
        timing = TimingLog(n_steps, dt)
        stalls = sorted(cfg.stalls)
        gc.collect()
        gc.disable()  # a collection can take milliseconds; the loop creates no reference cycles
        self.begin(start_time_from_unix(start_at_unix))
        while self.t0 - clock() > 0.1 and self.stop_reason is None:
            time.sleep(0.05)  # a far start instant: stay responsive to SIGINT/SIGTERM meanwhile
        n = 0
        try:
            while n < n_steps and self.stop_reason is None:
                deadline = self.t0 + n * dt
                now = wait_until(deadline, cfg.spin_s)
                late = now - deadline
                if late >= dt:
                    m = min(int(late // dt), n_steps - n)
                    timing.stall(late, m)
                    for j in range(n, n + m):
                        self._coast(j)
                        if self._check_bounds():
                            self.diverged = True
                            n = j + 1
                            break
                    else:
                        n += m
                    if self.diverged or n >= n_steps:
                        break
                    late = now - (self.t0 + n * dt)
                timing.wake[n] = now
                timing.late[n] = late
                self._step(n, now)
                timing.compute[n] = clock() - now
                n += 1
                if self._check_bounds():
                    self.diverged = True
                    break
                if stalls and n * dt >= stalls[0][0]:
                    time.sleep(stalls.pop(0)[1])  # injected stall (tests): a blocked process
        finally:
            gc.enable()
            self.rows_valid = n
            try:
                self.dev.close()
            except Exception:  # a driver's close must not lose the trace
                pass
        if self.stop_reason is None:
            self.stop_reason = "diverged" if self.diverged else "duration"
        return self.report(timing, slack, sched)

    def report(self, timing: TimingLog, slack: bool, sched: str) -> dict:
        wd = self.watchdog
        return {
            "side": self.cfg.side,
            "controller": self.cfg.controller,
            "stopped_by": self.stop_reason,
            "diverged": self.diverged,
            "timing": timing.report(self.rows_valid),
            "packets": dict(self.counts),
            "watchdog": {"timeout_s": wd.timeout_s, "ramp_s": wd.ramp_s, "trips": wd.trips,
                         "tripped_s": wd.tripped_time_s, "tripped_at_end": wd.tripped},
            "limits": {"force_N": self.f_limit if math.isfinite(self.f_limit) else None, "velocity_m_per_s": _finite(self.cfg.limits.velocity_m_per_s),
                       "force_limited_periods": self.limit_counts["force"],
                       "velocity_limited_periods": self.limit_counts["velocity"]},
            "scheduling": {"spin_s": self.cfg.spin_s, "timer_slack_1ns": slack, "policy": sched},
            "t0_monotonic": self.t0,
        }

    def trace(self):
        from ..trace.trace import Trace

        return Trace(array=self.rows[:self.rows_valid], scenario=self.cfg.scenario, controller=self.cfg.controller,
                     diverged=self.diverged, source=f"live-{self.cfg.side}", columns=self.columns)

    def save(self, report: dict) -> tuple[Path, Path]:
        """<out>/<side>.parquet (the node's own columns) and <out>/<side>-timing.json."""
        out = Path(self.cfg.out or ".")
        tr = self.trace()
        tr.info = report
        p = tr.to_parquet(out / f"{self.cfg.side}.parquet")
        j = out / f"{self.cfg.side}-timing.json"
        from ..trace.trace import _atomic

        text = json.dumps(report, indent=2, allow_nan=False, default=_json_default)
        _atomic(j, lambda f: Path(f).write_text(text + "\n"))
        return p, j


def _finite(x):
    return float(x) if math.isfinite(x) else None


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    raise TypeError(type(x))


def format_report(rep: dict) -> str:
    """Human summary of a node report (printed at the end of a run)."""
    t = rep["timing"]

    def us(v):
        return "-" if v is None else (f"{v * 1e3:.1f} ms" if v >= 1e-3 else f"{v * 1e6:.0f} us")

    wl, pe, cp = t["wake_late_s"], t["period_error_abs_s"], t["compute_s"]
    pkts = rep["packets"]
    drops = ", ".join(f"{r} {pkts[r]}" for r in pk.DROP_REASONS)
    lim = rep["limits"]
    return (
        f"{rep['side']}: {t['steps']} steps ({t['steps_run']} run, {t['steps_skipped']} skipped in "
        f"{t['overruns']} overruns; longest stall {us(t['longest_stall_s'])}); stopped by {rep['stopped_by']}\n"
        f"  wake late p50 {us(wl['p50'])} p99 {us(wl['p99'])} max {us(wl['max'])}; "
        f"|period error| p50 {us(pe['p50'])} p99 {us(pe['p99'])} max {us(pe['max'])}; "
        f"compute p99 {us(cp['p99'])}\n"
        f"  packets accepted {pkts['accepted']}; dropped: {drops}\n"
        f"  watchdog trips {rep['watchdog']['trips']} ({rep['watchdog']['tripped_s']:.3f} s tripped); "
        f"limited periods: force {lim['force_limited_periods']}, velocity {lim['velocity_limited_periods']}"
    )
