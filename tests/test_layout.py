"""arch/layout.py: every block of flat-array indices is contiguous, unique and sized by its width.

The engines and live nodes index float64 arrays by these constants; a duplicated or skipped index
silently aliases two quantities, so the layout is checked mechanically from the module itself.
"""

import re

import pytest

from passivelink.arch import layout as L
from passivelink.arch.registry import ARCHITECTURES

CONSTS = {k: v for k, v in vars(L).items() if k.isupper() and isinstance(v, int)}


def block(prefix, exclude=()):
    """{name: index} of the constants NAME = prefix + ..., minus sizes/offsets named in exclude."""
    return {k: v for k, v in CONSTS.items() if k.startswith(prefix) and k not in exclude}


def assert_contiguous(idx: dict, width: int, what: str):
    values = sorted(idx.values())
    dupes = {v: [k for k, x in idx.items() if x == v] for v in values if values.count(v) > 1}
    assert not dupes, f"{what}: indices used twice: {dupes}"
    assert values == list(range(width)), f"{what}: indices {values} are not 0..{width - 1}"


@pytest.mark.parametrize(
    "prefix, width_name, exclude",
    [
        ("FW_", "PAYLOAD_WIDTH", ()),
        ("BW_", "PAYLOAD_WIDTH", ()),
        ("RX_", "RX_WIDTH", ("RX_WIDTH",)),
        ("MS_", "MS_WIDTH", ("MS_WIDTH",)),
        ("SS_", "SS_WIDTH", ("SS_WIDTH",)),
        ("SE_", "SE_WIDTH", ("SE_WIDTH",)),
        ("W_", "WALL_STRIDE", ()),
        ("C_", "N_COLUMNS", ()),
    ],
)
def test_index_block_is_contiguous_and_unique(prefix, width_name, exclude):
    assert_contiguous(block(prefix, exclude), CONSTS[width_name], prefix + "*")


def test_parameter_indices_are_contiguous_up_to_the_wall_blocks():
    # P_N_WALLS is a count slot and P_WALL0 the offset of the first wall block: both are indices.
    scalar = block("P_")
    assert_contiguous(scalar, L.P_WALL0 + 1, "P_*")
    assert L.P_WALL0 == max(scalar.values())
    assert L.N_PARAMS == L.P_WALL0 + L.WALL_STRIDE * L.MAX_WALLS


def test_architecture_codes_are_unique_and_match_the_registry():
    codes = block("ARCH_")
    assert len(set(codes.values())) == len(codes)
    assert sorted(codes.values()) == list(range(len(codes)))
    assert {a.code for a in ARCHITECTURES.values()} == set(codes.values())
    # Each registry name maps to the constant of the same name (r-passivity -> ARCH_RPASS, ...).
    names = {"direct": "DIRECT", "wave": "WAVE", "tdpa": "TDPA", "r-passivity": "RPASS",
             "power-pc": "POWERPC", "proposed": "PROPOSED"}
    for name, arch in ARCHITECTURES.items():
        assert CONSTS["ARCH_" + names[name]] == arch.code, name


def _norm(s):
    return re.sub(r"[^A-Z0-9]", "", s.upper())


def test_trace_column_constants_point_at_the_column_of_that_name():
    cols = block("C_")
    assert len(L.TRACE_COLUMNS) == len(set(L.TRACE_COLUMNS)) == L.N_COLUMNS == len(cols)
    # C_XM <-> "x_m", C_PM_OBS <-> "P_m_obs", C_EBACT <-> "E_Bact": same letters, case and
    # underscores aside.
    for const, i in cols.items():
        assert _norm(const[2:]) == _norm(L.TRACE_COLUMNS[i]), (const, L.TRACE_COLUMNS[i])


def test_contract_columns_come_first_in_design_order():
    contract = ("t, x_m, v_m, x_s, v_s, f_h, f_e, f_fb, f_s, T1, T2, Tdot1, Tdot2, P_m, P_s, E_m, "
                "E_s, alpha, beta, B_act").split(", ")
    assert list(L.TRACE_COLUMNS[: len(contract)]) == contract
