"""Every notebook in notebooks/ runs top to bottom, with small settings (FLEXCTL_FAST=1).

Each notebook ends with assertions on what it showed, so a run that completes
is a run that checked its claims.
"""

import os
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


def test_notebooks_exist():
    assert len(NOTEBOOKS) >= 1


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path, monkeypatch):
    monkeypatch.setenv("FLEXCTL_FAST", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    # notebooks that read the repository's example files find them here (they run in tmp_path)
    monkeypatch.setenv("FLEXCTL_EXAMPLES", str(Path(__file__).parent.parent / "examples"))
    # the kernel imports the flexctl beside these tests, not another installed copy
    root = str(Path(__file__).parent.parent)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (root, os.environ.get(
        "PYTHONPATH")) if p))
    monkeypatch.chdir(tmp_path)  # the working folder: a notebook must leave nothing in it
    nb = nbformat.read(path, as_version=4)
    assert any("parameters" in c.metadata.get("tags", []) for c in nb.cells), \
        "each notebook has a parameters cell near the top"
    client = NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError if any cell, the final assertions too, fails
    last = [c for c in nb.cells if c.cell_type == "code"][-1]
    assert "assert" in last.source, "the last code cell asserts what the notebook showed"
    assert not any(o.get("output_type") == "error" for c in nb.cells for o in c.get("outputs", []))
    left = sorted(p.name for p in tmp_path.iterdir())
    assert not left, f"the notebook wrote {left} into its working folder (use a temporary folder)"
