"""The declared layouts (core/schema.py, core/layout.py) and every registered controller's
declarations: offsets follow from the fields, are contiguous and unique, and every name the
engines rely on resolves."""

import re

import numpy as np
import pytest

from passivelink.scenario import config as cfg
from hypothesis import given
from hypothesis import strategies as st

from passivelink.controllers import CONTROLLERS, PASSIVITY_CHECKS
from passivelink.core import layout as L
from passivelink.core.schema import Block, Field, Layout

_names = st.lists(st.from_regex(r"[a-z][a-z0-9_]{0,6}", fullmatch=True), min_size=1, max_size=8, unique=True)
_shapes = st.one_of(st.just(()), st.tuples(st.integers(1, 4)))


@given(_names, st.data())
def test_block_offsets_are_contiguous_unique_and_cover_the_width(names, data):
    shapes = [data.draw(_shapes) for _ in names]
    b = Block("b", *(Field(n, "-", "doc", shape=s) for n, s in zip(names, shapes)))
    slots = [i for n in names for i in range(b.slice(n).start, b.slice(n).stop)]
    assert slots == list(range(b.width))  # in declaration order, no gap, no overlap
    assert len(b.flat_names()) == b.width == len(set(b.flat_names()))
    arr = np.arange(float(b.width))
    view = b.view(arr)
    for n, s in zip(names, shapes):
        np.testing.assert_array_equal(np.atleast_1d(view[n]), arr[b.slice(n)])


def test_a_field_declared_twice_is_refused():
    with pytest.raises(ValueError, match="twice"):
        Block("b", Field("x", "m", "a"), Field("x", "m", "b"))


def test_layout_places_blocks_one_after_another():
    a = Block("a", Field("x", "m", "x"), Field("v", "m/s", "v"))
    lay = Layout(("m", a), ("s", a))
    assert (lay.at("m", "x"), lay.at("m", "v"), lay.at("s", "x"), lay.at("s", "v")) == (0, 1, 2, 3)
    assert lay.width == 4


def test_parameter_layout_master_and_slave_share_one_device_block_per_axis():
    assert L.PARAMS.block("master") is L.PARAMS.block("slave") is L.DEVICES
    assert L.DEVICES.width == L.MAX_DOF * L.DEVICE.width == L.MAX_DOF * L.DEVICE_STRIDE
    assert L.P_SLAVE - L.P_MASTER == L.DEVICES.width
    assert L.P_WALL0 + L.MAX_WALLS * L.WALL_STRIDE == L.P_MASTER_COUPLING  # the device matrices' off-diagonals last
    assert L.P_SLAVE_COUPLING - L.P_MASTER_COUPLING == L.COUPLING.width
    assert L.P_SLAVE_COUPLING + L.COUPLING.width == L.N_PARAMS


def _norm(s):
    return re.sub(r"[^A-Z0-9]", "", s.upper())


def test_trace_column_constants_point_at_the_column_of_that_name():
    cols = {k: v for k, v in vars(L).items() if k.startswith("C_")}
    assert len(L.TRACE_COLUMNS) == len(set(L.TRACE_COLUMNS)) == L.N_COLUMNS == len(cols)
    # C_XM <-> "x_m", C_PM_OBS <-> "P_m_obs", C_EBACT <-> "E_Bact": same letters, case and
    # underscores aside.
    for const, i in cols.items():
        assert _norm(const[2:]) == _norm(L.TRACE_COLUMNS[i]), (const, L.TRACE_COLUMNS[i])


def test_contract_columns_come_first_in_design_order():
    contract = ("t, x_m, v_m, x_s, v_s, f_h, f_e, f_fb, f_s, T1, T2, Tdot1, Tdot2, P_m, P_s, E_m, "
                "E_s, alpha, beta, B_act").split(", ")
    assert list(L.TRACE_COLUMNS[: len(contract)]) == contract


def test_every_trace_column_has_a_unit_a_doc_and_is_written_by_someone():
    for f in L.TRACE.fields:
        assert f.unit and f.doc, f.name
    written = set(L.PLANT_COLUMNS) | set(L.CHANNEL_COLUMNS) | set(L.SIGNAL_COLUMNS)
    assert written == set(L.TRACE_COLUMNS)
    for c in L.SIGNAL_COLUMNS:
        assert L.column_owner(c) in ("master", "slave"), c


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_controller_declarations_are_complete(name):
    ctrl = CONTROLLERS[name]
    assert ctrl.passivity in PASSIVITY_CHECKS
    for block in (ctrl.params, ctrl.master_state, ctrl.slave_state, ctrl.forward, ctrl.backward):
        assert block.width >= 1
        for f in block.fields:
            assert f.unit is not None and f.doc, (name, block.name, f.name)
    derived = ctrl.derive(cfg.Scenario()) if ctrl.derive is not None else {}
    for f in ctrl.params.fields:
        assert f.source.startswith("gains.") or (f.source == "derived" and f.name in derived), f.source
    for col, slot in {**ctrl.master_signals, **ctrl.slave_signals}.items():
        assert col in ctrl.columns
    assert set(ctrl.master_signals).isdisjoint(ctrl.slave_signals)
    assert ctrl.columns[:L.N_COLUMNS] == L.TRACE_COLUMNS


def test_registry_order_is_the_declared_rank():
    ranks = [c.rank for c in CONTROLLERS.values()]
    assert ranks == sorted(ranks) and len(set(ranks)) == len(ranks)
    assert list(CONTROLLERS)[:6] == ["direct", "wave", "tdpa", "r-passivity", "power-pc", "proposed"]


def test_physics_substeps_must_divide_the_control_period():
    from passivelink.plants.base import SubstepError, substeps_for

    assert substeps_for(1e-3, 2e-4) == 5
    assert substeps_for(1e-3, 1e-3) == 1
    assert substeps_for(1e-3, 1e-3 / 7) == 7  # rounding of the ratio is tolerated
    for bad in (3e-4, 2e-3, 0.0, -1e-4, float("nan")):
        with pytest.raises(SubstepError, match="integer multiple|positive"):
            substeps_for(1e-3, bad)
