"""Nodes on device drivers: the scenario's devices section picks the driver, a fake-hardware slave
writes the trace's columns, a driver that raises mid-run is a safe stop that keeps the trace, and
`node --dry-run` runs the node code in lockstep against the simulated plants (no sockets)."""

import json
import os
import subprocess
import time
import sys

import numpy as np
import pytest

from passivelink.controllers import get_controller
from passivelink.devices.fakes import UdpForceFake
from passivelink.live.keys import write_key_file
from passivelink.trace.trace import read_trace

RAISING = '''
from passivelink.devices.sim_force import SimForceDriver


class FailsAt(SimForceDriver):
    """A driver whose device goes away at read number 200 (a USB cable pulled)."""

    def read_device(self):
        self.reads = getattr(self, "reads", 0) + 1
        if self.reads > 200:
            raise OSError("device disconnected")
        return super().read_device()


def make(side, scenario, params, force_limit_N):
    return FailsAt(FailsAt.Options(), scenario.devices.slave.calibration, force_limit_N)
'''


def _node(*args, env=None, timeout=120):
    return subprocess.run([sys.executable, "-m", "passivelink", "node", *args], capture_output=True, text=True,
                          env=env, timeout=timeout)


@pytest.mark.live
def test_a_slave_node_drives_the_scenario_driver_against_its_udp_fake(tmp_path):
    fake = UdpForceFake(watchdog_s=0.1)
    try:
        key = write_key_file(tmp_path / "key")
        r = _node("slave", "free-motion", "--duration", "0.5", "--listen", "127.0.0.1:0", "--peer", "127.0.0.1:9",
                  "--key-file", str(key), "--out", str(tmp_path),
                  "--set", "devices.slave.driver=udp-force", "--set", f"devices.slave.options.port={fake.address[1]}")
        assert r.returncode == 0, r.stderr
        tr = read_trace(tmp_path / "slave.parquet")
        ran = tr["ran"] == 1
        # the open's POLL, a POLL and a CMD in every period the node ran (coasted periods send none),
        # the close's CMD_ZERO (UDP on loopback: none lost)
        assert fake.datagrams == 1 + 2 * int(ran.sum()) + 1, (fake.datagrams, int(ran.sum()))
        assert fake.stage.applied() == 0.0  # closed: CMD_ZERO
    finally:
        fake.close()
    ctrl = get_controller("proposed")
    assert tr.columns[:len(ctrl.columns)] == ctrl.columns and "f_cmd" in tr.columns
    np.testing.assert_array_equal(tr["f_cmd"][ran], tr["f_act"][ran])
    assert np.all(np.isfinite(tr["x_s"][ran])) and np.all(np.isfinite(tr["v_s"][ran]))  # a skipped first period read nothing


@pytest.mark.live
def test_a_driver_that_raises_mid_run_is_a_safe_stop_and_the_trace_is_kept(tmp_path):
    (tmp_path / "labfail.py").write_text(RAISING)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, (str(tmp_path), os.environ.get("PYTHONPATH")))))
    key = write_key_file(tmp_path / "key")
    r = _node("slave", "free-motion", "--duration", "1.0", "--listen", "127.0.0.1:0", "--peer", "127.0.0.1:9",
              "--key-file", str(key), "--out", str(tmp_path), "--device", "labfail:make", env=env)
    assert r.returncode == 1, r.stderr
    assert "device disconnected" in r.stderr and "Traceback" not in r.stderr
    rep = json.loads((tmp_path / "slave-timing.json").read_text())
    assert rep["stopped_by"] == "device-error" and "device disconnected" in rep["device_error"]
    tr = read_trace(tmp_path / "slave.parquet")
    # every read ran a period; a period skipped in a stall coasts without reading
    assert 200 <= tr.array.shape[0] < 5000 and int(np.sum(tr["ran"] == 1)) == 200


