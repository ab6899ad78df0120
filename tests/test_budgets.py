"""Budgets: the memory estimate in the validator's message matches what a run really takes.

scenario/config.run_memory_bytes is what the error for a too-long run states. It was fitted to the
peak RSS of `passivelink run free-motion` at 1, 2 and 10 M steps (1.38, 2.43, 9.87 GB); this test
re-measures a shorter run's peak RSS (the VmHWM of that one process) and requires the estimate to be
an upper bound that is not more than 1.8 times what the run took (nor below 0.8 times).
"""

import subprocess
import sys

import pytest

from passivelink.scenario import config as cfg
from passivelink.scenario.loader import ScenarioError, load_scenario

STEPS = 300_000


@pytest.mark.slow
def test_the_memory_estimate_bounds_a_real_run_closely(tmp_path):
    argv = [sys.executable, "-m", "passivelink", "run", "free-motion", "--set",
            f"simulation.duration_s={STEPS * 0.0002:g}", "--out", str(tmp_path / "o")]  # the preset's 5 kHz
    # First a short run, so the measured one loads the compiled loop from Numba's cache: on an empty
    # cache LLVM's compile takes more memory than the run (measured 1.08 GB against 0.54 GB warm),
    # and that once-per-install cost is not what the estimate describes.
    subprocess.run(argv[:-3] + ["simulation.duration_s=0.01", "--out", str(tmp_path / "warm")],
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    # The peak is the child's own VmHWM (/proc/self/status, per address space, reset by exec), not
    # os.wait4's ru_maxrss: Linux carries the pre-exec RSS of the forked child into ru_maxrss, and a
    # pytest worker that has compiled half the suite is itself ~1.1 GB (what that measured on a
    # fresh install, where this run alone takes 0.59 GB).
    peaks = []
    for i in range(2):
        hwm = tmp_path / f"hwm{i}"
        wrapper = ("import runpy, sys\n"
                   f"sys.argv = ['passivelink', *{argv[3:-1] + [str(tmp_path / f'o{i}')]!r}]\n"
                   "try:\n    runpy.run_module('passivelink', run_name='__main__')\n"
                   "finally:\n"
                   "    line = [l for l in open('/proc/self/status') if l.startswith('VmHWM:')][0]\n"
                   f"    open({str(hwm)!r}, 'w').write(line.split()[1])\n")
        proc = subprocess.run([sys.executable, "-c", wrapper], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        assert proc.returncode == 0
        peaks.append(int(hwm.read_text()) * 1024)  # kB
    peak = min(peaks)
    est = cfg.run_memory_bytes(STEPS)
    print(f"\n{STEPS:,} steps: peak RSS {peak / 2**20:.0f} MiB (runs: {', '.join(f'{p / 2**20:.0f}' for p in peaks)}), "
          f"estimate {est / 2**20:.0f} MiB ({est / peak:.2f}x)")
    # The base 550 MiB dominates a short run (measured 1.75x at 5 kHz).
    assert 0.8 * peak <= est <= 1.8 * peak


def test_a_run_beyond_the_step_cap_states_its_memory_estimate():
    with pytest.raises(ScenarioError) as exc:
        load_scenario("free-motion", ["simulation.duration_s=4000"])  # 20 M steps at the preset's 5 kHz
    msg = str(exc.value)
    assert "20,000,000 control periods" in msg and "at most 10,000,000" in msg
    assert f"{cfg.run_memory_bytes(20_000_000) / 2**30:,.1f} GiB" in msg


def test_ring_buffers_are_sized_before_allocation():
    with pytest.raises(ScenarioError, match="buffers 360,000,002 packets per direction; at most 10,000,000"):
        load_scenario("free-motion", ["channel.max_delay_s=3600", "simulation.dt_s=1e-5"])
    load_scenario("free-motion", ["channel.max_delay_s=5", "simulation.dt_s=1e-5"])  # 500,002: fine


def test_gilbert_elliott_with_vanishing_probabilities_allocates_only_the_run():
    from passivelink.channel.models import gilbert_elliott_states
    import numpy as np

    rng = np.random.default_rng(0)
    states = gilbert_elliott_states(rng, 1000, 1e-300, 1e-300)  # a geometric run of ~1e300 packets
    assert states.shape == (1000,)


def _sweep_error(argv, capsys, tmp_path):
    from passivelink.cli.main import main

    with pytest.raises(SystemExit) as exc:
        main(["sweep", "free-motion", "--no-plots", "--out", str(tmp_path / "sw"), *argv])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and len(err.splitlines()) == 1, err
    assert not (tmp_path / "sw").exists()
    return err


def test_sweep_caps_runs_not_only_grid_points(capsys, tmp_path):
    err = _sweep_error(["--seeds", "1000000000"], capsys, tmp_path)
    assert "1,000,000,000 runs; at most 1,000,000" in err


def test_sweep_seeds_may_not_pass_int64(capsys, tmp_path):
    err = _sweep_error(["--set", f"simulation.seed={cfg.SEED_MAX - 1}", "--seeds", "3"], capsys, tmp_path)
    assert f"would reach {cfg.SEED_MAX + 1}" in err


def test_sweep_total_size_is_capped_with_the_estimate_in_the_error(capsys, tmp_path):
    err = _sweep_error(["--set", "simulation.duration_s=2000", "--seeds", "20000"], capsys, tmp_path)  # 10 M steps each
    assert "2e+11 scenario-steps; at most 1e+11" in err and "h at 10 M steps/s" in err
