"""The reports wing: its core (tables, templates with checked claims), the shipped templates and
the documents' registry behind ``cacc-mpc docs``."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from cacc_mpc import reproduction
from cacc_mpc.errors import ConfigError
from cacc_mpc.reports import markdown
from cacc_mpc.reports.markdown import Claims, ReportClaimError, fill, markdown_rows, markdown_table


def test_markdown_rows_and_table_by_hand():
    assert markdown_rows(["a", "b"], [[1, "x"], [2.5, None]]) == "| a | b |\n|---|---|\n| 1 | x |\n| 2.5 | None |"
    table = pd.DataFrame({"run": ["r1", "r2"], "v": [0.123456, math.nan]})
    # floats to 4 significant digits, NaN as an en dash
    assert markdown_table(table) == "| run | v |\n|---|---|\n| r1 | 0.1235 |\n| r2 | – |"


def test_old_homes_of_the_core_names():
    assert reproduction.markdown_rows is markdown_rows
    assert reproduction.markdown_table is markdown_table
    assert reproduction.ReportClaimError is ReportClaimError
    assert issubclass(ReportClaimError, RuntimeError)


def test_fill_checks_claims_before_substituting():
    claims = Claims()
    claims.claim(True, "holds")
    assert fill("gap ${g} m, $$5", {"g": "6.07"}, claims=claims) == "gap 6.07 m, $5"
    claims.claim(False, "the CACC brakes later")
    claims.claim(False, "Ploeg keeps 5 m")
    with pytest.raises(ReportClaimError, match="the CACC brakes later; Ploeg keeps 5 m"):
        fill("gap ${g} m", {"g": "6.07"}, claims=claims)


def test_fill_names_a_missing_value_and_a_bad_placeholder():
    with pytest.raises(ConfigError, match="unknown placeholder 'h'"):
        fill("${g} and ${h}", {"g": "1"}, "t.md")
    with pytest.raises(ConfigError, match=r"invalid placeholder '\$5' on line 2"):
        fill("a\ncosts $5", {}, "t.md")


def test_unknown_template_names_the_shipped_ones():
    with pytest.raises(ConfigError, match=r"no report template 'nope.md'.*paper_reproduction.md"):
        markdown.template_path("nope.md")


def test_every_template_ships_as_package_data():
    # what a non-editable install sees: the templates read through importlib.resources
    from importlib import resources

    folder = resources.files("cacc_mpc.reports") / "templates"
    names = sorted(entry.name for entry in folder.iterdir() if entry.name.endswith(".md"))
    assert names == ["detailed_plant.md", "mpc.md", "paper_reproduction.md"]
    for name in names:
        text = (folder / name).read_text(encoding="utf-8")
        assert markdown.placeholders(text, name), name  # each has computed numbers
    assert reproduction.REPORT_TEMPLATE == markdown.template_path("paper_reproduction.md")
    assert "cacc_mpc/reports/templates" in reproduction.REPORT_TEMPLATE.as_posix()


def test_package_data_declares_the_templates():
    from pathlib import Path

    import tomllib

    config = tomllib.loads((Path(__file__).resolve().parent.parent / "pyproject.toml").read_text(encoding="utf-8"))
    assert "templates/*.md" in config["tool"]["setuptools"]["package-data"]["cacc_mpc.reports"]
