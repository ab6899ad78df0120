"""The CLI raises the collector's first threshold while a command runs (cli/common.CLI_GC_THRESHOLD,
a start-up cost) and gives the caller its thresholds back: main() called in-process changes nothing."""

import gc

import pytest

from passivelink.cli import common
from passivelink.cli.main import main


def test_main_gives_the_collector_its_thresholds_back():
    before = gc.get_threshold()
    try:
        gc.set_threshold(321, 9, 8)
        with pytest.raises(SystemExit) as exc:
            main(["--version"])
        assert exc.value.code in (0, None)
        assert gc.get_threshold() == (321, 9, 8)
    finally:
        gc.set_threshold(*before)


def test_the_threshold_is_raised_never_lowered():
    before = gc.get_threshold()
    try:
        gc.set_threshold(10 * common.CLI_GC_THRESHOLD, 9, 8)
        assert common.raise_gc_threshold() == (10 * common.CLI_GC_THRESHOLD, 9, 8)
        assert gc.get_threshold() == (10 * common.CLI_GC_THRESHOLD, 9, 8)
        gc.set_threshold(700, 9, 8)
        assert common.raise_gc_threshold() == (700, 9, 8)
        assert gc.get_threshold() == (common.CLI_GC_THRESHOLD, 9, 8)
    finally:
        gc.set_threshold(*before)


# One OpenBLAS thread in a CLI process (cli/common.single_threaded_blas): checked in fresh processes,
# where NumPy is not loaded yet, by asking the OpenBLAS that NumPy loaded how many threads it runs.
_BLAS_PROBE = """
import glob, os, sys
from passivelink.cli.main import main
try:
    main(["--version"])
except SystemExit:
    pass
import numpy, ctypes
libs = glob.glob(os.path.join(os.path.dirname(numpy.__file__), os.pardir, "numpy.libs", "*openblas*"))
threads = -1
for lib in libs:
    for name in ("scipy_openblas_get_num_threads64_", "openblas_get_num_threads64_", "openblas_get_num_threads"):
        fn = getattr(ctypes.CDLL(lib), name, None)
        if fn is not None:
            threads = fn()
print(os.environ.get("OPENBLAS_NUM_THREADS"), threads)
"""


def _probe(env_value=None, preload_numpy=False):
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    if env_value is not None:
        env["OPENBLAS_NUM_THREADS"] = env_value
    code = ("import numpy\n" if preload_numpy else "") + _BLAS_PROBE
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    var, threads = out.stdout.splitlines()[-1].split()
    return var, int(threads)


def test_a_cli_process_runs_one_openblas_thread():
    var, threads = _probe()
    assert var == "1"
    if threads == -1:
        pytest.skip("this NumPy is not linked against OpenBLAS")
    assert threads == 1


def test_the_users_blas_setting_and_a_loaded_numpy_are_left_alone():
    assert _probe("2")[0] == "2"
    assert _probe(preload_numpy=True)[0] == "None"  # NumPy loaded first: not the CLI's to change
