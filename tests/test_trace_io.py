"""Traces: Parquet with the scenario embedded (read_trace round trip), CSV and MATLAB export, NaN rules."""

import csv
import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from scipy.io import loadmat

from passivelink.core.io import write_json
from passivelink.core.layout import SIGNAL_COLUMNS, TRACE_COLUMNS
from passivelink.controllers import CONTROLLERS
from passivelink.engine.simulate import simulate
from passivelink.scenario import config as cfg
from passivelink.scenario.loader import from_toml
from passivelink.trace import Trace, read_trace
from passivelink.trace.trace import TraceError


@pytest.fixture(scope="module")
def traces():
    """A normal tdpa run with walls and random channel, and a run stopped by divergence."""
    link = cfg.Link(delay=cfg.UniformDelay(low_s=0.02, high_s=0.08), loss=cfg.BernoulliLoss(probability=0.1))
    sc = cfg.Scenario(
        name="io", simulation=cfg.Simulation(duration_s=0.6, seed=4),
        environment=cfg.Environment(walls=[cfg.Wall(position_m=0.002, model="hunt-crossley", stiffness_N_per_m=1e5)]),
        channel=cfg.Channel(forward=link, backward=link),
    )
    # A tight position bound turns the ordinary motion into a "divergence" at 2 mm: a cheap
    # stopped run with the same bookkeeping as a real one.
    stopped = sc.model_copy(update={"simulation": cfg.Simulation(duration_s=0.6, position_bound_m=0.002)})
    a, b = simulate(sc, "tdpa"), simulate(stopped, "direct")
    assert not a.diverged and b.diverged
    return a, b


@pytest.mark.parametrize("which", [0, 1])
def test_parquet_round_trip_is_exact_and_carries_the_scenario(traces, tmp_path, which):
    tr = traces[which]
    path = tr.to_parquet(tmp_path / "sub" / "trace.parquet")
    back = read_trace(path)
    assert back.columns == TRACE_COLUMNS
    assert np.array_equal(back.array, tr.array, equal_nan=True)  # bit for bit, NaN included
    assert back.scenario == tr.scenario
    assert back.controller == tr.controller and back.diverged == tr.diverged
    assert back.source == "simulation"
    # No temporary file is left next to it (written atomically via a temp file + rename).
    assert [p.name for p in path.parent.iterdir()] == ["trace.parquet"]


def test_parquet_keeps_the_source_and_run_info_of_live_traces(traces, tmp_path):
    tr = traces[0]
    live = Trace(array=tr.array, scenario=tr.scenario, controller="tdpa", source="live",
                 info={"overruns": 3, "host": "rig"})
    back = read_trace(live.to_parquet(tmp_path / "live.parquet"))
    assert back.source == "live" and back.info == {"overruns": 3, "host": "rig"}


def test_parquet_columns_are_plain_float64_named_by_the_schema(traces, tmp_path):
    table = pq.read_table(traces[0].to_parquet(tmp_path / "t.parquet"))
    assert table.column_names == list(TRACE_COLUMNS)
    assert all(f.type == pa.float64() for f in table.schema)
    meta = json.loads(table.schema.metadata[b"passivelink"])
    assert meta["format"] == 1 and from_toml(meta["scenario_toml"]) == traces[0].scenario


def test_reading_something_that_is_not_a_trace_is_a_clean_error(tmp_path):
    (tmp_path / "x.parquet").write_text("not parquet")
    with pytest.raises(TraceError, match="cannot read as Parquet"):
        read_trace(tmp_path / "x.parquet")
    pq.write_table(pa.table({"t": [0.0]}), tmp_path / "plain.parquet")
    with pytest.raises(TraceError, match="not a passivelink trace"):
        read_trace(tmp_path / "plain.parquet")
    with pytest.raises(TraceError):
        read_trace(tmp_path / "missing.parquet")


def test_csv_export_has_a_header_and_ten_significant_digits(traces, tmp_path):
    tr = traces[0]
    path = tr.to_csv(tmp_path / "trace.csv")
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == TRACE_COLUMNS
    data = np.array([[float(v) for v in r] for r in rows[1:]])
    assert data.shape == tr.array.shape
    # "%.10g": relative error <= 5e-10 of each value; NaN stays NaN.
    assert np.array_equal(np.isnan(data), np.isnan(tr.array))
    ok = ~np.isnan(data)
    np.testing.assert_allclose(data[ok], tr.array[ok], rtol=5e-10, atol=0)


