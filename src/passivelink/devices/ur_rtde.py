"""`ur-rtde`: a Universal Robots arm's tool along one axis, over RTDE (Real-Time Data Exchange).

RTDE is UR's public protocol on TCP port 30004 (the "Real-Time Data Exchange (RTDE) guide" of
Universal Robots), protocol version 2. Every package is big-endian:

    header          uint16 size (of the whole package, header included) | uint8 type
    'V' (86)        client: uint16 protocol version (2)          robot: uint8 accepted
    'v' (118)       client: -                                    robot: uint32 major, minor, bugfix, build
    'O' (79)        client: double output frequency [Hz] | comma-separated variable names
                    robot: uint8 output recipe id | comma-separated types ("NOT_FOUND" for an unknown name)
    'I' (73)        client: comma-separated variable names
                    robot: uint8 input recipe id | comma-separated types ("IN_USE" if another client
                    or a fieldbus owns one, "NOT_FOUND")
    'S' (83)        client: -  robot: uint8 accepted     start the output stream
    'P' (80)        client: -  robot: uint8 accepted     pause it
    'U' (85)        uint8 recipe id | the recipe's values in order (robot -> client at the output
                    frequency: an output recipe; client -> robot: an input recipe, no reply)
    'M' (77)        uint8 length | message | uint8 length | source | uint8 warning level (robot -> client)

Types: DOUBLE (d), UINT32 (I), INT32 (i), UINT64 (Q), UINT8 (B), BOOL (?), VECTOR3D (3d),
VECTOR6D (6d), VECTOR6INT32, VECTOR6UINT32.

This driver's recipes (R = the `register_number` option, 24 by default: registers 24-47 are the ones a
fieldbus does not use):

    outputs  timestamp, actual_TCP_pose, actual_TCP_speed, actual_TCP_force, runtime_state,
             output_double_register_R (the force the robot's program applies now [N]),
             output_int_register_R (the heartbeat it last consumed)
    inputs   input_double_register_R (the force command [N] along the axis),
             input_int_register_R (a heartbeat: incremented with every command)

Per control period: `read` takes the newest data package (waiting up to `timeout_s` for one newer
than the last) and returns x = axis . (p - p_open) [m] and v = axis . p' [m/s] of the TCP
(p_open: the TCP position when the driver connected), `force_sensor` the TCP force projected on the
axis, times `tcp_force_sign`; `command` sends the input package. The robot renders the force with
the URScript of docs/devices.md (force_mode along the axis), which zeroes the force by itself when
the heartbeat stops changing for its watchdog time -- `watchdog_s` declares it. A server that
stops sending (stalled) or closes the connection (dead) is a DeviceIOError at the next read: the
node stops safely, and the robot's program zeroes the force on its own watchdog.

The robot's controller runs RTDE at 500 Hz (e-Series; 125 Hz on CB3): `frequency_hz` is at most
500, and a node's control period must be at least 1 / frequency_hz (2 ms) -- `min_period_s`.
`devices/ur_rtde_fake.UrRtdeFake` is a faithful fake of the server and of that program.
"""

from __future__ import annotations

import math
import select
import socket
import struct
import time
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, field_validator

from ..plants.base import PlantConfigError
from .base import Driver

PORT = 30004
PROTOCOL_VERSION = 2
REQUEST_PROTOCOL_VERSION, GET_URCONTROL_VERSION = ord("V"), ord("v")
SETUP_OUTPUTS, SETUP_INPUTS, START, PAUSE = ord("O"), ord("I"), ord("S"), ord("P")
DATA_PACKAGE, TEXT_MESSAGE = ord("U"), ord("M")
HEADER = struct.Struct(">HB")
TYPE_FORMATS = {"DOUBLE": "d", "UINT32": "I", "INT32": "i", "UINT64": "Q", "UINT8": "B", "BOOL": "?",
                "VECTOR3D": "3d", "VECTOR6D": "6d", "VECTOR6INT32": "6i", "VECTOR6UINT32": "6I"}
