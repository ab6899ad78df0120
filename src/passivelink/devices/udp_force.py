"""`udp-force`: a networked force-command device on UDP (a haptic device or robot axis server).

The wire protocol is passivelink's own, documented here and in docs/devices.md (it is not a
vendor's): one datagram per message, little-endian,

    header   4s magic b"PLF1" | u8 type | 3 pad bytes | u32 sequence number
    POLL (1)      header                          host -> device: report your state
    CMD (2)       header | f64 force [N]          host -> device: apply this force (feeds the watchdog)
    CMD_ZERO (3)  header                          host -> device: zero force and disarm (close)
    STATE (4)     header | f64 x [m] | f64 v [m/s] | f64 applied force [N]   device -> host, the reply
                                                  to every POLL, CMD and CMD_ZERO, same sequence number

The device answers each datagram with its STATE; a device that gets no CMD for its watchdog time
stops applying force, and re-arms on the next CMD. Per period the driver sends POLL and waits for
the STATE of that sequence number (read), then CMD (command; the reply is drained at the next
read). Units are SI on the wire; the calibration still applies.
"""

from __future__ import annotations

import math
import socket
import struct
import time
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from ..plants.base import PlantConfigError
from .base import Driver

MAGIC = b"PLF1"
POLL, CMD, CMD_ZERO, STATE = 1, 2, 3, 4
_HEADER = struct.Struct("<4sB3xI")
_BODY = {POLL: struct.Struct("<"), CMD: struct.Struct("<d"), CMD_ZERO: struct.Struct("<"), STATE: struct.Struct("<ddd")}


def encode(kind: int, seq: int, *values: float) -> bytes:
    return _HEADER.pack(MAGIC, kind, seq & 0xFFFFFFFF) + _BODY[kind].pack(*values)


def decode(data: bytes):
    """(type, seq, *values), or None for a datagram that is not a well-formed message."""
    if len(data) < _HEADER.size:
        return None
    magic, kind, seq = _HEADER.unpack_from(data)
    body = _BODY.get(kind)
    if magic != MAGIC or body is None or len(data) != _HEADER.size + body.size:
        return None
    return (kind, seq, *body.unpack_from(data, _HEADER.size))


class DeviceIOError(RuntimeError):
    """The device did not answer within the timeout."""


class UdpForceOptions(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    host: str = "127.0.0.1"
    port: Annotated[int, Field(gt=0, lt=65536)]
    timeout_s: Annotated[float, Field(gt=0, le=5)] = 0.05
    watchdog_s: Annotated[float, Field(gt=0, le=10)] = 0.1  # the device's watchdog (declared, not set)


class UdpForceDriver(Driver):
    Options = UdpForceOptions

    def __init__(self, options, calibration, force_limit_N=math.inf):
        super().__init__(options, calibration, force_limit_N)
        self.watchdog_s = options.watchdog_s
        try:
            self.addr = socket.getaddrinfo(options.host, options.port, socket.AF_INET, socket.SOCK_DGRAM)[0][4]
        except OSError as exc:
            raise PlantConfigError(f"devices.options.host {options.host!r}: cannot resolve ({exc})") from None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(self.addr)
        self.seq = 0
        self._state = None
        try:
            self._poll()
        except DeviceIOError:
            self.sock.close()
            raise PlantConfigError(f"devices.options.port {options.port}: no udp-force device answers at "
                                   f"{options.host}:{options.port} within {options.timeout_s:g} s") from None

    def _poll(self):
        self.seq += 1
        want = self.seq
        self.sock.send(encode(POLL, want))
        deadline = time.monotonic() + self.options.timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise DeviceIOError(f"udp-force: no STATE reply within {self.options.timeout_s:g} s")
            self.sock.settimeout(left)
            try:
                data = self.sock.recv(2048)
            except socket.timeout:
                continue
            except ConnectionRefusedError:
                raise DeviceIOError("udp-force: the device's port is closed (connection refused)") from None
            msg = decode(data)
            if msg is not None and msg[0] == STATE and msg[1] == want:  # older replies are drained
                self._state = msg[2:]
                return self._state

    def read_device(self):
        x, v, _ = self._poll()
        return x, v

    def write_device(self, force):
        self.seq += 1
        try:
            self.sock.send(encode(CMD, self.seq, force))
        except ConnectionRefusedError:
            raise DeviceIOError("udp-force: the device's port is closed (connection refused)") from None

    def applied_device_force(self):
        return self._poll()[2]

    def close(self):
        if self.sock.fileno() < 0:
            return
        try:
            self.seq += 1
            self.sock.send(encode(CMD_ZERO, self.seq))
        except OSError:
            pass
        finally:
            self.sock.close()
