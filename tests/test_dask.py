"""A sweep on a real Dask cluster (distributed.LocalCluster on loopback) equals the local sweep."""

import numpy as np
import pyarrow.parquet as pq
import pytest

from passivelink.cli.main import main
from passivelink.scenario.loader import load_raw
from passivelink.sweep.grid import GridError, parse_grids
from passivelink.sweep.runner import plan_sweep, run_sweep

distributed = pytest.importorskip("distributed")

DELAY = "channel.forward.delay.value_s+channel.backward.delay.value_s"


@pytest.fixture(scope="module")
def cluster():
    # Threads in this process (processes=False): workers import passivelink and run the same
    # engine.batch.run_chunk, with the compiled code already loaded -- the test stays fast.
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, protocol="tcp", host="127.0.0.1",
                                  scheduler_port=0, dashboard_address=":0") as c:
        yield c


def test_dask_sweep_equals_local_sweep(cluster):
    raw = load_raw("random-delay-loss")
    raw["simulation"]["duration_s"] = 0.4
    plan = plan_sweep(raw, parse_grids(["gains.k_pr_Ns_per_m=16,32", "channel.backward.loss.probability=0,0.3"]),
                      ["proposed", "tdpa", "direct"], 3, trace_runs=(7,))
    local = run_sweep(plan, chunk_runs=4)
    remote = run_sweep(plan, scheduler=cluster.scheduler_address, chunk_runs=5)
    assert remote.done.all() and not remote.interrupted
    assert np.array_equal(local.metrics, remote.metrics, equal_nan=True)
    assert np.array_equal(local.rows, remote.rows)
    assert np.array_equal(local.traces[7], remote.traces[7], equal_nan=True)


def test_dask_ndof_sweep_equals_local_sweep(cluster):
    # 3-DOF, both passivity modes: the kernels per (controller, axes, mode) on the workers too
    raw = load_raw("random-delay-loss-3d")
    raw["simulation"]["duration_s"] = 0.2
    plan = plan_sweep(raw, parse_grids(['passivity.mode="per-axis","vector"']), ["proposed", "tdpa"], 2,
                      trace_runs=(3,))
    assert plan.ndof
    local = run_sweep(plan, chunk_runs=3)
    remote = run_sweep(plan, scheduler=cluster.scheduler_address, chunk_runs=2)
    assert remote.done.all() and local.metrics.shape == (8, len(plan.metric_names))
    assert np.array_equal(local.metrics, remote.metrics, equal_nan=True)
    assert np.array_equal(local.rows, remote.rows)
    assert np.array_equal(local.traces[3], remote.traces[3], equal_nan=True)


def test_cli_scheduler_option_writes_the_same_table(cluster, tmp_path):
    args = ["sweep", "stiff-wall-200ms", "--set", "simulation.duration_s=0.5", "-c", "wave,proposed",
            "--grid", f"{DELAY}=0.05,0.2", "--seeds", "2", "--no-plots"]
    for where, extra in (("local", []), ("dask", ["--scheduler", cluster.scheduler_address])):
        with pytest.raises(SystemExit) as exc:
            main([*args, *extra, "--out", str(tmp_path / where)])
        assert exc.value.code == 0
    a = pq.read_table(tmp_path / "local" / "results.parquet")
    b = pq.read_table(tmp_path / "dask" / "results.parquet")
    assert a.num_rows == 8 and a.equals(b)


def test_unreachable_scheduler_is_a_clean_error():
    raw = load_raw("free-motion")
    raw["simulation"]["duration_s"] = 0.1
    plan = plan_sweep(raw, [], ["wave"], 1)
    with pytest.raises(GridError, match="cannot connect"):
        run_sweep(plan, scheduler="tcp://127.0.0.1:9", connect_timeout_s=1.0)
