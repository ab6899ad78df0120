"""Units in the data files: Parquet field metadata, the CSV sidecar `<stem>.units.csv`, the .mat
`units`/`descriptions` structs -- each from the declared Fields (core/layout.TRACE, a controller's
extra_signals and state), and every file still read back by our own readers and commands."""

from __future__ import annotations

import csv

import numpy as np
import pyarrow.parquet as pq
import pytest
from scipy.io import loadmat

from passivelink.cli.main import main
from passivelink.controllers import CONTROLLERS, get_controller
from passivelink.core import layout as L
from passivelink.engine.simulate import simulate
from passivelink.scenario import config as cfg
from passivelink.trace import Trace, read_trace
from passivelink.trace.units import UNITS_HEADER, column_info, read_units_csv, units_sidecar


@pytest.fixture(scope="module")
def run():
    sc = cfg.Scenario(name="units", simulation=cfg.Simulation(duration_s=0.3),
                      environment=cfg.Environment(walls=[cfg.Wall(position_m=0.002)]))
    return simulate(sc, "proposed")


def _expected(controller: str, columns) -> dict[str, tuple[str, str]]:
    """The declarations, looked up independently of trace/units.py."""
    ctrl = get_controller(controller)
    out = {}
    for c in columns:
        if c in L.TRACE:
            f = L.TRACE.field(c)
        elif c.startswith("st."):
            name = c[3:]
            f = next(b.field(name) for b in (ctrl.master_state, ctrl.slave_state) if name in b)
        else:
            f = next((x for x in ctrl.extra_signals if c in x.flat_names()), None)
        out[c] = (f.unit, f.doc) if f is not None else ("", "")
    return out


def test_units_are_the_declared_ones_for_every_controller():
    for name, ctrl in CONTROLLERS.items():
        info = column_info(ctrl.columns, name)
        assert info == _expected(name, ctrl.columns), name
    info = column_info(L.TRACE_COLUMNS, "proposed")
    assert info["t"] == ("s", "n dt") and info["f_e"][0] == "N" and info["Tdot1"][0] == "-"
    # a trace of an unknown controller (a newer version's file) keeps the standard columns' units
    assert column_info(("t", "x_m", "mystery"), "not-a-controller") == {
        "t": ("s", "n dt"), "x_m": ("m", L.TRACE.field("x_m").doc), "mystery": ("", "")}


def test_parquet_fields_carry_unit_and_description(run, tmp_path):
    path = run.to_parquet(tmp_path / "trace.parquet")
    schema = pq.read_schema(path)
    expected = _expected("proposed", run.columns)
    assert schema.names == list(run.columns)
    for field in schema:
        md = field.metadata
        assert (md[b"unit"].decode(), md[b"description"].decode()) == expected[field.name], field.name
    assert schema.field("x_m").metadata[b"unit"] == b"m" and schema.field("P_m").metadata[b"unit"] == b"W"
    # our own reader is unaffected: the same array, columns and scenario back
    back = read_trace(path)
    assert np.array_equal(back.array, run.array, equal_nan=True) and back.columns == run.columns
    assert back.scenario == run.scenario and back.units == run.units


def test_parquet_units_survive_into_pandas(run, tmp_path):
    pytest.importorskip("pandas", reason="the notebook extra (pandas) is not installed")
    table = pq.read_table(run.to_parquet(tmp_path / "trace.parquet"))
    assert table.schema.field("E_Bact").metadata[b"unit"] == b"J"
    assert run.to_pandas().attrs["units"] == {c: u for c, u in run.units.items() if c != "t"} | {"t": "s"}


