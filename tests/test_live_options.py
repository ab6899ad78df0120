"""Numeric options of `node`, `proxy` and `live`: out of range or not finite is refused up front.

Each case checks what a user sees: exit code 2, one line on stderr naming the option and what is
allowed, no traceback, and nothing written (the --out folder / --log file are not created). The
reported cases run the real command in a subprocess, as a user would; the rest run the same CLI
in-process (a subprocess costs ~1 s of imports each on this machine). Before these checks, `proxy --seed -1` crashed on its first
packet, `node --start-at inf` and `proxy --duration nan` never returned, and `--hold-damping -1`
put a negative damper (an energy source) into the slave's safety hold.
"""

import os
import subprocess
import sys

import pytest

from passivelink.live.keys import write_key_file

NODE = ["node", "slave", "free-motion", "--peer", "127.0.0.1:9", "--key-file", "K", "--listen", "127.0.0.1:0",
        "--out", "out"]
PROXY = ["proxy", "--listen", "127.0.0.1:0", "--to", "127.0.0.1:9", "--key-file", "K", "--log", "log.parquet"]
LIVE = ["live", "free-motion", "--out", "out"]

REPORTED = [  # accepted, then crashed or hung, before this check
    (PROXY + ["--seed", "-1"], "--seed", "0"),
    (PROXY + ["--duration", "nan"], "--duration", "finite"),
    (["node", "master", *NODE[2:], "--start-at", "inf"], "--start-at", "finite"),
    (NODE + ["--hold-damping", "-1"], "--hold-damping", ">= 0"),
    (LIVE + ["--duration", "inf"], "--duration", "finite"),
]
CASES = [
    (PROXY + ["--duration", "inf"], "--duration", "finite"),
    (PROXY + ["--duration", "0"], "--duration", "> 0"),
    (PROXY + ["--start-at", "inf"], "--start-at", "finite"),
    (PROXY + ["--start-at", "1e300"], "--start-at", "86400"),
    (PROXY + ["--rt-priority", "100"], "--rt-priority", "0..99"),
    (PROXY + ["--listen-fd", "-1"], "--listen-fd", ">= 0"),
    (PROXY + ["--log-rows", "0"], "--log-rows", ">= 1"),
    (PROXY + ["--back-listen-fd", "-5", "--back-to", "127.0.0.1:9"], "--back-listen-fd", ">= 0"),
    (["node", "master", *NODE[2:], "--start-at", "nan"], "--start-at", "finite"),
    (NODE + ["--hold-stiffness", "nan"], "--hold-stiffness", "finite"),
    (NODE + ["--hold-stiffness", "-inf"], "--hold-stiffness", "finite"),
    (NODE + ["--watchdog", "nan"], "--watchdog", "finite"),
    (NODE + ["--ramp", "-0.1"], "--ramp", ">= 0"),
    (NODE + ["--spin", "inf"], "--spin", "finite"),
    (NODE + ["--force-limit", "nan"], "--force-limit", "> 0"),
    (NODE + ["--velocity-limit", "0"], "--velocity-limit", "> 0"),
    (NODE + ["--velocity-limit", "-inf"], "--velocity-limit", "> 0"),
    (NODE + ["--rt-priority", "-1"], "--rt-priority", "0..99"),
    (NODE + ["--listen-fd", "-3"], "--listen-fd", ">= 0"),
    (NODE + ["--duration", "nan"], "--duration", "finite"),
    (NODE + ["--duration", "-1"], "--duration", "> 0"),
    (LIVE + ["--watchdog", "-1"], "--watchdog", ">= 0"),
    (LIVE + ["--force-limit", "nan"], "--force-limit", "> 0"),
    (LIVE + ["--rt-priority", "99"], "--rt-priority", "0..98"),  # the proxy runs one above the nodes
]


def _ids(cases):
    return [" ".join(c[0][:2] + c[0][-2:]) for c in cases]


def assert_refused(code, out, err, option, allowed):
    err = err.strip()
    assert code == 2, (code, err)
    assert "Traceback" not in err + out
    assert "\n" not in err and err.startswith("error: ") and option in err and allowed in err, err
    assert out == ""  # refused before the 'ready' line: no socket was opened


@pytest.mark.parametrize("argv,option,allowed", REPORTED, ids=_ids(REPORTED))
def test_reported_bad_options_are_one_line_exit_2_and_write_nothing(tmp_path, argv, option, allowed):
    write_key_file(tmp_path / "K")
    before = sorted(p.name for p in tmp_path.iterdir())
    # stdin closed: a command that got as far as waiting for a start instant would not block the test
    r = subprocess.run([sys.executable, "-m", "passivelink", *argv], cwd=tmp_path, capture_output=True, text=True,
                       stdin=subprocess.DEVNULL, timeout=60, env=dict(os.environ))
    assert_refused(r.returncode, r.stdout, r.stderr, option, allowed)
    assert sorted(p.name for p in tmp_path.iterdir()) == before


@pytest.mark.parametrize("argv,option,allowed", CASES, ids=_ids(CASES))
def test_bad_numeric_options_are_one_line_exit_2_and_write_nothing(tmp_path, monkeypatch, capsys, argv, option, allowed):
    from passivelink.cli.main import main as cli_main

    monkeypatch.chdir(tmp_path)
    write_key_file(tmp_path / "K")
    with pytest.raises(SystemExit) as exc:
        cli_main(argv)
    out, err = capsys.readouterr()
    assert_refused(exc.value.code, out, err, option, allowed)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["K"]


def test_library_refuses_a_negative_seed_and_an_active_hold():
    """The same ranges hold for library users who bypass the CLI."""
    from passivelink.live.node import Node, NodeConfig
    from passivelink.live.proxy import DelaySchedule
    from passivelink.scenario import config as cfg

    with pytest.raises(ValueError, match="seed"):
        DelaySchedule(cfg.Link(), -1, 1, 0.001, 100, 2.0)
    c = NodeConfig(side="slave", scenario=cfg.Scenario(simulation=cfg.Simulation(duration_s=0.01)),
                   controller="proposed", key=b"k" * 32, peer=("127.0.0.1", 9), listen=("127.0.0.1", 0),
                   hold_damping_Ns_per_m=-1.0)
    with pytest.raises(ValueError, match="hold damping"):
        Node(c)
