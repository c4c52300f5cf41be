"""Every notebook runs top to bottom (stored without outputs, executed here) and shows its figures.

The notebooks import the package and define no logic of their own (no ``def``, ``class`` or
``lambda`` in a code cell); every cell that draws ends with ``plt.show()`` (or assigns a
``plot_*`` call) and must come back with a PNG, which a forced non-interactive backend would
not give.

Each notebook runs in its own kernel (a process of its own), so the notebooks are executed
side by side, one per core (at most :data:`WORKERS`), longest first; the threads here only
wait on their kernels. A notebook that fails fails its own test with the kernel's traceback.
"""

from __future__ import annotations

import os
import re
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))
EXPECTED = {
    "01_paper_reproduction.ipynb",
    "02_mpc_vs_rule_based.ipynb",
    "03_solve_time_budget.ipynb",
    "04_parameter_study.ipynb",
    "quickstart.ipynb",
}
DEFINITION = re.compile(r"^\s*(def|class|async def)\s|\blambda\b", re.M)
LONGEST_FIRST = ("02_mpc_vs_rule_based.ipynb", "01_paper_reproduction.ipynb", "03_solve_time_budget.ipynb")
"""The notebooks that take longest (about 34, 20 and 14 s on two cores), started first so that
the short ones fill the gaps."""
WORKERS = max(1, min(len(NOTEBOOKS), os.cpu_count() or 1))


def _execute(path: Path) -> nbformat.NotebookNode:
    nb = nbformat.read(path, as_version=4)
    NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}).execute()
    return nb


@pytest.fixture(scope="module")
def executed(request):
    """Notebook name → a future of the executed notebook: every notebook whose test was
    selected, started at once."""
    wanted = {
        item.callspec.params["path"].name
        for item in request.session.items
        if getattr(item, "originalname", "") == "test_notebook_executes_and_shows_its_figures"
        and Path(str(item.path)).resolve() == Path(__file__).resolve()
    }
    order = sorted(NOTEBOOKS, key=lambda p: (LONGEST_FIRST.index(p.name) if p.name in LONGEST_FIRST else 99, p.name))
    pool = ThreadPoolExecutor(max_workers=WORKERS, thread_name_prefix="notebook")
    try:
        yield {path.name: pool.submit(_execute, path) for path in order if path.name in wanted}
    finally:  # an interrupted or failed session does not start the notebooks still waiting
        pool.shutdown(wait=True, cancel_futures=True)


def test_there_are_the_notebooks():
    assert {p.name for p in NOTEBOOKS} >= EXPECTED


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_is_stored_clean_and_defines_no_logic(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    code = [cell for cell in nb.cells if cell.cell_type == "code"]
    assert code and any(cell.cell_type == "markdown" for cell in nb.cells)
    for cell in code:
        assert not cell.get("outputs") and cell.get("execution_count") is None, cell.source
        assert not DEFINITION.search(cell.source), cell.source
    assert any("import cacc_mpc" in cell.source or "from cacc_mpc" in cell.source for cell in code)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_executes_and_shows_its_figures(path, executed):
    nb = executed[path.name].result()  # re-raises the notebook's CellExecutionError
    code = [cell for cell in nb.cells if cell.cell_type == "code"]
    # a cell that plots shows its figure (a forced non-interactive backend would show none)
    plotting = [cell for cell in code if "= plot_" in cell.source or "plt.show()" in cell.source]
    assert plotting
    for cell in plotting:
        assert any("image/png" in out.get("data", {}) for out in cell.outputs), cell.source
