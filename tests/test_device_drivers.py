"""Hardware device drivers (devices/): the shipped adapters conform against faithful fakes of their
wire protocols (a pseudo-terminal with pyserial; loopback UDP), the conformance suite catches
each kind of broken driver, drivers load through entry points, bad options are one-line errors."""

import math
import subprocess
import sys
import time

import pytest

from passivelink.devices import driver_names, load_driver, make_driver
from passivelink.devices.conformance import run_suite
from passivelink.devices.fakes import OdriveAsciiFake, UdpForceFake
from passivelink.devices.sim_force import SimForceDriver
from passivelink.plants.base import PlantConfigError
from passivelink.scenario.config import Calibration

ODRIVE_CAL = Calibration(position_scale_m=0.01, force_scale_N=2 * math.pi / 0.01)  # the fake's 10 mm/turn capstan
LIMIT, PUSH = 1.0, 0.2


def statuses(checks):
    return {c.name: c.status for c in checks}


def test_sim_force_conforms():
    checks = run_suite(lambda: make_driver("sim-force", {}, force_limit_N=LIMIT), LIMIT, PUSH)
    assert statuses(checks) == dict.fromkeys(["columns", "sign", "clamping", "coast", "close", "watchdog", "latency"], "pass")


def test_odrive_ascii_conforms_against_the_pty_fake_and_leaves_it_at_zero_torque():
    pytest.importorskip("serial", reason="the serial adapter needs pyserial: pip install 'passivelink[hardware]'")
    fake = OdriveAsciiFake()
    try:
        checks = run_suite(lambda: make_driver("odrive-ascii", {"port": fake.path}, ODRIVE_CAL, LIMIT), LIMIT, PUSH)
        assert all(c.status == "pass" for c in checks), [(c.name, c.detail) for c in checks]
        assert fake.applied_force_N() == 0.0 and fake.props["axis0.current_state"] == 1.0  # closed: idle
        assert fake.lines > 400  # it really spoke the protocol (read + command per period)
        sign = next(c for c in checks if c.name == "sign")
        assert sign.values["rise_m"] > 0 and sign.values["fall_m"] < 0
    finally:
        fake.close()


def test_odrive_board_watchdog_disarms_the_axis_when_the_host_stalls():
    pytest.importorskip("serial", reason="needs pyserial")
    fake = OdriveAsciiFake()
    try:
        dev = make_driver("odrive-ascii", {"port": fake.path, "watchdog_s": 0.05}, ODRIVE_CAL, LIMIT)
        dev.read(0)
        dev.command(0, 0.5, 0.0, 0.0)
        assert dev.applied_force() == pytest.approx(0.5)  # a round trip: the board has the command
        assert fake.applied_force_N() == pytest.approx(0.5)
        time.sleep(0.15)  # the host stalls for 3x the board's watchdog
        assert fake.applied_force_N() == 0.0 and fake.props["axis0.error"] != 0.0
        dev.close()
    finally:
        fake.close()


def test_udp_force_conforms_against_the_loopback_fake():
    fake = UdpForceFake()
    try:
        opts = {"host": fake.address[0], "port": fake.address[1]}
        checks = run_suite(lambda: make_driver("udp-force", opts, force_limit_N=LIMIT), LIMIT, PUSH)
        assert all(c.status == "pass" for c in checks), [(c.name, c.detail) for c in checks]
        assert fake.stage.applied() == 0.0 and fake.datagrams > 400
    finally:
        fake.close()


def test_udp_force_without_a_device_is_a_one_line_error():
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    with pytest.raises(PlantConfigError, match=r"^devices.slave.options.port \d+: no udp-force device answers"):
        make_driver("udp-force", {"port": port, "timeout_s": 0.05})


# --- the suite fails broken drivers -------------------------------------------------------------
class Reversed(SimForceDriver):
    """Pushes the wrong way: the device's + is the scenario's - and the calibration says +1."""

    def write_device(self, force):
        super().write_device(-force)


class MillimetresPerSecond(SimForceDriver):
    def read_device(self):
        x, v = super().read_device()
        return x, v * 1000.0


class NoClamp(SimForceDriver):
    def command(self, k, f0, c, k_):
        x, v = self._last_read
        f = f0 - c * v - k_ * x
        self.write_force(f)
        self._last_force = f
        return f


class KeepsPushingOnClose(SimForceDriver):
    def close(self):
        pass


class NoWatchdog(SimForceDriver):
    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.watchdog_s = None


class Raises(SimForceDriver):
    def read_device(self):
        raise OSError("USB cable pulled")


