"""The reproduction report: its prose is a template whose numbers are all computed."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from cacc_mpc import reproduction
from cacc_mpc.errors import ConfigError


def test_template_types_no_measured_numbers():
    # every measured number is a ${placeholder}; what is left are settings of the scenarios
    # and tolerances named in the text (0.5 s, −30 m, 4.5 m/s², ...), never a figure with
    # three or more decimals such as the 0.1234 or 1.007 a report would have measured
    text = reproduction.REPORT_TEMPLATE.read_text(encoding="utf-8")
    prose = re.sub(r"\$\{\w+\}", "", text)
    assert not re.findall(r"\d+\.\d{3,}", prose)
    assert "≈" not in prose
    placeholders = reproduction.template_placeholders()
    assert {"oscillation_table", "braking_followers_table", "braking_table", "stability_table"} <= placeholders
    assert all(re.fullmatch(r"[a-z][a-z0-9_]*", name, flags=re.IGNORECASE) for name in placeholders)


def test_reproduction_module_holds_no_prose():
    # the module assembles: apart from docstrings (bare string statements, also those after
    # a constant) no string in it is longer than a message
    tree = ast.parse(Path(reproduction.__file__).read_text(encoding="utf-8"))
    docstrings = {id(node.value) for node in ast.walk(tree) if isinstance(node, ast.Expr)}
    strings = [
        node.value
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings
    ]
    strings += [
        "".join(v.value for v in node.values if isinstance(v, ast.Constant))
        for node in ast.walk(tree)
        if isinstance(node, ast.JoinedStr)
    ]
    assert max(len(s) for s in strings) < 200


def test_write_report_needs_its_template(tmp_path):
    with pytest.raises(ConfigError, match="report template not found"):
        reproduction.write_report(None, tmp_path / "r.md", [], template_path=tmp_path / "missing.md")


def test_every_run_has_a_style_and_the_variants_run_in_braking_only():
    names = {(label, h) for run in reproduction.RUNS for label, _, h, _ in reproduction.controllers_for(run)}
    assert names <= set(reproduction._STYLES)
    osc = {label for label, *_ in reproduction.controllers_for("oscillation_T20")}
    assert not any("spacing_to_parabolic" in label for label in osc)
