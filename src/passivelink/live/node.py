"""The real-time loop of one controller half: `passivelink node master|slave`.

Each period k (deadline t_k = t0 + k dt, absolute; see clock.py) is the simulator's period of
this side (engine/period.py master_half / slave_half, called compiled), with real I/O around it:
  - the socket: drain the non-blocking UDP socket; decode and authenticate every datagram (drops
    counted by reason, packets.py); the newest valid one is the packet offered to the half
    (send time = sender's monotonic clock from the packet, receive time = this node's clock);
  - the plant before the half: dev.read (the simulated devices apply the encoder model), and for
    the slave dev.contact (what the plant tells its controller about the contact);
  - the half (delivery, the controller, its logged signals under the trace's column names);
  - after it: the safety layer (safety.py) blends the command with a safe one when the watchdog
    has tripped and brakes above the velocity limit; the packet with sequence number k and the
    current send time goes out; dev.command renders the command over the period;
  - the row: the device's columns (x_m/v_m/f_h/... under the trace's names), the node's own.

Overrun policy. These machines stall for tens of milliseconds now and then. When a wake-up comes
more than one period after its deadline, the node does not run the missed controller steps back
to back (that would send a burst of stale packets and command forces computed for instants that
are gone). It skips them: the device coasts through each missed period with the last command
still rendered -- what the amplifier of a real device does -- so the simulated physics still
advances by dt per period and device time stays equal to wall time; their rows are logged with
ran = 0, and the node resumes with the step whose deadline is the latest one passed. Skipped
steps send no packet (the peer sees them as lost packets). Overruns, skipped steps and the
longest stall are counted; after a stall the velocity estimate divides by the real interval.
A stall longer than the watchdog timeout trips the watchdog at the resuming step (however fresh
the packets queued meanwhile look), and the command goes from the one rendered through the stall
over the watchdog ramp to the tripped watchdog's, then back up to the controller's: no force step.

SIGINT/SIGTERM stop the loop at the next period; the rows so far are written (Parquet) and the
timing report saved, and the process exits 130 / 143. Rows go to <out>/<side>.arrows as the run
goes (stream.py, flushed every `flush_s`), so a node killed outright leaves its rows up to the last
flush; a node that stops normally turns them into <side>.parquet and removes the stream. A device
that raises (a driver's I/O error, a timeout) stops the loop the same way: the device is closed
(zero force), the rows so far are kept and the report says "device-error" with what it raised
(`passivelink node` then exits 1). A device that stalls without raising holds the loop: the node
coasts the periods it missed afterwards, and the device's own watchdog (which the conformance suite
checks) stops its force meanwhile.
"""

from __future__ import annotations

import gc
import json
import math
import select
import socket
import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..controllers import get_controller, pack_controller_params
from ..core import layout as L
from ..core.io import write_json
from ..engine.compiled import half_jit
from ..engine.loop import new_receiver
from ..engine.period import IO_C, IO_E0, IO_EC, IO_EK, IO_F0, IO_K, IO_SEND_T, IO_SEQ, IO_T, IO_V, IO_X, make_period
from ..engine.prepare import RunInputs, pack_params
from ..scenario.config import Scenario
from ..trace.trace import Trace
from . import packets as pk
from .clock import TimingLog, clock, set_timer_slack, start_time_from_unix, try_realtime, wait_until
from .device import Device, DeviceSpecError, make_device
from .net import open_socket, resolve
from .safety import Limits, Watchdog, blend, brake_command, hold_command, norm_limit, velocity_exceeded
from .session import HS_SIZE, WINDOW_S, Session, config_word
from .stream import STREAM_SUFFIX, MemoryRows, RowStream, StreamRows, remove_quietly, stream_to_parquet
from .signals import stop_on_signals

SIDES = ("master", "slave")
# Columns every node logs after the trace's own columns: its bookkeeping and the command it sent.
# clock_offset / clock_unc: this node's estimate of (peer clock - own clock) and its uncertainty [s]
# at the step (live/session.py; NaN before the first sample).
NODE_COLUMNS = ("ran", "late", "rx_seq", "watchdog", "gain", "peer_hold", "limited", "f0", "c", "k", "f_act",
                "clock_offset", "clock_unc")
