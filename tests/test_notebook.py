"""docs/notebooks/*.ipynb run: each is executed top to bottom by nbclient in a real IPython kernel
(ipykernel) -- this interpreter, this tree on its path -- so an API change that breaks the tour
fails here. The notebook extra (`pip install -e ".[notebook]"`) provides nbclient, nbformat,
ipykernel, pandas and xarray; without them the test is skipped, saying so."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

nbclient = pytest.importorskip("nbclient", reason="nbclient is not installed (the notebook extra)")
nbformat = pytest.importorskip("nbformat", reason="nbformat is not installed (the notebook extra)")
pytest.importorskip("ipykernel", reason="ipykernel is not installed (the notebook extra)")
pytest.importorskip("pandas", reason="pandas is not installed (the notebook extra)")
pytest.importorskip("xarray", reason="xarray is not installed (the notebook extra)")

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((ROOT / "docs" / "notebooks").glob("*.ipynb"))
KERNEL = "passivelink-tree"


@pytest.fixture
def kernel(tmp_path, monkeypatch):
    """A kernelspec found first (JUPYTER_PATH) that runs ipykernel under this interpreter with this
    tree's src/ on PYTHONPATH; no MPLBACKEND, so the kernel picks its inline backend."""
    spec = tmp_path / "jupyter" / "kernels" / KERNEL
    spec.mkdir(parents=True)
    (spec / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "passivelink (this tree)", "language": "python",
        "env": {"PYTHONPATH": str(ROOT / "src")},
    }))
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path / "jupyter"))
    monkeypatch.delenv("MPLBACKEND", raising=False)
    return KERNEL


def test_there_is_a_notebook_and_it_is_committed_without_outputs():
    assert NOTEBOOKS, "docs/notebooks/ has no notebook"
    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=4)
        nbformat.validate(nb)
        code = [c for c in nb.cells if c.cell_type == "code"]
        assert code and all(not c.outputs and c.execution_count is None for c in code), \
            f"{path.name}: clear its outputs before committing (Kernel > Restart & Clear Output)"


def _text(cell) -> str:
    parts = []
    for out in cell.outputs:
        if out.output_type == "stream":
            parts.append(out.text)
        elif "data" in out:
            parts.append(out.data.get("text/plain", ""))
    return "".join(parts)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs_top_to_bottom(path, kernel, tmp_path):
    nb = nbformat.read(path, as_version=4)
    # a last cell of our own: which interpreter and which passivelink the kernel used
    nb.cells.append(nbformat.v4.new_code_cell(
        "import sys, passivelink, matplotlib\nprint(sys.executable)\nprint(passivelink.__file__)\n"
        "print(matplotlib.get_backend())"))
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name=kernel,
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError, with the cell and its traceback, on any error
    code = [c for c in nb.cells if c.cell_type == "code"]
    for c in code:
        assert not [o for o in c.outputs if o.output_type == "error"]
    exe, pkg, backend = _text(code[-1]).split()
    assert Path(exe) == Path(sys.executable)
    assert Path(pkg).resolve() == (ROOT / "src" / "passivelink" / "__init__.py").resolve()
    assert "inline" in backend  # importing passivelink and plotting left the kernel's backend alone
    if path.name == "tour.ipynb":
        text = "\n".join(_text(c) for c in code)
        assert "scenario field 'master.mass_kg'" in text  # the validation cell printed the error
        assert "'f_e': 'N'" in text and "tdpa" in text and "proposed" in text
        images = [o for c in code for o in c.outputs if "data" in o and "image/png" in o.data]
        assert images, "the plot cell showed no inline figure"
