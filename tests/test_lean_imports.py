"""``import cacc_mpc`` and ``cacc-mpc --help`` import no heavy dependency.

SciPy's statistics, python-control (with matplotlib), pandas and matplotlib cost most of a
fresh process's start (about 2 s of CPU and 170 MB together); they are imported where they
are used. Each check runs in a fresh interpreter, since this test process has imported them
long ago. The CPU time and memory themselves are measured in ``benchmarks/``, not here.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("pandas", "matplotlib", "control", "scipy.stats", "scipy.linalg", "scipy.optimize")
"""Modules neither ``import cacc_mpc`` nor ``cacc-mpc --help`` may load."""


def _loaded_after(code: str) -> list[str]:
    """The modules of :data:`HEAVY` in ``sys.modules`` after ``code`` ran in a fresh interpreter."""
    probe = f"{code}\nimport json, sys\nprint(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))"
    done = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return list(json.loads(done.stdout.strip().splitlines()[-1]))


def test_import_of_the_package_loads_no_heavy_dependency() -> None:
    assert _loaded_after("import cacc_mpc") == []


def test_help_of_the_command_loads_no_heavy_dependency() -> None:
    code = (
        "import contextlib, io, sys\n"
        "sys.argv = ['cacc-mpc', '--help']\n"
        "from _cacc_mpc_entry import main\n"
        "with contextlib.redirect_stdout(io.StringIO()) as out, contextlib.suppress(SystemExit):\n"
        "    main()\n"
        "assert 'reproduce' in out.getvalue(), out.getvalue()\n"
    )
    assert _loaded_after(code) == []


@pytest.mark.parametrize("command", ["docs", "sweep", "study"])
def test_help_of_a_subcommand_loads_no_heavy_dependency(command: str) -> None:
    code = (
        "import contextlib, io\n"
        "from cacc_mpc.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
        f"    main([{command!r}, '--help'])\n"
    )
    assert _loaded_after(code) == []


def test_every_public_name_is_still_importable_and_the_heavy_one_loads_on_use() -> None:
    code = (
        "import cacc_mpc, cacc_mpc.studies as studies\n"
        "for pkg in (cacc_mpc, studies):\n"
        "    for name in pkg.__all__:\n"
        "        getattr(pkg, name)\n"
        "from cacc_mpc.studies import sweep, ensemble_table, STUDIES\n"
        "from cacc_mpc.reports.documents import DOCUMENTS\n"
        "assert DOCUMENTS['paper_reproduction'].module.__name__ == 'cacc_mpc.reports.paper_reproduction'\n"
    )
    # ensemble_table's module needs SciPy's statistics (Clopper–Pearson), the studies pandas
    assert set(_loaded_after(code)) >= {"scipy.stats", "pandas"}


def test_a_missing_name_of_the_studies_package_is_an_attribute_error() -> None:
    import cacc_mpc.studies as studies

    with pytest.raises(AttributeError, match="no_such_study"):
        _ = studies.no_such_study  # type: ignore[attr-defined]
    assert set(studies.__all__) <= set(dir(studies))
