"""Every ```python example of README.md and docs/*.md runs, each on its own.

Each block is executed alone (a fresh namespace, so a README snippet must import what it
uses) in a temporary working directory (``out/cache`` and the like land there) with
matplotlib's Agg backend (set by ``conftest.py``). A block preceded by the HTML comment
``<!-- example: slow -->`` is a genuinely long run and is marked slow (``pytest -m slow``);
every other block runs in the default suite as written.
"""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib.pyplot as plt
import pytest

ROOT = Path(__file__).parent.parent
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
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


@pytest.mark.parametrize("code", EXAMPLES)
def test_example_runs_on_its_own(code, tmp_path, monkeypatch, request):
    monkeypatch.chdir(tmp_path)
    where = request.node.callspec.id
    try:
        exec(compile(code, where, "exec"), {"__name__": "__main__"})
    finally:
        plt.close("all")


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
