"""Faithful fakes of the shipped adapters' devices, for CI and for trying a driver without hardware.

- `OdriveAsciiFake`: an ODrive board on a pseudo-terminal (os.openpty), speaking the ASCII subset of
  devices/odrive_ascii.py over a simulated linear stage (devices/stage.py) driven through a capstan
  (pitch_m per turn): the driver opens the pty's path with pyserial like a /dev/ttyACM device.
- `UdpForceFake`: the device of devices/udp_force.py on a loopback UDP socket.

Each runs its server in a daemon thread; `close()` stops it.
"""

from __future__ import annotations

import math
import os
import select
import socket
import threading
import tty

from .stage import Stage
from .udp_force import CMD, CMD_ZERO, STATE, decode, encode

_NEWLINE = b"\n"


class OdriveAsciiFake:
    """An ODrive axis behind the ASCII protocol on a pty (see devices/odrive_ascii.py).

    The stage is in SI; the board speaks turns and N m: x = pitch_m * turns, F = torque 2 pi / pitch_m.
    """

    def __init__(self, pitch_m: float = 0.01, mass_kg: float = 0.05, viscosity_Ns_per_m: float = 2.0,
                 torque_limit_Nm: float = math.inf):
        self.pitch = pitch_m
        self.stage = Stage(mass_kg, viscosity_Ns_per_m, watchdog_s=None)
        self.props = {"axis0.current_state": 1.0, "axis0.requested_state": 1.0, "axis0.error": 0.0,
                      "axis0.controller.config.control_mode": 3.0, "axis0.controller.input_torque": 0.0,
                      "axis0.config.enable_watchdog": 0.0, "axis0.config.watchdog_timeout": 0.0,
                      "axis0.motor.config.torque_lim": torque_limit_Nm, "vbus_voltage": 24.0}
        self.lines = 0
        self.master, slave = os.openpty()
        tty.setraw(slave)
        self.path = os.ttyname(slave)
        self._slave = slave  # kept open: the pty lives as long as the fake
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="odrive-fake", daemon=True)
        self._thread.start()

    @property
    def force_per_torque(self) -> float:
        return 2.0 * math.pi / self.pitch

    def _torque_now(self) -> float:
        if self.stage.watchdog_tripped and self.props["axis0.current_state"] == 8.0:
            self.props["axis0.current_state"] = 1.0  # WATCHDOG_TIMER_EXPIRED: the axis disarms
            self.props["axis0.error"] = float(0x800)
        return self.stage.applied() / self.force_per_torque

    def _handle(self, line: str) -> str | None:
        self.lines += 1
        words = line.split()
        if not words:
            return None
        cmd, args = words[0], words[1:]
        if cmd == "f" and args == ["0"]:
            x, v = self.stage.state()
            return f"{x / self.pitch:.9g} {v / self.pitch:.9g}"
        if cmd == "c" and len(args) == 2 and args[0] == "0":
            try:
                torque = float(args[1])
            except ValueError:
                return "invalid command format"
            lim = self.props["axis0.motor.config.torque_lim"]
            torque = max(-lim, min(lim, torque))
            self.props["axis0.controller.input_torque"] = torque
            if self.props["axis0.current_state"] == 8.0 and self.props["axis0.controller.config.control_mode"] == 1.0:
                self.stage.command(torque * self.force_per_torque)
            else:
                self.stage.feed()
            return None
        if cmd == "u" and args == ["0"]:
            self.stage.feed()
            return None
        if cmd == "sc":
            self.props["axis0.error"] = 0.0
            return None
        if cmd == "r" and len(args) == 1:
            self._torque_now()
            if args[0] not in self.props:
                return "invalid property"
            return f"{self.props[args[0]]:.9g}"
        if cmd == "w" and len(args) == 2:
            name = args[0]
            if name not in self.props:
                return "invalid property"
            try:
                value = float(args[1])
            except ValueError:
                return "invalid value"
            self.props[name] = value
            if name == "axis0.config.watchdog_timeout" or name == "axis0.config.enable_watchdog":
                on = self.props["axis0.config.enable_watchdog"] > 0.0
                self.stage.watchdog_s = self.props["axis0.config.watchdog_timeout"] if on else None
            if name == "axis0.requested_state":
                if value == 8.0 and self.props["axis0.error"] == 0.0:
                    self.props["axis0.current_state"] = 8.0
                    self.stage.arm(True)
                    self.stage.command(self.props["axis0.controller.input_torque"] * self.force_per_torque)
                elif value == 1.0:
                    self.props["axis0.current_state"] = 1.0
                    self.stage.arm(False)
            return None
        return "unknown command"

    def _serve(self) -> None:
        buf = b""
        while not self._stop.is_set():
            ready, _, _ = select.select([self.master], [], [], 0.02)
            if not ready:
                self._torque_now()  # the watchdog acts whether or not the host talks
                continue
            try:
                data = os.read(self.master, 4096)
            except OSError:
                return
            buf += data
            while _NEWLINE in buf:
                raw, buf = buf.split(_NEWLINE, 1)
                reply = self._handle(raw.decode("ascii", "replace").split(";")[0].strip())
                if reply is not None:
                    os.write(self.master, reply.encode("ascii") + _NEWLINE)

    def applied_force_N(self) -> float:
        """What the stage has applied on it now (the truth, for tests)."""
        self._torque_now()
        return self.stage.applied()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass


class UdpForceFake:
    """The udp-force device (devices/udp_force.py) on a loopback UDP port, over a simulated stage."""

    def __init__(self, mass_kg: float = 0.05, viscosity_Ns_per_m: float = 2.0, watchdog_s: float = 0.1,
                 host: str = "127.0.0.1", port: int = 0, stall_after: int | None = None):
        """stall_after: after this many datagrams the device stalls (reads and ignores everything,
        answers nothing) -- a hung device, for the tests of a node's safe stop."""
        self.stall_after = stall_after
        self.stage = Stage(mass_kg, viscosity_Ns_per_m, watchdog_s=watchdog_s)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.settimeout(0.02)
        self.address = self.sock.getsockname()
        self.datagrams = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="udp-force-fake", daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                data, peer = self.sock.recvfrom(2048)
            except socket.timeout:
                continue
            except OSError:
                return
            msg = decode(data)
            if msg is None:
                continue  # malformed: a real device ignores it too
            if self.stall_after is not None and self.datagrams >= self.stall_after:
                continue  # hung: its own watchdog still stops the force (Stage)
            self.datagrams += 1
            kind, seq = msg[:2]
            if kind == CMD:
                force = msg[2]
                if not self.stage.enabled:
                    self.stage.arm(True)  # a fresh command re-arms the device (after a watchdog stop or a close)
                self.stage.command(force)
            elif kind == CMD_ZERO:
                self.stage.command(0.0)
                self.stage.arm(False)
            x, v = self.stage.state()
            reply = encode(STATE, seq, x, v, self.stage.applied())
            try:
                self.sock.sendto(reply, peer)
            except OSError:
                pass

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.sock.close()