@pytest.mark.parametrize("cls, failing", [
    (Reversed, {"sign"}),
    (MillimetresPerSecond, {"sign"}),
    (NoClamp, {"clamping"}),
    (KeepsPushingOnClose, {"close"}),
    (NoWatchdog, {"watchdog"}),
    (Raises, {"columns", "sign", "clamping", "coast", "close", "watchdog", "latency"}),
])
def test_the_suite_fails_a_broken_driver_on_the_right_check(cls, failing):
    opts = cls.Options()
    checks = run_suite(lambda: cls(opts, Calibration(), LIMIT), LIMIT, PUSH)
    assert {c.name for c in checks if c.status == "fail"} == failing, [(c.name, c.detail) for c in checks]


def test_calibration_maps_device_units_to_si_with_sign_scale_offset():
    dev = make_driver("sim-force", {}, Calibration(sign=-1, position_scale_m=0.002, position_offset_m=0.1,
                                                   force_scale_N=4.0), force_limit_N=10.0)
    dev.stage.x, dev.stage.v = 3.0, 5.0  # device units
    x, v = dev.read(0)
    assert x == pytest.approx(-1 * 0.002 * 3.0 + 0.1, abs=1e-6) and v == pytest.approx(-0.002 * 5.0, rel=1e-2)
    dev.command(0, 2.0, 0.0, 0.0)
    assert dev.stage.force == pytest.approx(-2.0 / 4.0)  # device force units
    assert dev.applied_force() == pytest.approx(2.0)


# --- registry and options ------------------------------------------------------------------------
def test_a_lab_driver_loads_through_an_entry_point(tmp_path, monkeypatch):
    """A separate package registers `passivelink.devices` entry points (its dist-info on sys.path)."""
    pkg = tmp_path / "labdrivers.py"
    pkg.write_text("from passivelink.devices.sim_force import SimForceDriver\n"
                   "class LabArm(SimForceDriver):\n    pass\n")
    dist = tmp_path / "labdrivers-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: labdrivers\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[passivelink.devices]\nlab-arm = labdrivers:LabArm\n"
                                           "lab-broken = labdrivers:Missing\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert {"lab-arm", "lab-broken", "sim-force", "odrive-ascii", "udp-force"} <= set(driver_names())
    assert load_driver("lab-arm").__name__ == "LabArm"
    checks = run_suite(lambda: make_driver("lab-arm", {}, force_limit_N=LIMIT), LIMIT, PUSH)
    assert all(c.status == "pass" for c in checks)
    with pytest.raises(PlantConfigError, match="^driver 'lab-broken': its entry point 'labdrivers:Missing' cannot be loaded"):
        load_driver("lab-broken")


@pytest.mark.parametrize("name, options, message", [
    ("no-such", {}, r"^devices.slave.driver 'no-such': no such driver \(registered: "),
    ("sim-force", {"mass": 1}, r"^devices.slave.options.mass: Extra inputs are not permitted"),
    ("sim-force", {"mass_kg": -1}, r"^devices.slave.options.mass_kg: Input should be greater than 0"),
    ("udp-force", {}, r"^devices.slave.options.port: Field required"),
])
def test_bad_driver_names_and_options_are_one_line_errors(name, options, message):
    with pytest.raises(PlantConfigError, match=message) as exc:
        make_driver(name, options)
    assert "\n" not in str(exc.value)


def _cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "passivelink", *args], capture_output=True, text=True, timeout=timeout)


def test_cli_device_check_against_the_fake_conforms_and_bad_options_exit_2():
    r = _cli("device", "check", "udp-force", "--fake", "--json")
    assert r.returncode == 0, r.stderr
    import json

    out = json.loads(r.stdout)
    assert out["passed"] and [c["name"] for c in out["checks"]] == ["columns", "sign", "clamping", "coast", "close", "watchdog", "latency"]
    bad = _cli("device", "check", "udp-force", "--fake", "--option", "timeout_s=-1")
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0 and "timeout_s" in bad.stderr, bad.stderr
    assert _cli("device", "check", "nope").returncode == 2


def test_cli_device_check_exits_1_when_a_check_fails(tmp_path, monkeypatch):
    (tmp_path / "labbad.py").write_text("from passivelink.devices.sim_force import SimForceDriver\n"
                                       "class Reversed(SimForceDriver):\n"
                                       "    def write_device(self, force):\n        super().write_device(-force)\n")
    dist = tmp_path / "labbad-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: labbad\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[passivelink.devices]\nreversed = labbad:Reversed\n")
    env_path = f"{tmp_path}:{sys.path[0]}"
    import os

    env = {**os.environ, "PYTHONPATH": f"{tmp_path}:{os.environ.get('PYTHONPATH', '')}"}
    r = subprocess.run([sys.executable, "-m", "passivelink", "device", "check", "reversed"], capture_output=True,
                       text=True, timeout=120, env=env)
    assert r.returncode == 1 and "FAIL  sign" in r.stdout, (r.stdout, r.stderr, env_path)
