"""The API reference (``docs/api``, Sphinx autodoc + napoleon) builds with warnings as errors
and covers every public module of the package.

The build is the one CI and a user run: ``python -m sphinx -W --keep-going -b html docs/api
OUT`` in a fresh process (its own imports, as from a fresh ``pip install ".[test]"``), into a
temporary folder; a docstring that reST cannot parse (an unclosed literal, a table whose text
runs into the column margin, a section napoleon cannot read) fails it and is printed.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent
SOURCE = ROOT / "docs" / "api"


def _conf():
    spec = importlib.util.spec_from_file_location("cacc_mpc_api_conf", SOURCE / "conf.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_public_module_has_a_page():
    conf = _conf()
    public = conf.public_modules()
    assert "cacc_mpc.controllers.mpc.controller" in public and "cacc_mpc._version" not in public
    assert set(public) - conf.documented_modules() == set()


@pytest.mark.parametrize(
    ("docstring", "expected"),
    [
        # an absolute value in prose is text, not a substitution reference
        (["|Γ(jω)| ≤ 1 for all ω"], [r"\|Γ(jω)\| ≤ 1 for all ω"]),
        # inline literals (also across a line break) and roles keep their bars
        (["``--executor serial|processes", "|dask`` or |x|"], ["``--executor serial|processes", r"|dask`` or \|x\|"]),
        ([":math:`|x|` and |y|"], [r":math:`|x|` and \|y\|"]),
        # a math block and a literal block are not parsed by reST
        (
            [".. math::", "", r"   \|\Gamma\|_\infty", "after |a|"],
            [".. math::", "", r"   \|\Gamma\|_\infty", r"after \|a\|"],
        ),
        (["Usage::", "", "   a | b", "", "b |c|"], ["Usage::", "", "   a | b", "", r"b \|c\|"]),
    ],
)
def test_bars_are_escaped_outside_literals(docstring, expected):
    lines = list(docstring)
    _conf().escape_bars(lines)
    assert lines == expected


def test_the_reference_builds_without_warnings(tmp_path):
    pytest.importorskip("sphinx")
    out = tmp_path / "html"
    build = subprocess.run(
        [
            sys.executable,
            "-m",
            "sphinx",
            "-W",
            "--keep-going",
            "-q",
            "-b",
            "html",
            "-d",
            str(tmp_path / "doctrees"),
            str(SOURCE),
            str(out),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert build.returncode == 0, build.stderr[-6000:]
    assert not build.stderr.strip(), build.stderr[-6000:]
    # every module got its section, and an equation of a docstring became MathJax
    page = (out / "analysis.html").read_text(encoding="utf-8")
    assert 'id="module-cacc_mpc.stability"' in page
    assert r"\Gamma(s) = \frac{s+\lambda}" in page
    listed = (Path(__file__).parents[1] / "docs" / "api" / "controllers.rst").read_text(encoding="utf-8")
    assert (out / "controllers.html").read_text(encoding="utf-8").count('id="module-') == listed.count(
        ".. automodule::"
    )
