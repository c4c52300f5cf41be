"""Every notebook runs top to bottom (stored without outputs, executed here) and shows its figures."""

from __future__ import annotations

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks():
    assert NOTEBOOKS


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_executes_and_is_stored_clean(path):
    nb = nbformat.read(path, as_version=4)
    code = [cell for cell in nb.cells if cell.cell_type == "code"]
    assert all(not cell.get("outputs") for cell in code)
    NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}).execute()
    # a cell that plots shows its figure (a forced non-interactive backend would show none)
    plotting = [cell for cell in code if "= plot_" in cell.source]
    assert plotting
    for cell in plotting:
        assert any("image/png" in out.get("data", {}) for out in cell.outputs), cell.source
