"""The package type-checks with mypy (settings in ``pyproject.toml``), with no ``# type: ignore``."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import cacc_mpc

PACKAGE = Path(cacc_mpc.__file__).parent
ROOT = PACKAGE.parent
IGNORE = re.compile(r"#\s*type:\s*ignore")


def test_no_type_ignore_in_the_package():
    found = [
        f"{path.relative_to(ROOT)}:{number}"
        for path in sorted(PACKAGE.rglob("*.py"))
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1)
        if IGNORE.search(line)
    ]
    assert not found, f"type: ignore in {found}"


def test_mypy_is_clean(tmp_path):
    api = pytest.importorskip("mypy.api", reason="mypy is in the test extra: pip install '.[test]'")
    config = ROOT / "pyproject.toml"
    if not config.is_file():
        pytest.skip("the mypy settings live in the source checkout's pyproject.toml")
    stdout, stderr, status = api.run(
        [str(PACKAGE), "--config-file", str(config), "--cache-dir", str(tmp_path / "mypy_cache"), "--no-pretty"]
    )
    assert status == 0, stdout + stderr
