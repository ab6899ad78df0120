"""A faithful fake of a Universal Robots controller's RTDE server and of the URScript program that
renders the ur-rtde driver's force command (devices/ur_rtde.py, docs/devices.md), on loopback TCP.

The server speaks RTDE protocol version 2 as the controller does: the handshake (V, v, O, I, S,
P), recipes by variable name ("NOT_FOUND" for a name it does not know, "IN_USE" for an input
another connection owns), data packages at the requested output frequency (every 2 ms tick of a
500 Hz controller, or every n-th), input data packages, several clients at once. Behind it, each
2 ms controller tick runs the program of docs/devices.md:

    f  = input_double_register_R, clamped to +-force_limit_N (the script's F_MAX)
    hb = input_int_register_R; a heartbeat unchanged for longer than watchdog_s -> f = 0
    force_mode along the axis with f (here: a simulated TCP, devices/stage.Stage, mass and
         viscosity standing for force_mode's admittance, plus `external_force_N` from a contact)
    output_double_register_R = f applied, output_int_register_R = hb consumed

and reports actual_TCP_pose = pose0 + axis x, actual_TCP_speed = axis v, actual_TCP_force =
axis * external_force_N (the wrench the environment applies to the tool), runtime_state
2 (playing) or 1 (stopped, after `stop_program()`: no force).

Faults for the tests of a node's safe stop: `stall()` (the server keeps the connection but sends
and answers nothing), `kill()` (it closes every connection and stops listening).
"""

from __future__ import annotations

import math
import select
import socket
import struct
import threading
import time

from .stage import Stage
from .ur_rtde import (DATA_PACKAGE, GET_URCONTROL_VERSION, PAUSE, REQUEST_PROTOCOL_VERSION,
                      RUNTIME_PLAYING, SETUP_INPUTS, SETUP_OUTPUTS, START, TEXT_MESSAGE, package,
                      recipe_format, split_packages)

TICK_S = 0.002  # the e-Series controller's 500 Hz
CONTROLLER_VERSION = (5, 15, 0, 0)


def _message(text: str, level: int = 1, source: str = "RTDE") -> bytes:
    t, s = text.encode()[:255], source.encode()[:255]
    return package(TEXT_MESSAGE, struct.pack(">B", len(t)) + t + struct.pack(">B", len(s)) + s + struct.pack(">B", level))


class _Client:
    def __init__(self, sock):
        self.sock = sock
        self.buf = bytearray()
        self.out = None  # (recipe id, names, struct, ticks per package)
        self.inp = None  # (recipe id, names, struct)
        self.started = False
        self.tick_count = 0


