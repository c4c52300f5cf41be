"""Every ```python example of README.md and docs/*.md runs, each on its own.

Each block is executed alone (a fresh namespace, so a README snippet must import what it
uses) in a temporary working directory (``out/cache`` and the like land there) with
matplotlib's Agg backend (set by ``conftest.py``). A block preceded by the HTML comment
``<!-- example: slow -->`` is a genuinely long run and is marked slow (``pytest -m slow``);
every other block runs in the default suite as written. A block of the README, the tutorial
and the extension page prints what it computed (pasted into a script, a bare expression
shows nothing); the pages written by ``cacc-mpc docs`` are exempt. Blocks with more than a
language in their info string (```` ```python file=... ````, ```` ```python recipe ````, on
``docs/extending.md``) are steps of a recipe that ``tests/test_extending.py`` follows on a
copy of the package, not examples to run here.
"""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib.pyplot as plt
import pytest

ROOT = Path(__file__).parent.parent
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
PRINTING = {"README.md", "tutorial.md", "extending.md"}
"""The hand-written pages, whose every example prints what it computed."""
TUTORIAL_STEPS = ("install", "first run", "compare", "study", "extend")
BLOCK = re.compile(r"(?P<mark><!-- example: slow -->\s*\n)?^```python\n(?P<code>.*?)^```", re.M | re.S)


def examples() -> list:
    found = []
    for doc in DOCUMENTS:
        text = doc.read_text(encoding="utf-8")
        for m in BLOCK.finditer(text):
            line = text.count("\n", 0, m.start("code")) + 1
            marks = [pytest.mark.slow] if m.group("mark") else []
            found.append(pytest.param(m.group("code"), id=f"{doc.name}:{line}", marks=marks))
    return found


EXAMPLES = examples()


def test_the_readme_has_examples():
    assert sum(p.id.startswith("README.md:") for p in EXAMPLES) >= 5


def test_the_tutorial_walks_the_whole_path():
    # install → first run → compare controllers → a study → extend, in that order
    headings = [h.lower() for h in re.findall(r"^## (.+)$", (ROOT / "docs" / "tutorial.md").read_text("utf-8"), re.M)]
    first = [next((i for i, h in enumerate(headings) if step in h), None) for step in TUTORIAL_STEPS]
    assert None not in first and first == sorted(first), headings
    assert sum(p.id.startswith("tutorial.md:") for p in EXAMPLES) >= 5


@pytest.mark.parametrize("code", EXAMPLES)
def test_example_runs_on_its_own(code, tmp_path, monkeypatch, request, capsys):
    monkeypatch.chdir(tmp_path)
    where = request.node.callspec.id
    try:
        exec(compile(code, where, "exec"), {"__name__": "__main__"})
    finally:
        plt.close("all")
    if where.split(":")[0] in PRINTING:
        assert capsys.readouterr().out.strip(), f"{where} prints nothing when pasted into a script"


def test_the_loss_models_are_named_where_a_reader_looks():
    from cacc_mpc.channel import LOSS_MODELS, ChannelConfig

    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    for model in LOSS_MODELS:
        assert f'``"{model}"``' in (ChannelConfig.__doc__ or ""), model
        assert f'`"{model}"`' in readme, model
    # the default is the paper's delay model, and both texts say that it drops nothing
    assert ChannelConfig().loss_model == "delay"
    assert "nothing is dropped" in " ".join((ChannelConfig.__doc__ or "").split())
    assert "drops nothing" in " ".join(readme.split())


# --------------------------------------------------------------------------- the three time gaps

NAMED = [
    *DOCUMENTS,
    *sorted((ROOT / "cacc_mpc" / "reports" / "templates").glob("*.md")),
    *sorted((ROOT / "notebooks").glob("*.ipynb")),
]
"""Where a reader meets the three time gaps (the MPC's page, rewritten on its own, aside)."""
VARIANT = re.compile(
    r"\b(?:min(?:imum)?|smallest)\s+stable\s+(?:time\s+)?gap"  # "min stable gap", "smallest stable gap"
    r"|(?<!analytic )\b(?:min(?:imum)?|smallest)\s+string[- ]stable\s+(?:time\s+)?gap"  # the analytic one says so
    r"|\bsmallest passing time gap(?! in simulation \((?:from the 2nd follower|strict)\))",
    re.I,
)


@pytest.mark.parametrize("path", [p for p in NAMED if p.name != "mpc.md"], ids=lambda p: p.name)
def test_the_three_time_gaps_go_by_their_names(path):
    # the names of cacc_mpc.stability: "analytic minimum string-stable time gap", "smallest
    # passing time gap in simulation (from the 2nd follower)" and "... (strict)"
    text = " ".join(path.read_text(encoding="utf-8").replace("\\n", " ").replace("*", "").split())
    found = [text[max(0, m.start() - 40) : m.end() + 40] for m in VARIANT.finditer(text)]
    assert not found, found


# --------------------------------------------------------------------------- the notebooks' texts

OWN_NOTEBOOKS = (
    "quickstart.ipynb",
    "01_paper_reproduction.ipynb",
    "02_mpc_vs_rule_based.ipynb",
    "04_parameter_study.ipynb",
)
"""The notebooks whose conclusions are printed by cells tagged ``conclusion`` (03 has its own tests)."""
FORMATTED = re.compile(r"print\(\s*f[\"'][^\"']*\{")


def _notebook(name: str):
    import nbformat

    return nbformat.read(ROOT / "notebooks" / name, as_version=4)


@pytest.mark.parametrize("name", OWN_NOTEBOOKS)
def test_notebook_conclusions_are_printed_from_their_numbers(name):
    # a cell tagged "conclusion" prints sentences formatted from computed values, and every
    # conclusion cell comes after the cell that computes what it reads
    cells = [c for c in _notebook(name).cells if c.cell_type == "code"]
    conclusions = [i for i, c in enumerate(cells) if "conclusion" in c.metadata.get("tags", [])]
    assert conclusions, f"{name} has no conclusion cell"
    for i in conclusions:
        assert FORMATTED.search(cells[i].source), cells[i].source
        assert i > 0
    # the texts send the reader to the printed sentences instead of typing a verdict
    typed = ["None collides", "stay below 1", "overlap", "never acts", "matches the published", "moves to larger h"]
    for cell in _notebook(name).cells:
        if cell.cell_type == "markdown":
            assert not [t for t in typed if t in cell.source], cell.source


def test_the_quickstart_runs_the_mpc():
    code = "\n".join(c.source for c in _notebook("quickstart.ipynb").cells if c.cell_type == "code")
    assert "('mpc', 0.6)" in code and "measured gap" in code


def test_notebook_02_drops_messages_and_says_so():
    import numpy as np

    from cacc_mpc.channel import ChannelConfig

    nb = _notebook("02_mpc_vs_rule_based.ipynb")
    code = "\n".join(c.source for c in nb.cells if c.cell_type == "code")
    model = re.search(r"^LOSS_MODEL = \"(\w+)\"", code, re.M)
    assert model and "loss_model=LOSS_MODEL" in code
    # the model drops: at PL = 0.3 about 30 % of 10 000 messages never arrive
    send_s = np.arange(10_000) * 0.1
    arrival_s = ChannelConfig(loss_model=model[1], loss_probability=0.3).arrival_times_s(
        send_s, np.random.default_rng(0)
    )
    assert 0.27 < np.isinf(arrival_s).mean() < 0.33
    text = " ".join(c.source for c in nb.cells if c.cell_type == "markdown")
    assert f'`"{model[1]}"`: a lost message is dropped for good' in text and '`"delay"`, drops nothing' in text
