"""Documentation generated from the declarations stays equal to what its script renders.

docs/trace.md's "Columns" section comes from scripts/make_trace_doc.py (core/layout.TRACE and the
controllers' declared signals), as docs/scenario-format.md comes from scripts/make_scenario_doc.py
(tests/test_scenarios.py).
"""

import importlib.util
from pathlib import Path

from passivelink.controllers import CONTROLLERS

ROOT = Path(__file__).resolve().parent.parent


def _script(name):
    path = ROOT / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_trace_doc_columns_are_up_to_date():
    mod = _script("make_trace_doc")
    assert mod.DOC.read_text() == mod.render(), "run: .venv/bin/python scripts/make_trace_doc.py"


def test_trace_doc_nan_columns_are_the_ones_runs_leave_nan():
    # The doc derives "NaN for" from the declarations; tests/test_trace_io.py checks, on real runs,
    # which columns are NaN in every row. The two must agree.
    from test_trace_io import NAN_COLUMNS

    mod = _script("make_trace_doc")
    assert set(NAN_COLUMNS) <= set(CONTROLLERS)
    for name in NAN_COLUMNS:  # the pinned built-ins; later controllers are checked by test_trace_io
        assert mod.nan_columns(name) == NAN_COLUMNS[name], name


def test_architectures_doc_payloads_are_up_to_date():
    mod = _script("make_payload_doc")
    assert mod.DOC.read_text() == mod.render(), "run: .venv/bin/python scripts/make_payload_doc.py"
