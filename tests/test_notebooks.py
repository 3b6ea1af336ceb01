"""Executes every notebook in notebooks/ with nbclient (short simulations).

The kernel gets ``DRAKE_SAFETY_NOTEBOOK_DURATION=2.0``, which the notebooks pass as ``duration``
to every ``SimulateScenario``. It runs this interpreter (``sys.executable``): the test writes its
own kernelspec into a temporary ``JUPYTER_PATH`` entry, so neither the network nor an installed
kernelspec is needed. Jupyter's runtime files and IPython's profile also go to the temporary
folder; the notebooks are executed in memory and never written back.

A code cell tagged ``summary`` (cell metadata ``tags``) must produce output.
"""

from __future__ import annotations

import json
import pathlib
import sys

import nbformat
import pytest
from jupyter_client.kernelspec import KernelSpecManager
from nbclient import NotebookClient

NOTEBOOKS_DIR = pathlib.Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOKS_DIR.glob("*.ipynb"))
KERNEL_NAME = "drake-safety-test"
DURATION_S = "2.0"
#: Notebooks that must have a code cell tagged "summary".
WITH_SUMMARY = {"01_planar_safety.ipynb", "02_crs_experiment.ipynb"}


@pytest.fixture
def kernel_env(tmp_path, monkeypatch):
    """A kernelspec running sys.executable, found through JUPYTER_PATH; short simulations."""
    jupyter_dir = tmp_path / "jupyter"
    spec_dir = jupyter_dir / "kernels" / KERNEL_NAME
    spec_dir.mkdir(parents=True)
    spec = {
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "drake_safety (tests)",
        "language": "python",
    }
    (spec_dir / "kernel.json").write_text(json.dumps(spec))
    monkeypatch.setenv("JUPYTER_PATH", str(jupyter_dir))
    monkeypatch.setenv("JUPYTER_RUNTIME_DIR", str(tmp_path / "runtime"))
    monkeypatch.setenv("IPYTHONDIR", str(tmp_path / "ipython"))
    monkeypatch.setenv("DRAKE_SAFETY_NOTEBOOK_DURATION", DURATION_S)
    found = KernelSpecManager().get_kernel_spec(KERNEL_NAME)
    assert found.argv[0] == sys.executable
    return KERNEL_NAME


def test_notebooks_exist():
    assert NOTEBOOKS, f"no notebooks in {NOTEBOOKS_DIR}"


def test_notebooks_stored_without_outputs():
    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=4)
        for k, cell in enumerate(nb.cells):
            if cell.cell_type == "code":
                assert not cell.outputs, f"{path.name}: cell {k} is stored with outputs"
                assert cell.execution_count is None, f"{path.name}: cell {k} has a count"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_executes(path, kernel_env):
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=600, kernel_name=kernel_env,
                            resources={"metadata": {"path": str(NOTEBOOKS_DIR)}})
    client.execute()  # raises CellExecutionError if a cell raises

    code_cells = [c for c in nb.cells if c.cell_type == "code"]
    for k, cell in enumerate(code_cells):
        errors = [o for o in cell.outputs if o.output_type == "error"]
        assert not errors, f"{path.name}: code cell {k} raised: {errors[0].get('ename')}"
    summary = [c for c in code_cells if "summary" in c.metadata.get("tags", [])]
    if path.name in WITH_SUMMARY:
        assert summary, f"{path.name}: no code cell tagged 'summary'"
    for cell in summary:
        shown = [o for o in cell.outputs
                 if o.output_type in ("stream", "display_data", "execute_result")]
        assert shown, f"{path.name}: the summary cell produced no output"