def test_csv_has_a_units_sidecar_and_an_unchanged_data_file(run, tmp_path):
    path = run.to_csv(tmp_path / "trace.csv")
    side = units_sidecar(path)
    assert side == tmp_path / "trace.units.csv"
    with open(side, newline="") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == UNITS_HEADER == ("column", "unit", "description")
    # one row per data column, in the data file's order; descriptions with commas are quoted
    with open(path, newline="") as fh:
        header = next(csv.reader(fh))
    assert [r[0] for r in rows[1:]] == header == list(run.columns)
    assert read_units_csv(side) == _expected("proposed", run.columns)
    assert any("," in d for _, d in read_units_csv(side).values())  # the quoting is exercised
    data = np.loadtxt(path, delimiter=",", skiprows=1)  # the data file stays one header + numbers
    np.testing.assert_allclose(data, run.array, rtol=5e-10, atol=0, equal_nan=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trace.csv", "trace.units.csv"]  # no temp files


def test_a_units_file_that_is_not_one_is_refused(tmp_path):
    (tmp_path / "x.units.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="not a units file"):
        read_units_csv(tmp_path / "x.units.csv")


def test_mat_has_units_and_descriptions_structs(run, tmp_path):
    m = loadmat(run.to_mat(tmp_path / "trace.mat"), simplify_cells=True)
    expected = _expected("proposed", run.columns)
    assert set(m["units"]) == set(run.columns)  # every column name of a simulation is a MATLAB name
    for c in run.columns:
        assert (m["units"][c], m["descriptions"][c]) == (expected[c][0] or "", expected[c][1]), c
        np.testing.assert_array_equal(np.ravel(m[c]), run[c])
    assert m["units"]["x_s"] == "m" and m["controller"] == "proposed"


def test_live_node_style_columns_round_trip_with_their_units(run, tmp_path):
    # a node file: the trace's columns, bookkeeping columns nothing declares, the half's state
    ctrl = get_controller("proposed")
    st = [f"st.{n}" for n in ctrl.master_state.flat_names()]
    cols = run.columns + ("ran", "late") + tuple(st)
    arr = np.column_stack([run.array, np.ones((run.array.shape[0], 2 + len(st)))])
    node = Trace(array=arr, scenario=run.scenario, controller="proposed", source="live-master", columns=cols)
    path = node.to_parquet(tmp_path / "master.parquet")
    schema = pq.read_schema(path)
    assert schema.field("ran").metadata == {b"unit": b"", b"description": b""}
    f0 = ctrl.master_state.fields[0]
    assert schema.field(st[0]).metadata[b"unit"].decode() == f0.unit
    back = read_trace(path)
    assert back.columns == cols and np.array_equal(back.array, arr, equal_nan=True)
    m = loadmat(node.to_mat(tmp_path / "master.mat"), simplify_cells=True)
    assert "ran" in m["units"] and not any(k.startswith("st") and "." in k for k in m["units"])


def test_export_and_run_write_the_sidecar_and_compare_reads_the_trace_back(run, tmp_path, capsys):
    path = run.to_parquet(tmp_path / "t.parquet")
    with pytest.raises(SystemExit) as exc:
        main(["export", str(path), "--to", "csv,mat", "--out", str(tmp_path / "x")])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "t.units.csv" in out
    assert read_units_csv(tmp_path / "x" / "t.units.csv")["x_m"][0] == "m"
    assert loadmat(tmp_path / "x" / "t.mat", simplify_cells=True)["units"]["f_fb"] == "N"
    with pytest.raises(SystemExit) as exc:
        main(["run", "free-motion", "-c", "direct", "--set", "simulation.duration_s=0.2", "--no-figure",
              "--export", "csv", "--out", str(tmp_path / "r")])
    assert exc.value.code == 0
    assert "trace.units.csv" in capsys.readouterr().out
    assert (tmp_path / "r" / "trace.units.csv").is_file()
    with pytest.raises(SystemExit) as exc:  # a saved trace with unit metadata joins a comparison
        main(["compare", "wall-contact", "-c", "proposed", "--set", "simulation.duration_s=0.3",
              "--trace", str(path), "--out", str(tmp_path / "c"), "--json"])
    assert exc.value.code == 0
    assert "proposed (simulation: t)" in capsys.readouterr().out
