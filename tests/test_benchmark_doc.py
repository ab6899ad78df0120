"""docs/benchmarks.md's generated section is benchmarks/run.py's output, complete and delimited.

The numbers cannot be re-measured in a test (no test times anything); what is checked is that the
section exists once between its markers (another section may follow it in the file), that it was
written by the script (every key of the script's table is in it), and which run it records.
"""

import importlib.util
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _run_module():
    spec = importlib.util.spec_from_file_location("bench_run", ROOT / "benchmarks" / "run.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_generated_section_of_each_workload_is_delimited_and_lists_every_key():
    run = _run_module()
    text = run.DOC.read_text()
    assert set(run.DOC_MARKERS) == set(run.WORKLOADS)
    for name, (begin, end) in run.DOC_MARKERS.items():
        assert text.count(begin) == 1 and text.count(end) == 1, name
        block = text.split(begin, 1)[1].split(end, 1)[0]
        assert f"## Latest run, {run.WORKLOAD_TITLES[name]}:" in block, \
            f"run: .venv/bin/python benchmarks/run.py --json --write-docs --workload {name}"
        for key, *_ in run.GOALS:
            assert f"`{key}`" in block, (name, key)
        assert re.search(r"Load average [\d.]+ before, [\d.]+ after", block)
        assert "Machine: " in block and "python-control" in block


def test_ndof_batch_section_is_generated_once_in_benchmarks_and_ndof_docs():
    # benchmarks/run.py --ndof-only --write-docs writes the same section into both docs
    run = _run_module()
    begin, end = run.NDOF_DOC_MARKERS
    blocks = []
    for doc in (run.DOC, run.NDOF_DOC):
        text = doc.read_text()
        assert text.count(begin) == 1 and text.count(end) == 1, doc
        block = text.split(begin, 1)[1].split(end, 1)[0]
        for key in ("batch_steps_per_s_ndof1", "batch_steps_per_s_ndof3"):
            assert f"`{key}`" in block, (doc, key, "run: .venv/bin/python benchmarks/run.py --ndof-only --write-docs")
        assert re.search(r"Load average [\d.]+ before, [\d.]+ after", block) and "Machine: " in block
        blocks.append(block)
    assert blocks[0] == blocks[1]
