"""The ur-rtde adapter (devices/ur_rtde.py) against the faithful fake of a UR controller's RTDE server
and of the URScript program that renders its force (devices/ur_rtde_fake.py), on loopback TCP: it
conforms, speaks the protocol's bytes, projects on its axis, refuses what a robot refuses, and a
stalled or dead server is a device error while the program's own watchdog ends the force."""

import json
import socket
import struct
import subprocess
import sys
import time

import numpy as np
import pytest

from passivelink.devices import make_driver
from passivelink.devices.conformance import run_suite
from passivelink.devices.ur_rtde import (DATA_PACKAGE, GET_URCONTROL_VERSION, REQUEST_PROTOCOL_VERSION, SETUP_INPUTS,
                                         SETUP_OUTPUTS, START, DeviceIOError, package, split_packages)
from passivelink.devices.ur_rtde_fake import UrRtdeFake
from passivelink.plants.base import PlantConfigError

LIMIT, PUSH = 1.0, 0.2


@pytest.fixture
def fake():
    f = UrRtdeFake()
    yield f
    f.close()


def opts(fake, **kw):
    return {"host": fake.address[0], "port": fake.address[1], **kw}


def test_ur_rtde_conforms_against_the_fake_and_leaves_it_at_zero_force(fake):
    checks = run_suite(lambda: make_driver("ur-rtde", opts(fake), force_limit_N=LIMIT), LIMIT, PUSH)
    assert all(c.status == "pass" for c in checks), [(c.name, c.detail) for c in checks]
    assert fake.applied_N == 0.0 and fake.input_packages > 100  # it really spoke RTDE (an input package per command)
    sign = next(c for c in checks if c.name == "sign")
    assert sign.values["rise_m"] > 0 and sign.values["fall_m"] < 0


def test_the_packages_are_rtde_bytes(fake):
    """The header is big-endian uint16 size (header included) + uint8 type; a raw client does the
    handshake with the fake as with a controller."""
    assert package(REQUEST_PROTOCOL_VERSION, struct.pack(">H", 2)) == b"\x00\x05V\x00\x02"
    s = socket.create_connection(fake.address, timeout=2)
    buf = bytearray()

    def ask(kind, payload=b""):
        s.sendall(package(kind, payload))
        while True:
            for k, body in split_packages(buf):
                if k == kind:
                    return body
            buf.extend(s.recv(4096))

    try:
        assert ask(REQUEST_PROTOCOL_VERSION, struct.pack(">H", 2)) == b"\x01"
        assert len(ask(GET_URCONTROL_VERSION)) == 16  # uint32 major, minor, bugfix, build
        reply = ask(SETUP_OUTPUTS, struct.pack(">d", 125.0) + b"timestamp,actual_TCP_pose,no_such_variable")
        assert reply[0] == 0 and reply[1:] == b"DOUBLE,VECTOR6D,NOT_FOUND"
        reply = ask(SETUP_OUTPUTS, struct.pack(">d", 125.0) + b"timestamp,actual_TCP_pose")
        assert reply[0] != 0 and reply[1:] == b"DOUBLE,VECTOR6D"
        assert ask(SETUP_INPUTS, b"input_double_register_24")[1:] == b"DOUBLE"
        assert ask(START) == b"\x01"
        t0 = time.monotonic()
        stamps = []
        while len(stamps) < 10:
            body = ask(DATA_PACKAGE)
            assert len(body) == 1 + 8 + 48  # recipe id, DOUBLE, VECTOR6D
            stamps.append(struct.unpack_from(">d", body, 1)[0])
        # 125 Hz: the controller's 500 Hz clock, every 4th tick (timestamps in 8 ms steps)
        assert np.median(np.diff(stamps)) == pytest.approx(0.008, abs=1e-3) and time.monotonic() - t0 < 2
    finally:
        s.close()


def test_position_velocity_and_tcp_force_are_projected_on_the_axis():
    fake = UrRtdeFake(axis=(0.0, 1.0, 0.0))
    try:
        dev = make_driver("ur-rtde", opts(fake, axis=[0.0, 1.0, 0.0]), force_limit_N=LIMIT)
        for k in range(50):
            dev.read(k)
            dev.command(k, 0.3, 0.0, 0.0)
            time.sleep(0.002)
        x, v = dev.read(50)
        pose = dev.latest["actual_TCP_pose"]
        assert x > 0 and v > 0 and pose[1] - fake.pose0[1] == pytest.approx(x, rel=1e-12)
        assert pose[0] == fake.pose0[0] and pose[2] == fake.pose0[2]
        # the tool pressed toward +y: the environment pushes it back (-y): f_e = +3 N
        fake.external_force_N = -3.0
        time.sleep(0.02)
        dev.read(51)
        assert dev.force_sensor(51) == pytest.approx(3.0)
        assert dev.log_values()[3] == pytest.approx(3.0)  # column f_tcp
        dev.close()
    finally:
        fake.close()


def test_a_register_in_use_and_a_missing_server_are_one_line_errors(fake):
    first = make_driver("ur-rtde", opts(fake), force_limit_N=LIMIT)
    try:
        with pytest.raises(PlantConfigError) as exc:
            make_driver("ur-rtde", opts(fake), force_limit_N=LIMIT)
        msg = str(exc.value)
        assert msg.startswith("devices.slave.options.host") and "IN_USE" in msg and "register_number" in msg
        assert "\n" not in msg
        make_driver("ur-rtde", opts(fake, register_number=25), force_limit_N=LIMIT).close()  # another register: fine
    finally:
        first.close()
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(PlantConfigError, match=r"^devices.slave.options.host '127.0.0.1': no RTDE server at"):
        make_driver("ur-rtde", {"host": "127.0.0.1", "port": port})