NODE_AXIS_COLUMNS = ("f0", "c", "k", "f_act")  # one column per axis on n axes (f0.0, f0.1, ...)
LIMIT_FORCE = 1  # bits of the "limited" column: an axis at its force limit
LIMIT_VELOCITY = 2  # an axis above its velocity limit: braked
LIMIT_FORCE_NORM = 4  # |F| above the norm limit: the command scaled to it
LIMIT_VELOCITY_NORM = 8  # |v| above the norm limit: braked


def node_axis_columns(nd: int) -> tuple[str, ...]:
    """NODE_COLUMNS on nd axes: the command and applied force per axis above one axis."""
    if nd == 1:
        return NODE_COLUMNS
    return tuple(n for c in NODE_COLUMNS for n in ([f"{c}.{i}" for i in range(nd)] if c in NODE_AXIS_COLUMNS else [c]))


def node_columns(ctrl, side: str, device_columns: tuple[str, ...], nd: int = 1) -> tuple[tuple[str, ...], dict[str, int]]:
    """A node trace's columns on nd axes, and where the device's log columns go (the first of its
    nd columns on n axes: every device column is then per axis, plants/base.py "Axes").

    The trace's own columns come first (ctrl.columns_for(nd): this side's filled, the other's NaN),
    so a merge is a concatenation by column owner; then the node's columns (node_axis_columns);
    then device columns the trace has no name for; then the half's state ("st.<field>", per axis
    "st.<field>.<axis>" for a per-axis controller's copies). The device's "x", "v" are x_m, v_m
    (x_s, v_s).
    """
    suffix = "_m" if side == "master" else "_s"
    cols = list(ctrl.columns_for(nd))
    where = {}
    extra = []
    for name in device_columns:
        mapped = name + suffix if name in ("x", "v") else name
        if mapped in L.TRACE and L.TRACE.field(mapped).owner == side:
            where[name] = cols.index(mapped if nd == 1 else f"{mapped}.0")
        else:
            extra.append(name)
    state = ctrl.master_state if side == "master" else ctrl.slave_state
    copies = ctrl.copies(nd)
    st_names = [f"st.{n}" for n in state.flat_names()] if copies == 1 else \
        [f"st.{n}.{j}" for j in range(copies) for n in state.flat_names()]
    extra_cols = extra if nd == 1 else [f"{n}.{i}" for n in extra for i in range(nd)]
    cols += list(node_axis_columns(nd)) + extra_cols + st_names
    for name in extra:
        where[name] = cols.index(name if nd == 1 else f"{name}.0")
    return tuple(cols), where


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
    limits: Limits | None = None  # None: the scenario's live.safety section (live/safety.Limits.from_scenario)
    stalls: tuple[tuple[float, float], ...] = ()  # injected stalls (at [s], duration [s]) for tests
    device: str = "sim"
    device_args: dict = field(default_factory=dict)
    rt_priority: int = 0
    max_drain: int = 512  # datagrams read per period at most: bounds a period's work under a flood
    view_to: tuple[str, int] | None = None  # live view: decimated rows to this address (live/view.py)
    seq_window_s: float = WINDOW_S  # a data packet may be at most this far ahead of the sender's step (session.py)
    clock_offset_s: float = 0.0  # testing: this node's clock reads this much ahead (a second machine)
    flush_s: float = 1.0  # rows go to disk (<out>/<side>.arrows) about this often [s]