def test_dry_run_is_the_simulator_and_writes_the_node_trace(tmp_path):
    r = _node("slave", "wall-contact", "--duration", "1.0", "--dry-run", "--out", str(tmp_path), "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["dry_run"]["equal_to_simulate"] and rep["dry_run"]["steps"] == 5000  # 1 s at the preset's 5 kHz
    assert rep["timing"]["compute_s"]["p99"] is not None
    tr = read_trace(tmp_path / "slave.parquet")
    assert tr.array.shape[0] == 5000 and "st." + get_controller("proposed").slave_state.flat_names()[0] in tr.columns


def test_dry_run_validates_the_scenario_driver_without_opening_it(tmp_path):
    ok = _node("slave", "free-motion", "--duration", "0.2", "--dry-run", "--out", str(tmp_path / "a"),
               "--set", "devices.slave.driver=udp-force", "--set", "devices.slave.options.port=9")
    assert ok.returncode == 0, ok.stderr  # nothing listens on port 9: the driver was not opened
    assert "driver 'udp-force' (options valid; not opened)" in ok.stdout
    bad = _node("slave", "free-motion", "--duration", "0.2", "--dry-run", "--out", str(tmp_path / "b"),
                "--set", "devices.slave.driver=udp-force", "--set", "devices.slave.options.prot=9")
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0, bad.stderr
    assert "devices.slave.options.prot" in bad.stderr
    assert not (tmp_path / "b").exists()


def test_dry_run_of_a_mujoco_slave_equals_its_simulation(tmp_path):
    pytest.importorskip("mujoco", reason="MuJoCo is an optional extra: pip install 'passivelink[mujoco]'")
    r = _node("slave", "wall-contact", "--duration", "2.0", "--dry-run", "--out", str(tmp_path), "--json",
              "--set", "environment.kind=mujoco", "--set", "environment.walls=[]",
              "--set", "environment.mujoco.model=slide-wall", "--set", "simulation.physics_substeps=10")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["dry_run"]["equal_to_simulate"], rep["dry_run"]
    tr = read_trace(tmp_path / "slave.parquet")
    assert np.nanmax(tr["f_e"]) > 0.1  # it pressed into the MuJoCo wall


def test_dry_run_under_sampled_rendering_equals_the_simulator(tmp_path):
    """Regression: the node wrote its plant's port model (1) over the scenario's (none under
    "sampled"), so a sampled node predicted with the nominal model and left the simulation."""
    r = _node("slave", "wall-contact", "--duration", "0.4", "--dry-run", "--out", str(tmp_path), "--json",
              "--set", "control.rendering=sampled", "--set", "simulation.dt_s=0.0002")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["dry_run"]["equal_to_simulate"]


@pytest.mark.live
def test_a_device_that_stalls_mid_run_times_out_its_driver_and_the_node_stops_safely(tmp_path):
    """The udp-force device hangs after 400 datagrams (~200 periods): the driver's read times out,
    the node stops with device-error keeping its trace, and the device's own watchdog ends the force."""
    fake = UdpForceFake(watchdog_s=0.1, stall_after=400)
    try:
        key = write_key_file(tmp_path / "key")
        r = _node("slave", "free-motion", "--duration", "2.0", "--listen", "127.0.0.1:0", "--peer", "127.0.0.1:9",
                  "--key-file", str(key), "--out", str(tmp_path),
                  "--set", "devices.slave.driver=udp-force", "--set", f"devices.slave.options.port={fake.address[1]}")
        assert r.returncode == 1, r.stderr
        rep = json.loads((tmp_path / "slave-timing.json").read_text())
        assert rep["stopped_by"] == "device-error" and "no STATE reply" in rep["device_error"]
        tr = read_trace(tmp_path / "slave.parquet")
        # datagram 400 is the POLL of the 200th period run (the open's POLL, then POLL + CMD each):
        # it is answered, its CMD is not; the 201st period's read times out and is not a row
        assert int(np.sum(tr["ran"] == 1)) == 200 and tr.array.shape[0] < 2000
        # the device heard nothing after its stall, not even the close: its watchdog ended the force
        deadline = time.monotonic() + 2.0
        while fake.stage.applied() != 0.0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert fake.stage.applied() == 0.0 and fake.stage.watchdog_tripped
    finally:
        fake.close()