@pytest.mark.parametrize("options, message", [
    ({"frequency_hz": 1000}, "devices.slave.options.frequency_hz: Input should be less than or equal to 500"),
    ({"axis": [0, 0, 0]}, "devices.slave.options.axis: Value error, must be a direction"),
    ({"tcp_force_sign": 0}, "devices.slave.options.tcp_force_sign: Value error, must be +1 or -1"),
    ({"register_number": 48}, "devices.slave.options.register_number: Input should be less than or equal to 47"),
    ({"registers": 24}, "devices.slave.options.registers: Extra inputs are not permitted"),
])
def test_bad_options_are_one_line_errors(options, message):
    with pytest.raises(PlantConfigError) as exc:
        make_driver("ur-rtde", {"host": "127.0.0.1", **options})
    assert str(exc.value).startswith(message) and "\n" not in str(exc.value)


def test_a_node_period_below_the_robot_rate_is_refused():
    with pytest.raises(PlantConfigError, match=r"^simulation.dt_s 0.001: devices.slave 'ur-rtde'.driver needs a control period >= 0.002 s"):
        make_driver("ur-rtde", {"host": "127.0.0.1"}, period_s=0.001)


def test_a_stalled_server_is_a_device_error_and_the_program_watchdog_ends_the_force(fake):
    dev = make_driver("ur-rtde", opts(fake, watchdog_s=0.05, timeout_s=0.05), force_limit_N=LIMIT)
    dev.read(0)
    dev.command(0, 0.5, 0.0, 0.0)
    assert dev.applied_force() == pytest.approx(0.5)
    fake.stall()
    time.sleep(0.06)  # the newest package is now older than timeout_s
    with pytest.raises(DeviceIOError, match="no package from the robot within 0.05 s"):
        dev.read(1)
    deadline = time.monotonic() + 1.0
    while fake.applied_N != 0.0 and time.monotonic() < deadline:
        time.sleep(0.005)
    assert fake.applied_N == 0.0  # no heartbeat reached the program: it zeroed the force itself
    dev.close()  # closing a driver whose server hangs does not raise


def test_a_dead_server_is_a_device_error(fake):
    dev = make_driver("ur-rtde", opts(fake), force_limit_N=LIMIT)
    dev.read(0)
    fake.kill()
    time.sleep(0.1)
    with pytest.raises(DeviceIOError, match="closed the connection|connection lost|no package"):
        for k in range(1, 100):
            dev.read(k)
            dev.command(k, 0.1, 0.0, 0.0)
            time.sleep(0.002)
    dev.close()


def test_cli_device_check_against_the_fake_conforms_and_bad_options_exit_2():
    r = subprocess.run([sys.executable, "-m", "passivelink", "device", "check", "ur-rtde", "--fake", "--json"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads(r.stdout)
    assert rep["passed"] and {c["name"] for c in rep["checks"]} >= {"sign", "watchdog", "close", "clamping"}
    r = subprocess.run([sys.executable, "-m", "passivelink", "device", "check", "ur-rtde", "--fake",
                        "--option", "axis=[0, 0, 0]"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [r.stderr.strip()], r.stderr
    assert r.stderr.startswith("error: --option.axis: Value error, must be a direction")


@pytest.mark.live
def test_a_slave_node_at_500_hz_drives_the_arm_over_rtde_and_stops_safely_when_the_server_dies(tmp_path):
    from passivelink.live.keys import write_key_file
    from passivelink.trace.trace import read_trace

    fake = UrRtdeFake(watchdog_s=0.1)
    try:
        key = write_key_file(tmp_path / "key")
        base = [sys.executable, "-m", "passivelink", "node", "slave", "free-motion", "--listen", "127.0.0.1:0",
                "--peer", "127.0.0.1:9", "--key-file", str(key), "--set", "simulation.dt_s=0.002",
                "--set", "devices.slave.driver=ur-rtde", "--set", "devices.slave.options.host=127.0.0.1",
                "--set", f"devices.slave.options.port={fake.address[1]}"]
        r = subprocess.run(base + ["--duration", "0.5", "--out", str(tmp_path / "ok")], capture_output=True,
                           text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        tr = read_trace(tmp_path / "ok" / "slave.parquet")
        ran = tr["ran"] == 1
        assert "f_cmd" in tr.columns and "f_tcp" in tr.columns
        np.testing.assert_array_equal(tr["f_cmd"][ran], tr["f_act"][ran])
        assert np.all(np.isfinite(tr["x_s"][ran]))
        assert fake.applied_N == 0.0  # closed: zero force, stream paused
        # a node below the robot's 2 ms: refused before it starts, one line
        r = subprocess.run(base[:-6] + ["--set", "simulation.dt_s=0.001"] + base[-6:] + ["--duration", "0.5", "--out", str(tmp_path / "fast")],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and "needs a control period >= 0.002 s" in r.stderr, r.stderr
        assert not (tmp_path / "fast").exists()
        # the server dies mid-run: device error, the trace up to there is kept
        sent = fake.input_packages
        proc = subprocess.Popen(base + ["--duration", "30.0", "--out", str(tmp_path / "dead")],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 60
        while fake.input_packages < sent + 250 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.01)  # the node has commanded the robot in 250 periods (0.5 s at 500 Hz)
        fake.kill()
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 1, err
        rep = json.loads((tmp_path / "dead" / "slave-timing.json").read_text())
        assert rep["stopped_by"] == "device-error"
        assert read_trace(tmp_path / "dead" / "slave.parquet").array.shape[0] >= 250
    finally:
        fake.close()