def test_mat_export_loads_in_scipy_with_every_column(traces, tmp_path):
    tr = traces[1]
    m = loadmat(tr.to_mat(tmp_path / "trace.mat"))
    for i, c in enumerate(TRACE_COLUMNS):
        np.testing.assert_array_equal(m[c].ravel(), tr.array[:, i])
    assert str(m["controller"][0]) == "direct"
    assert from_toml(str(m["scenario_toml"][0])) == tr.scenario


def test_unknown_column_is_a_key_error_naming_it(traces):
    with pytest.raises(KeyError, match="no column 'x_q'"):
        traces[0]["x_q"]


# Columns an architecture does not have are NaN in every row (docs/trace.md): the standard signal
# columns its declaration does not log. Pinned here for the built-in controllers, so that a change
# of their declared signals is noticed; a controller added later is checked against its declaration.
NAN_COLUMNS = {
    "direct": {"E_m", "E_s", "alpha", "beta", "B_act", "E_m_obs", "E_s_obs", "E_Bact", "wave_u", "wave_v"},
    "wave": {"alpha", "beta", "B_act", "E_Bact"},
    "tdpa": {"B_act", "E_Bact", "wave_u", "wave_v"},
    "r-passivity": {"alpha", "beta", "B_act", "x_sd", "E_Bact", "wave_u", "wave_v"},
    "power-pc": {"B_act", "x_sd", "E_Bact", "wave_u", "wave_v"},
    "proposed": {"alpha", "x_sd", "wave_u", "wave_v"},
    # a local configuration: the master logs only its wall's power, the slave nothing
    "virtual-wall": {"P_s", "E_m", "E_s", "alpha", "beta", "B_act", "r_m", "r_sd", "r_sm", "x_sd", "P_m_obs",
                     "P_s_obs", "E_m_obs", "E_s_obs", "E_Bact", "wave_u", "wave_v", "P_ch_m", "P_ch_s"},
}
# NaN only until the first packet has arrived (age of the packet in use).
NAN_BEFORE_FIRST_PACKET = {"T1", "T2"}


@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_columns_an_architecture_lacks_are_nan_and_the_rest_finite(scenario_factory, controller):
    sc = scenario_factory(delay_s=0.02, duration_s=0.3, walls=[cfg.Wall(position_m=0.002)])
    tr = simulate(sc, controller)
    # hand-kept for the known controllers (it guards their declarations); derived for new ones
    ctrl = CONTROLLERS[controller]
    derived = {c for c in SIGNAL_COLUMNS if c not in ctrl.signals}
    lacks = NAN_COLUMNS.get(controller, derived)
    assert lacks == derived
    for c in TRACE_COLUMNS:
        col = tr[c]
        if c in lacks:
            assert np.all(np.isnan(col)), c
        elif c in NAN_BEFORE_FIRST_PACKET:
            first = int(round(0.02 / sc.simulation.dt_s))  # 20 ms delay in periods
            assert np.all(np.isnan(col[:first])) and np.all(np.isfinite(col[first:])), c
        else:
            assert np.all(np.isfinite(col)), c


def test_x_ref_is_nan_without_a_hand(scenario_factory):
    sc = scenario_factory(duration_s=0.1).model_copy(update={"operator": cfg.Operator(kind="force")})
    assert np.all(np.isnan(simulate(sc, "wave")["x_ref"]))


def test_write_json_is_indented_refuses_nan_and_leaves_nothing_on_error(tmp_path):
    p = write_json(tmp_path / "a" / "m.json", {"x": 1.5, "y": [1]})
    assert p.read_text() == json.dumps({"x": 1.5, "y": [1]}, indent=2) + "\n"
    with pytest.raises(ValueError):
        write_json(tmp_path / "nan.json", {"x": float("nan")})
    assert sorted(f.name for f in tmp_path.iterdir()) == ["a"]  # no half-written or temporary file
    # the formats of the files that predate it: reproduce's results.json and live's output.json
    q = write_json(tmp_path / "r.json", {"x": float("nan"), "k": (1, 2)}, default=str, allow_nan=True, end="")
    assert q.read_text() == json.dumps({"x": float("nan"), "k": (1, 2)}, indent=2, default=str)
    assert write_json(tmp_path / "o.json", {"m": ["ready"]}, indent=1).read_text() == '{\n "m": [\n  "ready"\n ]\n}\n'
