"""What a live node holds for a run does not grow with the run's duration (issue 15).

The operator's inputs come a block at a time (live/operator_feed.py) and must equal the
simulator's whole-run arrays (engine/prepare.operator_inputs) bit for bit; the node's start-up
(the CLI's checks, then the Node with its device and streamed rows) must allocate the same for a
30 s and a 1 h scenario, measured with tracemalloc (numpy reports its buffers to it): no timing.
scripts/live_memory.py measures the RSS of real node processes (docs/live.md).
"""

import socket
import tracemalloc

import numpy as np
import pytest

from passivelink.cli.live_cmd import _check_controller
from passivelink.engine.prepare import operator_inputs
from passivelink.live.node import Node, NodeConfig
from passivelink.live.operator_feed import OperatorFeed
from passivelink.scenario.loader import load_scenario

CASES = {
    "sinusoid": ("free-motion", []),
    "moves": ("wall-contact", []),
    "multisine force": ("contact-probe", []),
    "scripted forces": ("free-motion", ["operator.forces=[{start_s=0.3, stop_s=1.1, force_N=0.7}, "
                                        "{start_s=0.9, stop_s=1.7, force_N=-0.2}]"]),
}


def _feed_arrays(feed, n, block):
    parts = [feed.compute(lo, min(n, lo + block)) for lo in range(0, n, block)]
    return [np.concatenate([p[i] for p in parts]) for i in range(3)]


def _check_equal(sc, blocks=(1, 7, 333, 4096)):
    x_ref, v_ref, f_script = operator_inputs(sc)
    n = sc.n_steps
    for block in blocks:
        feed = OperatorFeed(sc, block)
        f, x, v = _feed_arrays(feed, n, block)
        for got, want, name in ((f, f_script, "f_script"), (x, x_ref, "x_ref"), (v, v_ref, "v_ref")):
            assert np.array_equal(got, want, equal_nan=True), (block, name)
        # what the device calls, across block edges and past the end (the operator holds still)
        for k in (0, block - 1, block, min(n - 1, 2 * block + 1), n - 1, n, n + 5):
            j = min(k, n - 1)
            assert feed.at(k) == (f_script[j], x_ref[j], v_ref[j])
        assert feed.held_bytes() <= 3 * 8 * block


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_operator_feed_equals_the_whole_run_arrays_bit_for_bit(case):
    name, sets = CASES[case]
    _check_equal(load_scenario(name, sets + ["simulation.duration_s=2.0"]))


def test_the_operator_feed_of_a_csv_reference(tmp_path):
    t = np.linspace(0.0, 2.0, 57)
    csv = tmp_path / "ref.csv"
    csv.write_text("t,x\n" + "".join(f"{float(a)!r},{float(0.01 * np.sin(3 * a) + 0.002 * a)!r}\n" for a in t))
    sc = load_scenario("free-motion", ["simulation.duration_s=2.5", f'operator.reference={{kind="csv", path="{csv}"}}'])
    _check_equal(sc, blocks=(1, 333, 4096))


def test_one_period_runs(tmp_path):
    sc = load_scenario("free-motion", ["simulation.duration_s=0.0002"])
    assert sc.n_steps == 1
    _check_equal(sc, blocks=(1, 4096))


def _start_up_bytes(duration_s, side, tmp_path):
    """(bytes still held, peak bytes) allocated by a node's start-up: the CLI's scenario checks and
    the Node (device, workspace, streamed rows), then a few periods (the first operator block)."""
    sc = load_scenario("free-motion", [f"simulation.duration_s={duration_s}", "simulation.dt_s=0.001"])
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    tracemalloc.start()
    try:
        _check_controller(sc, "proposed")
        node = Node(NodeConfig(side=side, scenario=sc, controller="proposed", key=bytes(32),
                               peer=sink.getsockname(), listen=("127.0.0.1", 0), out=tmp_path / f"{side}-{duration_s}"))
        node.begin(0.0)
        for n in range(5):
            node._step(n, 0.001 * n)
        held, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    node.store.finish(5)
    node.sock.close()
    sink.close()
    return held, peak


@pytest.mark.parametrize("side", ["master", "slave"])
def test_a_node_start_up_allocates_the_same_for_30_s_and_1_h(side, tmp_path):
    _start_up_bytes(1, side, tmp_path)  # first time: imports, compiled halves, caches (not the run's)
    short = _start_up_bytes(30, side, tmp_path)
    long = _start_up_bytes(3600, side, tmp_path)
    # 3.6e6 periods: one float64 per period would be 29 MB, the operator's three arrays 86 MB
    for a, b, what in ((short[0], long[0], "held"), (short[1], long[1], "peak")):
        assert abs(b - a) < 1_000_000, (what, a, b)


def _path_scenarios(tmp_path):
    """A 3-axis scenario per kind of per-axis reference (sinusoids, waypoints, csv-path)."""
    from pathlib import Path

    example = str(Path(__file__).resolve().parents[1] / "docs" / "examples" / "anisotropic-3d.toml")
    t = np.linspace(0.0, 1.2, 31)
    csv = tmp_path / "path.csv"
    csv.write_text("t,x0,x1,x2\n" + "".join(f"{float(a)!r},{float(0.01 * np.sin(3 * a))!r},"
                                            f"{float(0.004 * a)!r},{float(-0.002 * a * a)!r}\n" for a in t))
    base = ["simulation.duration_s=1.0", "simulation.dt_s=0.001"]
    return {
        "waypoints": load_scenario(example, base),
        "sinusoids": load_scenario(example, base + [
            'operator.reference={kind="sinusoids", amplitude_m=[0.01, 0.01, 0.002], frequency_hz=[0.5, 0.5, 1.0], '
            'phase_rad=[0.0, 1.5707963267948966, 0.0]}']),
        "csv-path": load_scenario(example, base + [f'operator.reference={{kind="csv-path", path="{csv}"}}']),
    }


@pytest.mark.parametrize("kind", ["waypoints", "sinusoids", "csv-path"])
def test_the_operator_feed_of_a_per_axis_reference_equals_the_whole_run_arrays(tmp_path, kind):
    # A live master of a 3-D reference gets per-axis x_ref, v_ref rows a block at a time: bit for
    # bit the rows of operator_inputs (n values per period), across block edges.
    from passivelink.engine.prepare import pack_params
    from passivelink.live.operator_feed import FeedMasterPlant

    sc = _path_scenarios(tmp_path)[kind]
    nd, n = sc.simulation.dof, sc.n_steps
    x_ref, v_ref, f_script = (a.reshape(n, nd) for a in operator_inputs(sc))
    assert np.count_nonzero(np.ptp(x_ref, axis=0)) >= 2  # the reference moves in more than one axis
    for block in (1, 7, 333, 4096):
        plant = FeedMasterPlant(pack_params(sc), OperatorFeed(sc, block))
        for k in range(n):
            f, x, v = plant._inputs(k)
            assert np.array_equal(x, x_ref[k]) and np.array_equal(v, v_ref[k]) and np.array_equal(f, f_script[k]), (block, k)