class Node:
    """One half, its device, its socket and its log. `run()` executes the real-time loop."""

    def __init__(self, cfg: NodeConfig, device: Device | None = None, sock: socket.socket | None = None):
        if cfg.side not in SIDES:
            raise ValueError(f"side {cfg.side!r}: expected master or slave")
        self.cfg = cfg
        self.master = cfg.side == "master"
        sc = cfg.scenario
        # n axes (simulation.dof) and the passivity mode's variant of the controller (docs/ndof.md)
        self.nd = nd = sc.simulation.dof
        self.mode = sc.passivity.mode
        self.ctrl = ctrl = get_controller(cfg.controller).for_mode(self.mode)
        self.limits = lim = cfg.limits if cfg.limits is not None else Limits.from_scenario(sc)
        f_limits, self.v_limits = lim.axes(nd)  # LimitsError (a ValueError) names a bad one
        # The node's force limit becomes the actuator limit of the parameters, so the half (which
        # predicts the force its command renders, saturation included) and the device agree.
        p = pack_params(sc)
        d = L.P_MASTER if self.master else L.P_SLAVE
        axes = [d + i * L.DEVICE_STRIDE for i in range(nd)]  # each axis's DEVICE block
        for a, f in zip(axes, f_limits):
            p[a + L.D_FMAX] = min(p[a + L.D_FMAX], f)
        pc = pack_controller_params(ctrl, sc)
        # No per-period arrays for the whole run: the simulated master computes its operator's
        # inputs a block at a time (operator_feed.py), so a node's memory does not grow with the duration.
        self.inputs = RunInputs(controller=ctrl, params=p, controller_params=pc, x_ref=None, v_ref=None,
                                f_script=None, held_fwd=None, held_bwd=None, delay_fwd=None,
                                delay_bwd=None, ring_n=0, ndof=nd)
        self.dev = device or make_device(cfg.device, cfg.side, sc, self.inputs, f_limits[0] if nd == 1 else f_limits,
                                         cfg.device_args)
        if getattr(self.dev, "ndof", 1) != nd:
            raise DeviceSpecError(f"the {cfg.side} device has {getattr(self.dev, 'ndof', 1)} axes; the scenario has "
                                  f"simulation.dof = {nd}")
        # One flat workspace holds everything the compiled half reads and writes (engine/period.py
        # workspace_layout); the node's arrays below are views into it.
        period = make_period(ctrl, nd)
        lay = period.workspace(cfg.side)
        self.ws = ws = np.zeros(lay.width)
        view = {key: ws[lay.start(key):lay.start(key) + block.width] for key, block in lay.parts}
        view["params"][:] = p
        view["pc"][:] = pc
        self.p, self.pc, self.st, self.rx = view["params"], view["pc"], view["state"], view["rx"]
        self.pay, self.offered, self.tx = view["pay"], view["offered"], view["tx"]
        self.rx[:] = new_receiver()
        self.io = view["io"]
        # What the plant declares about itself: may the half predict with the nominal port model?
        # (Never under sampled rendering, where pack_params already set 0: the half then holds
        # F = f0 - c v - k x itself, so its prediction is exact whatever the plant.)
        if not getattr(self.dev, "port_model", True):
            for a in axes:
                self.p[a + L.D_PORT_MODEL] = 0.0
        self.dt = float(p[L.P_DT])
        self.n_steps = sc.n_steps
        self.half = half_jit(ctrl.name, cfg.side, nd, self.mode)
        self.f_limit = float(p[d + L.D_FMAX]) if nd == 1 else np.array([p[a + L.D_FMAX] for a in axes])
        self.v_limit = self.v_limits[0] if nd == 1 else np.array(self.v_limits)
        self.f_at_limit = [float(f) * (1.0 - 1e-12) for f in np.atleast_1d(self.f_limit)]  # "at the limit" per axis
        self.sock = sock if sock is not None else open_socket(cfg.listen, cfg.listen_fd)
        self.clock = clock  # send-time clock; a test may drive the node on simulated time
        self.peer = resolve(cfg.peer)
        self.tx_type = pk.TYPE_FORWARD if self.master else pk.TYPE_BACKWARD
        self.rx_type = pk.TYPE_BACKWARD if self.master else pk.TYPE_FORWARD
        self.rx_width = self.offered.shape[0]
        state = ctrl.master_state if self.master else ctrl.slave_state
        # the force the slave sends back fades with the watchdog hold (if its payload has one): the
        # slots of "f" in every copy of the backward block (one per axis, or one vector of the port)
        self.tx_force = np.zeros(0, dtype=np.int64)
        if not self.master and "f" in ctrl.backward:
            off, size, w = ctrl.backward.offset("f"), ctrl.backward.field("f").size, ctrl.backward.width
            self.tx_force = np.array([j * w + off + i for j in range(ctrl.copies(nd)) for i in range(min(size, nd))],
                                     dtype=np.int64)
        self.counts = pk.new_counters()
        self.counts.update(send_errors=0, socket_errors=0, handshake=0, before_start=0, unsent_no_session=0, config=0)
        self.session: Session | None = None  # made in begin(): it needs the step-0 instant
        self.peer_flags = 0
        if nd == 1:
            self.local_b, self.local_k = float(p[d + L.D_LOC_B]), float(p[d + L.D_LOC_K])
        else:
            self.local_b = np.array([p[a + L.D_LOC_B] for a in axes])
            self.local_k = np.array([p[a + L.D_LOC_K] for a in axes])
        g = sc.gains
        self.hold_k = g.coupling_stiffness_N_per_m if cfg.hold_stiffness_N_per_m is None else cfg.hold_stiffness_N_per_m
        # Default hold damping: critical for the hold spring on the device mass (2 sqrt(K m)); the
        # coupling damping (31 N s/m on 10 g) would make the hold creep with a 0.16 s time constant.
        # (One stiffness and damping for every axis: the devices are isotropic, docs/ndof.md.)
        mass = float(p[d + L.D_MASS])
        self.hold_b = 2.0 * math.sqrt(self.hold_k * mass) if cfg.hold_damping_Ns_per_m is None else cfg.hold_damping_Ns_per_m
        for what, v in (("hold stiffness", self.hold_k), ("hold damping", self.hold_b)):
            if not (math.isfinite(v) and v >= 0.0):  # a negative spring or damper generates energy
                raise ValueError(f"{what} {v!r}: must be a finite number >= 0")
        self.brake_b = max(self.hold_b, g.coupling_damping_Ns_per_m)  # velocity-limit brake
        self.zero = 0.0 if nd == 1 else np.zeros(nd)
        self.x_hold = self.zero
        self.cmd = (self.zero, self.local_b, self.local_k)
        self.columns, self.dev_cols = node_columns(ctrl, cfg.side, tuple(self.dev.log_columns), nd)
        col = {c: i for i, c in enumerate(self.columns)}
        self.c_node = col["ran"]
        self.c_state = col["st." + state.flat_names()[0] + ("" if ctrl.copies(nd) == 1 else ".0")] if state.width \
            else len(self.columns)
        self.c_force = col[("f_fb" if self.master else "f_s") + ("" if nd == 1 else ".0")]
        self.force_sign = -1.0 if self.master else 1.0  # f_fb = -(force applied to the master device)
        # the columns a skipped period holds from the period before: what the half last computed
        own = ctrl.master_signals if self.master else ctrl.slave_signals
        channel = ("T2", "Tdot2") if self.master else ("T1", "Tdot1")
        self.held_cols = np.array([i for i, c in enumerate(ctrl.columns_for(nd))
                                   if L.base_column(c) in own or c in channel], dtype=np.int64)
        # Numba compiles (or loads from its disk cache) on the first call: made here, on copies, so
        # that it does not stall step 0 by seconds (measured 2.1 s for a 3-axis half, cache warm)
        self.half(self.ws.copy(), np.full(len(self.columns), math.nan))
        # the rows: streamed to <out>/<side>.arrows when the node writes files, else kept in memory
        if cfg.out is not None:
            meta = Trace(array=np.zeros((0, len(self.columns))), scenario=sc, controller=cfg.controller,
                         source=f"live-{cfg.side}", columns=self.columns).meta()
            stream = RowStream(self.stream_path, self.columns, meta)
            self.store = StreamRows(stream, len(self.columns), max(1, round(cfg.flush_s / self.dt)))
        else:
            self.store = MemoryRows(self.n_steps, len(self.columns))
        self.limit_counts = {"force": 0, "velocity": 0, "force_norm": 0, "velocity_norm": 0}
        self.peer_error = None  # a peer of another dof / passivity mode (session.py): the run stops
        self.stop_reason = None
        self.device_error = None  # what the device raised, if it stopped the run
        self.diverged = False
        self.rows_valid = 0
        self.watchdog = None
        self.view = None
        if cfg.view_to is not None:  # lazy: only a run with --view pays for the feed's thread
            from .view import ViewFeed

            self.view = ViewFeed(cfg.view_to, self.columns, cfg.side)

    # --- signals -----------------------------------------------------------------------------
    def install_signal_handlers(self):
        stop_on_signals(self)

    def address(self) -> tuple:
        return self.sock.getsockname()

    # --- one period ------------------------------------------------------------------------------
    def local(self) -> float:
        """This node's clock [s] (the monotonic clock, shifted by an injected offset in tests)."""
        return self.clock() + self.cfg.clock_offset_s

    def _send(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.peer)
        except OSError:
            self.counts["send_errors"] += 1

    def _drain(self, now: float, offer: bool = True) -> int:
        """Read every queued datagram; the newest valid one goes into self.offered. Its seq, or -1.

        Handshake-sized datagrams go to the session (session.py: they are tagged with the long-term
        key, data packets with the session's direction key); its replies go out at once."""
        counts = self.counts
        sess = self.session
        sess.new_period()
        newest = self.rx[L.RX_SEQ]
        best = None
        limit = None
        for _ in range(self.cfg.max_drain):
            try:
                data = self.sock.recv(pk.MAX_DATAGRAM + 1)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                counts["socket_errors"] += 1
                break
            if len(data) == HS_SIZE:
                had = sess.keys
                outcome, reply = sess.on_handshake(data, self.local(), self.local)
                counts[outcome] += 1
                if reply is not None:
                    self._send(reply)
                if sess.config_mismatch is not None and self.peer_error is None:
                    self.peer_error = sess.config_mismatch  # the run stops (session.py, "Axes")
                    self.stop_reason = "peer-mismatch"
                if had is not None and sess.keys is not had:
                    # a new session (the peer restarted): its sequence numbers start again
                    self.rx[L.RX_SEQ] = newest = -1.0
                    best = None
                continue
            rx = sess.rx
            pkt = (pk.size_reason(data) or "nosession") if rx is None else rx.decode(data, self.rx_type, self.rx_width)
            if pkt.__class__ is str:
                counts[pkt] += 1
                continue
            if limit is None:
                limit = sess.step_limit(now + self.cfg.clock_offset_s)
            if pkt.seq > limit:
                counts["ahead"] += 1
            elif pkt.seq <= newest or (best is not None and pkt.seq <= best.seq):
                counts["stale"] += 1
            else:
                if best is not None:
                    counts["superseded"] += 1
                best = pkt
        if best is None:
            return -1
        if self.master:
            sess.peer_confirmed = True
        if not offer:
            counts["before_start"] += 1
            return -1
        self.offered[:] = best.payload
        self.best_send_t = best.send_t
        self.peer_flags = best.flags
        counts["accepted"] += 1
        return best.seq

    def poll_handshake(self, now: float) -> None:
        """Before step 0: answer and send handshake messages (the master HELLOs until answered)."""
        self._drain(now, offer=False)
        sess = self.session
        t = self.local()
        if sess.hello_due(t):
            self._send(sess.hello(t))

    def _step(self, n: int, now: float) -> None:
        seq = self._drain(now)
        wd = self.watchdog
        gap = now - self._prev_now
        self._prev_now = now
        just_tripped = wd.update(now, seq >= 0)
        if gap > wd.timeout_s:
            # Our own loop did not run for longer than the timeout (safety.Watchdog.update trips on
            # that). The device rendered the last command meanwhile: start from it and ramp over
            # ramp_s to what the tripped watchdog commands (hold, then back to the controller).
            self.freeze = 1.0
            self.frozen_cmd = self.cmd
        elif self.freeze > 0.0:
            self.freeze = max(0.0, self.freeze - gap / wd.ramp_s) if wd.ramp_s > 0.0 else 0.0
        dev = self.dev
        x, v = dev.read(n)
        io = self.io
        nd = self.nd
        io[IO_T] = now + self.cfg.clock_offset_s
        io[IO_SEQ] = seq
        io[IO_SEND_T] = self.best_send_t if seq >= 0 else 0.0
        if nd == 1:
            io[IO_X] = x
            io[IO_V] = v
            if not self.master:
                io[IO_E0], io[IO_EC], io[IO_EK] = dev.contact(n)
        else:
            io[IO_X:IO_X + nd] = x
            io[IO_V:IO_V + nd] = v
            if not self.master:
                io[IO_E0:IO_E0 + nd], io[IO_EC:IO_EC + nd], io[IO_EK:IO_EK + nd] = dev.contact(n)
        self.half(self.ws, self.store.row(n))
        if nd == 1:
            cmd = (float(io[IO_F0]), float(io[IO_C]), float(io[IO_K]))
        else:
            cmd = (io[IO_F0:IO_F0 + nd].copy(), io[IO_C:IO_C + nd].copy(), io[IO_K:IO_K + nd].copy())
        if self.master:
            safe = (self.zero, self.local_b, self.local_k)
        else:
            if just_tripped:  # (a copy: a plant may hand out the array it keeps integrating)
                self.x_hold = x if nd == 1 else np.array(x, dtype=float)
            safe = hold_command(self.x_hold, self.hold_k, self.hold_b, self.local_b, self.local_k)
            if wd.gain < 1.0 and self.tx_force.size:
                self.tx[self.tx_force] *= wd.gain  # the master feels the slave's force fade with the hold
        cmd = blend(wd.gain, cmd, safe)
        if self.freeze > 0.0:
            cmd = blend(self.freeze, self.frozen_cmd, cmd)
        limited = 0
        lim = self.limits
        if nd == 1:
            axis_fast = abs(v) > self.v_limit
            speed_fast = abs(v) > lim.velocity_norm_m_per_s
        else:
            axis_fast, speed_fast = velocity_exceeded(v, self.v_limits, lim.velocity_norm_m_per_s)
        if axis_fast or speed_fast:
            cmd = brake_command(self.brake_b, self.local_b, self.local_k)
            if axis_fast:
                limited |= LIMIT_VELOCITY
                self.limit_counts["velocity"] += 1
            if speed_fast:
                limited |= LIMIT_VELOCITY_NORM
                self.limit_counts["velocity_norm"] += 1
        if lim.force_norm_N < math.inf:
            cmd, scale = norm_limit(cmd, x, v, lim.force_norm_N)
            if scale < 1.0:
                limited |= LIMIT_FORCE_NORM
                self.limit_counts["force_norm"] += 1
        flags = pk.FLAG_HOLD if wd.tripped else 0
        sess = self.session
        t_local = self.local()
        if sess.hello_due(t_local):
            self._send(sess.hello(t_local))
        if sess.tx is not None:  # the data packet last (the lockstep test takes each step's last datagram)
            self._send(sess.tx.encode(self.tx_type, n, self.local(), self.tx, flags))
        else:
            self.counts["unsent_no_session"] += 1
        self.cmd = cmd
        f_act = dev.command(n, *cmd)
        at_limit = abs(f_act) >= self.f_limit * (1.0 - 1e-12) if nd == 1 else \
            any(abs(a) >= b for a, b in zip(np.asarray(f_act).tolist(), self.f_at_limit))
        if at_limit:
            limited |= LIMIT_FORCE
            self.limit_counts["force"] += 1
        self._log(n, 1.0, now - (self.t0 + n * self.dt), limited, f_act)

    def _log(self, n, ran, late, limited, f_act):
        """The row's plant and node columns (the half wrote its own signals)."""
        rx = self.rx
        row = self.store.row(n)
        row[L.C_T] = n * self.dt
        wd = self.watchdog
        c = self.c_node
        rx_seq = rx[L.RX_SEQ] if rx[L.RX_N_ACCEPTED] > 0.0 else math.nan
        peer_hold = 1.0 if self.peer_flags & pk.FLAG_HOLD else 0.0
        nd = self.nd
        if nd == 1:
            for name, value in zip(self.dev.log_columns, self.dev.log_values()):
                row[self.dev_cols[name]] = value
            row[self.c_force] = self.force_sign * f_act
            row[c:c + len(NODE_COLUMNS)] = (
                ran, late, rx_seq, 1.0 if wd.tripped else 0.0, wd.gain, peer_hold, limited,
                self.cmd[0], self.cmd[1], self.cmd[2], f_act, self.session.clock.offset, self.session.clock.uncertainty)
        else:
            for name, value in zip(self.dev.log_columns, self.dev.log_values()):
                j = self.dev_cols[name]
                row[j:j + nd] = value
            row[self.c_force:self.c_force + nd] = self.force_sign * np.asarray(f_act)
            row[c:c + 7] = (ran, late, rx_seq, 1.0 if wd.tripped else 0.0, wd.gain, peer_hold, limited)
            j = c + 7
            for part in (self.cmd[0], self.cmd[1], self.cmd[2], f_act):
                row[j:j + nd] = part
                j += nd
            row[j] = self.session.clock.offset
            row[j + 1] = self.session.clock.uncertainty
        row[self.c_state:self.c_state + self.st.shape[0]] = self.st

    def _coast(self, n: int) -> None:
        """A skipped period (overrun policy): the device keeps rendering the last command; the
        half's signals hold what it last computed."""
        f_act = self.dev.coast(n)
        if n > 0:
            self.store.row(n)[self.held_cols] = self.store.row(n - 1)[self.held_cols]
        self._log(n, 0.0, math.nan, 0, f_act)

    def _check_bounds(self) -> bool:
        st = self.dev.state()
        if st is None:
            return False
        x, v = st
        xb, vb = self.p[L.P_X_BOUND], self.p[L.P_V_BOUND]
        if self.nd == 1:
            ok = math.isfinite(x) and math.isfinite(v) and abs(x) <= xb and abs(v) <= vb
            return not ok
        # plain floats: NumPy's reductions on 3 values cost more than the comparisons (per period)
        x, v = np.asarray(x, dtype=float).ravel().tolist(), np.asarray(v, dtype=float).ravel().tolist()
        return not (all(abs(a) <= xb for a in x) and all(abs(a) <= vb for a in v))  # NaN fails <=

    # --- the loop --------------------------------------------------------------------------------
    def begin(self, t0: float) -> None:
        """Set the time of step 0 (local monotonic clock) and arm the watchdog from it."""
        self.t0 = t0
        self.watchdog = Watchdog(self.cfg.watchdog_s, self.cfg.ramp_s, last_valid=t0)
        self._prev_now = t0  # the previous executed step (a stall: a gap longer than the watchdog timeout)
        self.freeze = 0.0  # weight of the command rendered through a stall, ramping to 0 after it
        self.frozen_cmd = self.cmd
        if self.session is None:
            self.session = Session(self.cfg.side, self.cfg.key, t0 + self.cfg.clock_offset_s, self.dt,
                                   self.cfg.seq_window_s, config=config_word(self.nd, self.ctrl.axes))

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
        # Until step 0: the handshake (session keys, clock samples), staying responsive to signals.
        while self.stop_reason is None:
            now = clock()
            if now >= self.t0 - 0.002:
                break
            try:
                select.select([self.sock], [], [], min(0.005, self.t0 - 0.002 - now))
            except (InterruptedError, OSError, ValueError):
                pass
            self.poll_handshake(clock())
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
                timing.ran(n, now, late)
                self._step(n, now)
                timing.computed(clock() - now)
                if self.view is not None:
                    self.view.offer(n, self.store.row(n))  # a queue put, never blocks (live/view.py)
                n += 1
                if self._check_bounds():
                    self.diverged = True
                    break
                if stalls and n * dt >= stalls[0][0]:
                    time.sleep(stalls.pop(0)[1])  # injected stall (tests): a blocked process
        except Exception as exc:  # the device raised (a driver's I/O error): safe stop, rows so far kept
            self.stop_reason = "device-error"
            self.device_error = f"{type(exc).__name__}: {exc}"
        finally:
            gc.enable()
            self.rows_valid = n
            self.store.finish(n)
            if self.view is not None:
                self.view.close()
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
            "device_error": self.device_error,
            "diverged": self.diverged,
            "timing": timing.report(self.rows_valid),
            "packets": dict(self.counts),
            "watchdog": {"timeout_s": wd.timeout_s, "ramp_s": wd.ramp_s, "trips": wd.trips,
                         "tripped_s": wd.tripped_time_s, "tripped_at_end": wd.tripped},
            "limits": {"force_N": _finite_axes(self.f_limit), "velocity_m_per_s": _finite_axes(self.v_limit),
                       "force_norm_N": _finite(self.limits.force_norm_N),
                       "velocity_norm_m_per_s": _finite(self.limits.velocity_norm_m_per_s),
                       "force_limited_periods": self.limit_counts["force"],
                       "velocity_limited_periods": self.limit_counts["velocity"],
                       "force_norm_limited_periods": self.limit_counts["force_norm"],
                       "velocity_norm_limited_periods": self.limit_counts["velocity_norm"]},
            "axes": {"dof": self.nd, "passivity_mode": self.mode},
            "peer_error": self.peer_error,
            "scheduling": {"spin_s": self.cfg.spin_s, "timer_slack_1ns": slack, "policy": sched},
            "t0_monotonic": self.t0 + self.cfg.clock_offset_s,
            "session": self.session.report(),
            "clock_offset_injected_s": self.cfg.clock_offset_s,
            **({"view": self.view.report()} if self.view is not None else {}),
        }

    @property
    def stream_path(self) -> Path:
        return Path(self.cfg.out or ".") / f"{self.cfg.side}{STREAM_SUFFIX}"

    def trace(self):
        return Trace(array=self.store.rows(self.rows_valid), scenario=self.cfg.scenario, controller=self.cfg.controller,
                     diverged=self.diverged, source=f"live-{self.cfg.side}", columns=self.columns)

    def save(self, report: dict) -> tuple[Path, Path]:
        """<out>/<side>.parquet (the node's own columns) and <out>/<side>-timing.json. A streamed
        node converts its row stream batch by batch (memory: one batch), then removes the stream."""
        out = Path(self.cfg.out or ".")
        j = write_json(out / f"{self.cfg.side}-timing.json", report, default=_json_default)
        if isinstance(self.store, StreamRows):
            meta = Trace(array=np.zeros((0, len(self.columns))), scenario=self.cfg.scenario,
                         controller=self.cfg.controller, diverged=self.diverged, source=f"live-{self.cfg.side}",
                         columns=self.columns, info=json.loads(json.dumps(report, default=_json_default))).meta()
            p = stream_to_parquet(self.stream_path, out / f"{self.cfg.side}.parquet", meta)
            remove_quietly(self.stream_path)
        else:
            tr = self.trace()
            tr.info = report
            p = tr.to_parquet(out / f"{self.cfg.side}.parquet")
        return p, j


def _finite(x):
    return float(x) if math.isfinite(x) else None


def _finite_axes(x):
    """A limit for the report: a number (one axis) or a list of one per axis; None for none (inf)."""
    if np.ndim(x) == 0:
        return _finite(float(x))
    return [_finite(float(a)) for a in x]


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
        f"limited periods: force {lim['force_limited_periods']}, velocity {lim['velocity_limited_periods']}, "
        f"force norm {lim['force_norm_limited_periods']}, velocity norm {lim['velocity_norm_limited_periods']}"
    )