class UrRtdeFake:
    """The RTDE server of a UR controller and the ur-rtde program, on a loopback TCP port."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, axis=(1.0, 0.0, 0.0), register: int = 24,
                 mass_kg: float = 0.1, viscosity_Ns_per_m: float = 5.0, watchdog_s: float = 0.1,
                 force_limit_N: float = math.inf, pose0=(0.4, -0.1, 0.3, 0.0, math.pi, 0.0)):
        n = math.hypot(*axis)
        self.axis = tuple(a / n for a in axis)
        self.register = register
        self.watchdog_s = watchdog_s
        self.force_limit_N = force_limit_N
        self.pose0 = tuple(pose0)
        self.stage = Stage(mass_kg, viscosity_Ns_per_m, watchdog_s=None)
        self.external_force_N = 0.0
        self.runtime_state = RUNTIME_PLAYING
        # registers 0-47 of each kind, as on the controller; the program uses number `register`
        self.regs = {f"{io}_{kind}_register_{i}": (0.0 if kind == "double" else 0)
                     for io in ("input", "output") for kind in ("double", "int") for i in range(48)}
        self._last_hb = 0
        self._hb_seen_s = time.monotonic()
        self._stale_s = 0.0
        self.applied_N = 0.0
        self.input_packages = 0
        self.owners: dict[str, _Client] = {}
        self.clients: list[_Client] = []
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind((host, port))
        self.listener.listen(4)
        self.address = self.listener.getsockname()
        self._stalled = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._serve, name="ur-rtde-fake", daemon=True)
        self._thread.start()

    # --- what the controller knows -------------------------------------------------------------------
    def _output_types(self) -> dict[str, str]:
        regs = {f"output_{kind}_register_{i}": t for i in range(48) for kind, t in (("double", "DOUBLE"), ("int", "INT32"))}
        return {"timestamp": "DOUBLE", "actual_TCP_pose": "VECTOR6D", "actual_TCP_speed": "VECTOR6D",
                "actual_TCP_force": "VECTOR6D", "runtime_state": "UINT32", "robot_mode": "INT32", **regs}

    def _input_types(self) -> dict[str, str]:
        return {f"input_{kind}_register_{i}": t for i in range(48) for kind, t in (("double", "DOUBLE"), ("int", "INT32"))}

    def _value(self, name: str, x: float, v: float, t: float):
        a = self.axis
        if name == "timestamp":
            return (t,)
        if name == "actual_TCP_pose":
            p = self.pose0
            return (p[0] + a[0] * x, p[1] + a[1] * x, p[2] + a[2] * x, *p[3:])
        if name == "actual_TCP_speed":
            return (a[0] * v, a[1] * v, a[2] * v, 0.0, 0.0, 0.0)
        if name == "actual_TCP_force":
            f = self.external_force_N
            return (a[0] * f, a[1] * f, a[2] * f, 0.0, 0.0, 0.0)
        if name == "runtime_state":
            return (self.runtime_state,)
        if name == "robot_mode":
            return (7,)  # RUNNING
        return (self.regs[name],)

    # --- the program, once per controller tick ---------------------------------------------------------
    def _program_tick(self, now: float) -> None:
        """One cycle of the program; `now` [s, monotonic]: on the real controller a cycle is 2 ms of
        real time, so the heartbeat's age is measured in real time here (a late wake-up of this
        thread on a loaded machine does not stretch the watchdog)."""
        r = self.register
        hb = self.regs[f"input_int_register_{r}"]
        if hb != self._last_hb:
            self._last_hb, self._hb_seen_s = hb, now
        self._stale_s = now - self._hb_seen_s
        f = self.regs[f"input_double_register_{r}"]
        f = max(-self.force_limit_N, min(self.force_limit_N, f)) if math.isfinite(f) else 0.0
        if self.runtime_state != RUNTIME_PLAYING or self._stale_s > self.watchdog_s:
            f = 0.0
        self.applied_N = f
        self.stage.command(f + self.external_force_N)
        self.regs[f"output_double_register_{r}"] = f
        self.regs[f"output_int_register_{r}"] = hb

    # --- the server ------------------------------------------------------------------------------------
    def _serve(self) -> None:
        next_tick = time.monotonic()
        tick = 0
        while not self._stop.is_set():
            socks = [self.listener] + [c.sock for c in self.clients]
            try:
                ready, _, _ = select.select(socks, [], [], max(0.0, next_tick - time.monotonic()))
            except (OSError, ValueError):
                ready = []
            for s in ready:
                if s is self.listener:
                    try:
                        conn, _ = self.listener.accept()
                    except OSError:
                        continue
                    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    self.clients.append(_Client(conn))
                else:
                    self._receive(next(c for c in self.clients if c.sock is s))
            now = time.monotonic()
            # the controller's cycles that are due: after a late wake-up of this thread (a loaded
            # machine) the missed ones run back to back, up to 50 ms of them, so its clock (the
            # `timestamp` output: cycles x 2 ms) keeps real time
            done = 0
            while now >= next_tick and done < 25:
                tick += 1
                done += 1
                next_tick += TICK_S
                with self._lock:
                    self._program_tick(now)
                    if not self._stalled.is_set():
                        self._send_outputs(tick * TICK_S)
            if now >= next_tick:
                next_tick = now + TICK_S

    def _drop(self, c: _Client) -> None:
        if c in self.clients:
            self.clients.remove(c)
        for name in [n for n, o in self.owners.items() if o is c]:
            del self.owners[name]
        try:
            c.sock.close()
        except OSError:
            pass

    def _receive(self, c: _Client) -> None:
        try:
            chunk = c.sock.recv(65536)
        except OSError:
            chunk = b""
        if not chunk:
            self._drop(c)
            return
        if self._stalled.is_set():
            return  # hung: reads and ignores everything
        c.buf += chunk
        try:
            pkgs = split_packages(c.buf)
        except Exception:
            self._drop(c)
            return
        with self._lock:
            for kind, body in pkgs:
                reply = self._handle(c, kind, body)
                if reply:
                    try:
                        c.sock.sendall(reply)
                    except OSError:
                        self._drop(c)
                        return

    def _handle(self, c: _Client, kind: int, body: bytes) -> bytes | None:
        if kind == REQUEST_PROTOCOL_VERSION:
            ok = len(body) == 2 and struct.unpack(">H", body)[0] in (1, 2)
            return package(kind, struct.pack(">B", 1 if ok else 0))
        if kind == GET_URCONTROL_VERSION:
            return package(kind, struct.pack(">IIII", *CONTROLLER_VERSION))
        if kind == SETUP_OUTPUTS:
            if len(body) < 8:
                return package(kind, b"\x00")
            freq = struct.unpack_from(">d", body)[0]
            names = body[8:].decode("utf-8", "replace").split(",")
            known = self._output_types()
            types = [known.get(n, "NOT_FOUND") for n in names]
            if not (0 < freq <= 500) or "NOT_FOUND" in types:
                return package(kind, b"\x00" + ",".join(types).encode())
            c.out = (1, names, recipe_format(types), max(1, round(500.0 / freq)))
            return package(kind, b"\x01" + ",".join(types).encode())
        if kind == SETUP_INPUTS:
            names = body.decode("utf-8", "replace").split(",")
            known = self._input_types()
            types = [("IN_USE" if self.owners.get(n, c) is not c else known[n]) if n in known else "NOT_FOUND"
                     for n in names]
            if any(t in ("NOT_FOUND", "IN_USE") for t in types):
                return package(kind, b"\x00" + ",".join(types).encode())
            for n in names:
                self.owners[n] = c
            c.inp = (2, names, recipe_format(types))
            return package(kind, b"\x02" + ",".join(types).encode())
        if kind == START:
            c.started = c.out is not None
            return package(kind, struct.pack(">B", 1 if c.started else 0))
        if kind == PAUSE:
            c.started = False
            return package(kind, b"\x01")
        if kind == DATA_PACKAGE:
            if c.inp is None or not body or body[0] != c.inp[0] or len(body) != 1 + c.inp[2].size:
                return _message("RTDE input package does not match an input recipe", level=2)
            for name, value in zip(c.inp[1], c.inp[2].unpack_from(body, 1)):
                self.regs[name] = value
            self.input_packages += 1
            return None
        if kind == TEXT_MESSAGE:
            return None
        return _message(f"unknown RTDE package type {kind}", level=2)

    def _send_outputs(self, t: float) -> None:
        x, v = self.stage.state()
        for c in list(self.clients):
            if not c.started or c.out is None:
                continue
            c.tick_count += 1
            if c.tick_count % c.out[3]:
                continue
            rid, names, fmt, _ = c.out
            vals = [y for n in names for y in self._value(n, x, v, t)]
            try:
                c.sock.sendall(package(DATA_PACKAGE, struct.pack(">B", rid) + fmt.pack(*vals)))
            except OSError:
                self._drop(c)

    # --- test hooks ------------------------------------------------------------------------------------
    def stop_program(self) -> None:
        """The robot's program stops (runtime_state 1): no force."""
        self.runtime_state = 1

    def stall(self) -> None:
        """The server hangs: it keeps every connection open and sends or answers nothing."""
        self._stalled.set()

    def kill(self) -> None:
        """The server dies: every connection is closed, nothing listens."""
        self._stop.set()
        self._thread.join(timeout=2)
        for c in list(self.clients):
            self._drop(c)
        self.listener.close()

    def close(self) -> None:
        if not self._stop.is_set():
            self.kill()

