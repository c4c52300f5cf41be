"""The one way a document of ``docs/`` is written: Markdown tables, and a template whose
``${name}`` placeholders are filled with computed values after the claims of its prose have
been checked.

A template is prose with a placeholder for every number (:class:`string.Template` syntax,
``$$`` for a dollar sign). The templates ship with the package (``cacc_mpc/reports/templates``,
package data) and are read through :mod:`importlib.resources`, so they are there after a
non-editable ``pip install``. A qualitative statement the prose makes ("the CACC brakes
later than the ACC") is a :class:`Claims` entry; :meth:`Claims.check` raises
:class:`ReportClaimError` listing every statement that no longer holds, before anything is
written.
"""

from __future__ import annotations

import math
import string
from collections.abc import Iterable, Sequence
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import CaccError, ConfigError

__all__ = [
    "Claims",
    "ReportClaimError",
    "fill",
    "markdown_rows",
    "markdown_table",
    "placeholders",
    "read_template",
    "template_names",
    "template_path",
    "write_text",
]


class ReportClaimError(CaccError, RuntimeError):
    """A qualitative statement of the report's template does not hold for the runs."""


def markdown_rows(header: Sequence[object], rows: Iterable[Sequence[object]]) -> str:
    """A GitHub Markdown table of ``rows`` under ``header``, each cell as ``str`` gives it."""
    lines = ["| " + " | ".join(str(x) for x in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(x) for x in row) + " |" for row in rows]
    return "\n".join(lines)


def markdown_table(table: pd.DataFrame) -> str:
    """The table as GitHub Markdown: floats with 4 significant digits, NaN as "–"."""
    cols = list(table.columns)

    def cell(v: object) -> str:
        if isinstance(v, float | np.floating):
            return f"{v:.4g}" if math.isfinite(v) else "–"
        return str(v)

    return markdown_rows(cols, [[cell(row[c]) for c in cols] for _, row in table.iterrows()])


def template_names() -> list[str]:
    """The file names of the shipped templates (``paper_reproduction.md``, ...)."""
    folder = resources.files(__package__) / "templates"
    return sorted(entry.name for entry in folder.iterdir() if entry.name.endswith(".md"))


def template_path(name: str) -> Path:
    """The file of the shipped template ``name`` (e.g. ``"mpc.md"``).

    Raises :class:`ConfigError` naming the shipped ones if there is no such template.
    """
    entry = resources.files(__package__) / "templates" / name
    if not entry.is_file():
        raise ConfigError(f"no report template {name!r}; the package ships {', '.join(template_names())}")
    return Path(str(entry)).resolve()


def read_template(name: str) -> str:
    """The text of the shipped template ``name``."""
    return template_path(name).read_text(encoding="utf-8")


def placeholders(text: str, source: str = "template") -> set[str]:
    """The ``${name}`` placeholders of a template text.

    Raises :class:`ConfigError` with the line if a ``$`` starts no valid placeholder.
    """
    template = string.Template(text)
    names = set()
    for match in template.pattern.finditer(text):
        if match.group("invalid") is not None:
            line = text.count("\n", 0, match.start()) + 1
            snippet = text[match.start() : match.start() + 12].split("\n")[0]
            raise ConfigError(
                f"the report template {source!r} has an invalid placeholder {snippet!r} on line {line} "
                "(placeholders are ${name}; write $$ for a dollar sign)"
            )
        names.add(match.group("braced") or match.group("named"))
    names.discard(None)
    return names


class Claims:
    """The qualitative statements of a document's prose, each checked against the numbers."""

    def __init__(self) -> None:
        self.failed: list[str] = []

    def claim(self, holds: bool, statement: str) -> None:
        """Record ``statement`` as failed unless ``holds``."""
        if not holds:
            self.failed.append(statement)

    def check(self) -> None:
        """Raise :class:`ReportClaimError` listing every failed statement (if any)."""
        if self.failed:
            raise ReportClaimError("the report's prose no longer holds: " + "; ".join(self.failed))


def fill(text: str, values: dict[str, str], source: str = "template", claims: Claims | None = None) -> str:
    """The template ``text`` with every placeholder replaced by ``values``.

    ``claims`` are checked first (:class:`ReportClaimError`); a placeholder ``values`` lacks
    is a :class:`ConfigError` naming it and the template.
    """
    if claims is not None:
        claims.check()
    placeholders(text, source)
    try:
        return string.Template(text).substitute(values)
    except KeyError as err:
        raise ConfigError(f"the report template {source} uses an unknown placeholder {err}") from None


def write_text(path: Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path``, making its folder; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path
