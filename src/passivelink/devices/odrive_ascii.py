"""`odrive-ascii`: an ODrive motor controller (USB-CDC or UART) in torque control, ASCII protocol.

The protocol is ODrive's public ASCII protocol (docs.odriverobotics.com, "ASCII Protocol"), one
command per line, the subset this driver uses:

    f <axis>                -> "<pos> <vel>\\n"   encoder estimates [turns], [turns/s]
    c <axis> <torque>       torque setpoint [N m] (no reply); feeds the axis watchdog
    u <axis>                feed the axis watchdog (no reply)
    r <property>            -> "<value>\\n"
    w <property> <value>    write a property (no reply)
    sc                      clear errors (sent on open: an earlier watchdog expiry leaves one)

and the properties axis<a>.current_state / requested_state (1 idle, 8 closed-loop control),
axis<a>.controller.config.control_mode (1 torque control), axis<a>.controller.input_torque,
axis<a>.config.enable_watchdog, axis<a>.config.watchdog_timeout [s], axis<a>.error.

On open the driver sets the watchdog, torque control and closed-loop control and checks that the
axis entered it; each period it sends `f` and reads the reply (read) and sends `c` (command); on
close it sends `c <axis> 0` and requests idle. Units: the board's position in turns and torque in
N m; the scenario's calibration (devices.<side>.calibration) maps them to metres and newtons, e.g.
for a capstan of radius r: position_scale_m = 2 pi r, force_scale_N = 1 / r.

`OdriveAsciiFake` (devices/fakes.py) speaks the same subset on a pseudo-terminal, over a simulated
stage, for CI and for trying the driver without a board.
"""

from __future__ import annotations

import math
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from ..plants.base import PlantConfigError
from .base import Driver

CLOSED_LOOP = 8
IDLE = 1
TORQUE_CONTROL = 1


class DeviceIOError(RuntimeError):
    """The device did not answer as its protocol says (a timeout or a malformed reply)."""


class OdriveAsciiOptions(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    port: str  # serial device (/dev/ttyACM0) or a pyserial URL
    baudrate: Annotated[int, Field(gt=0)] = 115200
    axis: Annotated[int, Field(ge=0, le=1)] = 0
    timeout_s: Annotated[float, Field(gt=0, le=5)] = 0.05  # a reply later than this is a device error
    watchdog_s: Annotated[float, Field(gt=0, le=10)] = 0.1  # the board's watchdog_timeout


class OdriveAsciiDriver(Driver):
    Options = OdriveAsciiOptions

    def __init__(self, options, calibration, force_limit_N=math.inf):
        super().__init__(options, calibration, force_limit_N)
        try:
            import serial  # lazy: optional extra passivelink[hardware] (pyserial)
        except ImportError:
            raise PlantConfigError("driver 'odrive-ascii' needs pyserial: pip install 'passivelink[hardware]'") from None
        self.watchdog_s = options.watchdog_s
        a = self.a = options.axis
        try:
            self.port = serial.serial_for_url(options.port, baudrate=options.baudrate, timeout=options.timeout_s)
        except (serial.SerialException, ValueError, OSError) as exc:
            raise PlantConfigError(f"devices.options.port {options.port!r}: cannot open ({exc})") from None
        self.port.reset_input_buffer()
        self._send("sc")  # clear errors (a watchdog expiry of an earlier run leaves one)
        self._send(f"w axis{a}.config.watchdog_timeout {options.watchdog_s}")
        self._send(f"w axis{a}.config.enable_watchdog 1")
        self._send(f"w axis{a}.controller.config.control_mode {TORQUE_CONTROL}")
        self._send(f"c {a} 0")
        self._send(f"w axis{a}.requested_state {CLOSED_LOOP}")
        state = int(float(self._query(f"r axis{a}.current_state")))
        if state != CLOSED_LOOP:
            err = self._query(f"r axis{a}.error")
            self.port.close()
            raise PlantConfigError(f"devices.options.port {options.port!r}: axis {a} did not enter closed-loop "
                                   f"control (state {state}, error {err})")

    def _send(self, line: str) -> None:
        self.port.write((line + "\n").encode("ascii"))

    def _query(self, line: str) -> str:
        self._send(line)
        reply = self.port.readline()
        if not reply.endswith(b"\n"):
            raise DeviceIOError(f"odrive-ascii: no reply to {line.split()[0]!r} within {self.options.timeout_s:g} s")
        return reply.decode("ascii", "replace").strip()

    def read_device(self):
        reply = self._query(f"f {self.a}")
        try:
            pos, vel = (float(s) for s in reply.split())
        except ValueError:
            raise DeviceIOError(f"odrive-ascii: malformed feedback {reply!r}") from None
        return pos, vel

    def write_device(self, torque):
        self._send(f"c {self.a} {torque:.9g}")

    def applied_device_force(self):
        if int(float(self._query(f"r axis{self.a}.current_state"))) != CLOSED_LOOP:
            return 0.0  # idle: the motor is not driven
        return float(self._query(f"r axis{self.a}.controller.input_torque"))

    def close(self):
        if not self.port.is_open:
            return
        try:
            self._send(f"c {self.a} 0")
            self._send(f"w axis{self.a}.requested_state {IDLE}")
            self._query(f"r axis{self.a}.current_state")  # a round trip: the board has both commands
        finally:
            self.port.close()