RUNTIME_PLAYING = 2  # runtime_state: 0 stopping, 1 stopped, 2 playing, 3 pausing, 4 paused, 5 resuming


def package(kind: int, payload: bytes = b"") -> bytes:
    """One RTDE package: the header (size includes it) and the payload."""
    return HEADER.pack(HEADER.size + len(payload), kind) + payload


def recipe_format(types: list[str]) -> struct.Struct:
    """The struct of a data package's values (after the recipe id) for these RTDE type names."""
    return struct.Struct(">" + "".join(TYPE_FORMATS[t] for t in types))


def split_packages(buf: bytearray) -> list[tuple[int, bytes]]:
    """Remove the complete packages at the front of `buf`; [(type, payload), ...]."""
    out = []
    while len(buf) >= HEADER.size:
        size, kind = HEADER.unpack_from(buf)
        if size < HEADER.size:
            raise DeviceIOError(f"ur-rtde: malformed package header (size {size})")
        if len(buf) < size:
            break
        out.append((kind, bytes(buf[HEADER.size:size])))
        del buf[:size]
    return out


class DeviceIOError(RuntimeError):
    """The RTDE server did not answer as the protocol says (timeout, closed connection, refusal)."""


class UrRtdeOptions(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    host: Annotated[str, Field(min_length=1, max_length=253)]  # the robot's address
    port: Annotated[int, Field(gt=0, lt=65536)] = PORT
    # the TCP direction in the robot's base frame that is the slave axis (normalized)
    axis: Annotated[list[Annotated[float, Field(ge=-1, le=1)]], Field(min_length=3, max_length=3)] = [1.0, 0.0, 0.0]
    register_number: Annotated[int, Field(ge=0, le=47)] = 24  # the input/output double and int registers used
    frequency_hz: Annotated[float, Field(gt=0, le=500)] = 500.0  # RTDE output rate (e-Series: <= 500 Hz)
    timeout_s: Annotated[float, Field(gt=0, le=5)] = 0.05  # no fresh data package within this: a device error
    watchdog_s: Annotated[float, Field(gt=0, le=10)] = 0.1  # the robot program's heartbeat watchdog (declared)
    # actual_TCP_force is the wrench the environment applies to the tool: the slave's f_e is its opposite
    tcp_force_sign: Annotated[int, Field(ge=-1, le=1)] = -1

    @field_validator("axis")
    @classmethod
    def _direction(cls, v):
        if math.hypot(*v) < 1e-3:
            raise ValueError("must be a direction (a nonzero 3-vector)")
        return v

    @field_validator("tcp_force_sign")
    @classmethod
    def _sign(cls, v):
        if v not in (1, -1):
            raise ValueError("must be +1 or -1")
        return v


OUTPUTS = ("timestamp", "actual_TCP_pose", "actual_TCP_speed", "actual_TCP_force", "runtime_state",
           "output_double_register_{r}", "output_int_register_{r}")
INPUTS = ("input_double_register_{r}", "input_int_register_{r}")


class UrRtdeDriver(Driver):
    """The RTDE client (see the module docstring)."""

    Options = UrRtdeOptions
    log_columns = ("x", "v", "f_cmd", "f_tcp")

    @classmethod
    def min_period_s(cls, options) -> float:
        return 1.0 / options.frequency_hz

    def __init__(self, options, calibration, force_limit_N=math.inf):
        super().__init__(options, calibration, force_limit_N)
        self.watchdog_s = options.watchdog_s
        n = math.hypot(*options.axis)
        self.axis = tuple(a / n for a in options.axis)
        self.buf = bytearray()
        self.heartbeat = int(time.monotonic_ns() // 1000) % 1_000_000_000  # a new session's counter differs
        self.latest = None  # the newest output values (a dict)
        self._t_latest = -math.inf  # when it arrived (time.monotonic)
        self._fresh = False  # a package arrived since the last read
        self._sent_heartbeat = None
        try:
            self.sock = socket.create_connection((options.host, options.port), timeout=max(options.timeout_s, 0.5))
        except OSError as exc:
            raise PlantConfigError(f"devices.options.host {options.host!r}: no RTDE server at "
                                   f"{options.host}:{options.port} ({exc.strerror or exc})") from None
        try:
            self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._handshake()
        except (DeviceIOError, OSError) as exc:
            self.sock.close()
            raise PlantConfigError(f"devices.options.host {options.host!r}: RTDE handshake with "
                                   f"{options.host}:{options.port} failed ({exc})") from None

    # --- protocol ------------------------------------------------------------------------------
    def _request(self, kind: int, payload: bytes = b"") -> bytes:
        """Send a control package and return the payload of the reply of the same type (data and
        text-message packages that arrive meanwhile are handled)."""
        self.sock.sendall(package(kind, payload))
        deadline = time.monotonic() + max(self.options.timeout_s, 0.5)
        while True:
            for k, body in self._receive(deadline):
                if k == kind:
                    return body
                self._other(k, body)

    def _receive(self, deadline: float | None) -> list[tuple[int, bytes]]:
        """The complete packages received by `deadline` (None: only those already here)."""
        while True:
            pkgs = split_packages(self.buf)
            if pkgs:
                return pkgs
            left = 0.0 if deadline is None else deadline - time.monotonic()
            if deadline is not None and left <= 0:
                raise DeviceIOError(f"ur-rtde: no package from the robot within {self.options.timeout_s:g} s")
            ready, _, _ = select.select([self.sock], [], [], max(0.0, left))
            if not ready:
                if deadline is None:
                    return []
                continue
            try:
                chunk = self.sock.recv(65536)
            except (ConnectionError, OSError) as exc:
                raise DeviceIOError(f"ur-rtde: connection lost ({exc})") from None
            if not chunk:
                raise DeviceIOError("ur-rtde: the robot closed the connection")
            self.buf += chunk

    def _other(self, kind: int, body: bytes) -> None:
        if kind == DATA_PACKAGE and body and body[0] == self.out_id:
            vals = self.out_fmt.unpack_from(body, 1)
            self.latest = self._named(vals)
            self._fresh = True
            self._t_latest = time.monotonic()
        elif kind == TEXT_MESSAGE:
            n = body[0]
            msg = body[1:1 + n].decode("utf-8", "replace")
            level = body[-1] if len(body) > n + 1 else 0
            if level >= 2:  # an error or fatal message from the controller
                raise DeviceIOError(f"ur-rtde: robot message: {msg}")

    def _named(self, vals) -> dict:
        it = iter(vals)
        out = {}
        for name, t in zip(self.out_names, self.out_types):
            width = {"VECTOR3D": 3, "VECTOR6D": 6, "VECTOR6INT32": 6, "VECTOR6UINT32": 6}.get(t, 1)
            out[name] = tuple(next(it) for _ in range(width)) if width > 1 else next(it)
        return out

    def _handshake(self) -> None:
        o = self.options
        accepted = self._request(REQUEST_PROTOCOL_VERSION, struct.pack(">H", PROTOCOL_VERSION))
        if not accepted or accepted[0] != 1:
            raise DeviceIOError(f"the robot does not accept RTDE protocol version {PROTOCOL_VERSION}")
        ver = self._request(GET_URCONTROL_VERSION)
        self.controller_version = struct.unpack_from(">IIII", ver) if len(ver) >= 16 else None
        self.out_names = [n.format(r=o.register_number) for n in OUTPUTS]
        reply = self._request(SETUP_OUTPUTS, struct.pack(">d", o.frequency_hz) + ",".join(self.out_names).encode())
        self.out_id, self.out_types = reply[0], reply[1:].decode().split(",")
        bad = [f"{n} ({t})" for n, t in zip(self.out_names, self.out_types) if t not in TYPE_FORMATS]
        if self.out_id == 0 or bad:
            raise DeviceIOError(f"output recipe refused: {', '.join(bad) or 'recipe id 0'}")
        self.out_fmt = recipe_format(self.out_types)
        self.in_names = [n.format(r=o.register_number) for n in INPUTS]
        reply = self._request(SETUP_INPUTS, ",".join(self.in_names).encode())
        self.in_id, in_types = reply[0], reply[1:].decode().split(",")
        bad = [f"{n} ({t})" for n, t in zip(self.in_names, in_types) if t not in TYPE_FORMATS]
        if self.in_id == 0 or bad:
            raise DeviceIOError(f"input recipe refused: {', '.join(bad) or 'recipe id 0'}"
                                + ("; another client or a fieldbus uses the register (option register_number)"
                                   if any("IN_USE" in b for b in bad) else ""))
        self.in_fmt = recipe_format(in_types)
        started = self._request(START)
        if not started or started[0] != 1:
            raise DeviceIOError("the robot refused to start the data stream")
        self._wait_fresh()
        self.p_open = self.latest["actual_TCP_pose"][:3]

    def _drain(self) -> None:
        """Handle every package already received (the newest data package wins)."""
        while True:
            pkgs = self._receive(None)
            if not pkgs:
                return
            for k, body in pkgs:
                self._other(k, body)

    def _wait_fresh(self) -> dict:
        """The newest output package: all that arrived, else wait up to timeout_s for one."""
        self._fresh = False
        self._drain()
        deadline = time.monotonic() + self.options.timeout_s
        while not self._fresh:
            for k, body in self._receive(deadline):
                self._other(k, body)
        return self.latest

    def _newest(self) -> dict:
        """For a control period: the newest output package without waiting for another (the robot
        sends at its own 500 Hz clock, not in step with the node's), unless the newest is older
        than timeout_s -- then wait up to timeout_s for one (a stalled server: DeviceIOError)."""
        self._drain()
        if time.monotonic() - self._t_latest > self.options.timeout_s:
            self._wait_fresh()
        return self.latest

    def _along(self, vec) -> float:
        a = self.axis
        return a[0] * vec[0] + a[1] * vec[1] + a[2] * vec[2]

    # --- the driver ----------------------------------------------------------------------------
    def read_device(self):
        s = self._newest()
        p = s["actual_TCP_pose"]
        x = self._along((p[0] - self.p_open[0], p[1] - self.p_open[1], p[2] - self.p_open[2]))
        return x, self._along(s["actual_TCP_speed"])

    def force_sensor(self, k):
        """The TCP force [N] along +axis the tool applies to its environment (calibrated sign and scale)."""
        if self.latest is None:
            return 0.0
        f = self.options.tcp_force_sign * self._along(self.latest["actual_TCP_force"])
        return self.cal.sign * f * self.cal.force_scale_N

    def write_device(self, force):
        self.heartbeat = (self.heartbeat + 1) % 2**31
        try:
            self.sock.sendall(package(DATA_PACKAGE, struct.pack(">B", self.in_id) + self.in_fmt.pack(force, self.heartbeat)))
        except OSError as exc:
            raise DeviceIOError(f"ur-rtde: cannot send the command ({exc})") from None
        self._sent_heartbeat = self.heartbeat

    def applied_device_force(self):
        """What the robot's program applies now: its output register once it has consumed the last
        command (its heartbeat echoed), 0 if the program is not running."""
        s = self._wait_fresh()
        deadline = time.monotonic() + self.options.timeout_s
        while self._sent_heartbeat is not None and s[f"output_int_register_{self.options.register_number}"] != self._sent_heartbeat:
            if time.monotonic() > deadline:
                raise DeviceIOError("ur-rtde: the robot's program does not echo the heartbeat (is it running?)")
            s = self._wait_fresh()
        if s["runtime_state"] != RUNTIME_PLAYING:
            return 0.0
        return s[f"output_double_register_{self.options.register_number}"]

    def log_values(self):
        return self._last_read + (getattr(self, "_written", math.nan), self.force_sensor(0))

    def close(self):
        if self.sock.fileno() < 0:
            return
        try:
            self.write_force(0.0)
            self._request(PAUSE)
        except (DeviceIOError, OSError):
            pass
        finally:
            self.sock.close()
