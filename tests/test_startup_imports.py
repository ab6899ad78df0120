"""Start-up: each command imports only what it needs (the `# lazy:` imports stay lazy).

Judged on what a fresh interpreter has loaded (sys.modules) after the command, never on time.
"""

import os
import subprocess
import sys

import numpy as np

HEAVY = ("numba", "llvmlite", "pydantic", "matplotlib", "matplotlib.pyplot", "pyarrow", "pandas", "scipy", "scipy.io",
         "distributed", "dask")

PROBE = r"""
import sys
argv = sys.argv[1:]
if argv:
    from passivelink.cli.main import main
    try:
        main(argv)
    except SystemExit as exc:
        assert exc.code in (0, None), exc.code
else:
    import passivelink.cli.main  # noqa: F401  (what every invocation, --help included, imports)
print("LOADED " + ",".join(m for m in %r if m in sys.modules))
""" % (HEAVY,)


def loaded_after(*argv, env=None):
    res = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True, timeout=600,
                         env=None if env is None else dict(os.environ, **env))
    assert res.returncode == 0, res.stderr[-2000:]
    line = next(x for x in res.stdout.splitlines() if x.startswith("LOADED "))
    return set(filter(None, line[len("LOADED "):].split(",")))


def test_the_cli_module_imports_none_of_the_heavy_libraries():
    assert loaded_after() == set()


def test_run_without_figure_loads_no_plotting_pandas_scipy_io_or_dask(tmp_path):
    # 250 steps: --engine auto interprets them (engine/choice.py), so no Numba either
    # without a figure everything is made in this process, whatever PASSIVELINK_OUTPUT_PROCESS says
    off = {"PASSIVELINK_OUTPUT_PROCESS": "1"}
    got = loaded_after("run", "free-motion", "--set", "simulation.duration_s=0.05", "--out", str(tmp_path),
                       "--no-figure", "--json", env=off)
    assert {"pydantic", "pyarrow"} <= got  # the scenario, the trace
    assert not got & {"numba", "llvmlite", "scipy", "matplotlib", "pandas", "distributed", "dask"}, got
    got = loaded_after("run", "free-motion", "--set", "simulation.duration_s=0.05", "--out", str(tmp_path / "c"),
                       "--no-figure", "--json", "--engine", "compiled", env=off)
    assert {"numba", "pydantic", "pyarrow"} <= got  # the engine, the scenario, the trace
    assert not got & {"matplotlib", "pandas", "scipy.io", "distributed", "dask"}, got


def test_run_with_figure_draws_without_pandas_or_pyplot(tmp_path):
    # (style contexts and constrained layout on a matplotlib.figure.Figure, analysis/plots.subplots);
    # drawn in this process (PASSIVELINK_OUTPUT_PROCESS=0), what the output process imports too
    got = loaded_after("run", "free-motion", "--set", "simulation.duration_s=0.05", "--out", str(tmp_path),
                       "--json", env={"PASSIVELINK_OUTPUT_PROCESS": "0"})
    assert "matplotlib" in got and (tmp_path / "figure.png").stat().st_size > 0
    assert not got & {"pandas", "matplotlib.pyplot", "scipy.io", "distributed", "dask"}, got


def test_run_leaves_matplotlib_to_the_output_process(tmp_path):
    # the default on Linux: a forked child draws (cli/output_process.py), this process never loads matplotlib
    if not sys.platform.startswith("linux"):
        return
    got = loaded_after("run", "free-motion", "--set", "simulation.duration_s=0.05", "--out", str(tmp_path),
                       "--json", env={"PASSIVELINK_OUTPUT_PROCESS": "1"})
    assert "matplotlib" not in got and (tmp_path / "figure.png").stat().st_size > 0


def test_a_proxy_log_is_saved_without_pandas(tmp_path):
    probe = r"""
import sys
import numpy as np
from passivelink.live.proxy import LOG_COLUMNS, Proxy
p = Proxy.__new__(Proxy)
p.stream = None
p.legs = []
p.log_array = lambda: np.arange(2.0 * len(LOG_COLUMNS)).reshape(2, -1)
p.report = lambda: {}
p.save(sys.argv[1])
print("PANDAS", "pandas" in sys.modules)
"""
    res = subprocess.run([sys.executable, "-c", probe, str(tmp_path / "log.parquet")], capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "PANDAS False" in res.stdout
    from passivelink.live.proxy import read_proxy_log

    arr, _ = read_proxy_log(tmp_path / "log.parquet")
    assert np.array_equal(arr, np.arange(2.0 * arr.shape[1]).reshape(2, -1))
