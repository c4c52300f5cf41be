"""Sphinx configuration of the API reference of cacc_mpc (built from the docstrings).

Build: ``python -m sphinx -W --keep-going -b html docs/api OUT`` (``pip install ".[docs]"``);
``tests/test_api_docs.py`` runs exactly this, warnings as errors.

Why Sphinx with autodoc and napoleon rather than mkdocs with mkdocstrings: the docstrings of
the package are reStructuredText. They cross-reference with Sphinx roles (``:class:``,
``:func:``, ``:mod:``, ``:data:``, ``:meth:``, several hundred of them), write equations in
``.. math::`` blocks and a few tables as reST simple tables, and a few functions have
NumPy-style ``Parameters`` sections; Sphinx reads all of it natively, mkdocstrings would
print the roles as text. Two adjustments, both here:

- Plain-text docstrings write an absolute value as ``|x|`` (``|Γ(jω)|``), which reST reads as
  a substitution reference; the package defines no substitutions, so every ``|`` outside a
  literal, a role, a math block or a literal block is escaped before parsing.
- napoleon reads the first line of an attribute's docstring as ``type: description``; the
  attribute docstrings here are prose whose first line often has a colon, so napoleon is
  applied to modules, classes, functions and methods only.
"""

from __future__ import annotations

import bisect
import pkgutil
import re
from pathlib import Path

import cacc_mpc

project = "cacc_mpc"
author = "cacc_mpc contributors"
release = cacc_mpc.__version__
version = release

extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.mathjax"]
root_doc = "index"
exclude_patterns = ["_build"]
html_theme = "alabaster"
html_static_path: list[str] = []

autodoc_default_options = {
    "members": True,
    "show-inheritance": True,
    # document each object once, in the module that defines it: the packages' ``__all__``
    # re-export names from their submodules, which would otherwise be documented twice
    "ignore-module-all": True,
}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_preserve_defaults = True
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False

SOURCE = Path(__file__).parent
NAPOLEON_KINDS = ("module", "class", "exception", "function", "method")
"""The objects whose docstrings napoleon reads (its NumPy-style sections)."""

_LITERAL = re.compile(r"``(?:(?!\n\s*\n).)+?``|:[\w:+-]+:`[^`]*`|`[^`]*`_?", re.S)
"""Spans where ``|`` is literal already: inline literals (also across a line break), roles,
interpreted text."""
_BLOCK_OPENER = re.compile(r"^\s*\.\. (math|code-block|code|highlight|csv-table|list-table)::|::\s*$")


def public_modules() -> list[str]:
    """Every module of the package whose dotted name has no part starting with ``_``."""
    found = ["cacc_mpc"]
    for info in pkgutil.walk_packages(cacc_mpc.__path__, "cacc_mpc."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            found.append(info.name)
    return sorted(found)


def documented_modules() -> set[str]:
    """The modules named by an ``.. automodule::`` directive of the reference's pages."""
    names: set[str] = set()
    for page in SOURCE.glob("*.rst"):
        names.update(re.findall(r"^\.\. automodule:: (\S+)", page.read_text(encoding="utf-8"), re.M))
    return names


def escape_bars(lines: list[str]) -> None:
    """Escape every ``|`` of ``lines`` (in place) outside literals, roles and indented blocks
    (math, code and literal blocks, whose text reST does not parse)."""
    in_block = []
    block_indent: int | None = None
    for line in lines:
        indent = len(line) - len(line.lstrip())
        if block_indent is not None and line.strip() and indent <= block_indent:
            block_indent = None
        in_block.append(block_indent is not None)
        if block_indent is None and _BLOCK_OPENER.search(line):
            block_indent = indent
    text = "\n".join(lines)
    if "|" not in text:
        return
    starts = [0]
    for line in lines:
        starts.append(starts[-1] + len(line) + 1)
    out, last = [], 0

    def escaped(begin: int, end: int) -> str:
        chunk = list(text[begin:end])
        for i, char in enumerate(chunk):
            if char == "|" and not in_block[bisect.bisect_right(starts, begin + i) - 1]:
                chunk[i] = "\\|"
        return "".join(chunk)

    for m in _LITERAL.finditer(text):
        out.append(escaped(last, m.start()))
        out.append(m.group())
        last = m.end()
    out.append(escaped(last, len(text)))
    lines[:] = "".join(out).split("\n")


def _escape_bars(app, what, name, obj, options, lines) -> None:
    escape_bars(lines)


def _missing_modules(app) -> None:
    from sphinx.util import logging

    missing = sorted(set(public_modules()) - documented_modules())
    for name in missing:
        logging.getLogger(__name__).warning(
            "public module %s is in no page of the API reference: add '.. automodule:: %s' to a page of %s",
            name,
            name,
            SOURCE,
        )


def setup(app):
    from sphinx.ext import napoleon

    app.setup_extension("sphinx.ext.napoleon")
    listeners = app.events.listeners["autodoc-process-docstring"]
    for listener in list(listeners):
        if listener.handler is napoleon._process_docstring:
            app.disconnect(listener.id)

    def napoleon_for_code(app, what, name, obj, options, lines):
        if what in NAPOLEON_KINDS:
            napoleon._process_docstring(app, what, name, obj, options, lines)

    app.connect("autodoc-process-docstring", _escape_bars, priority=400)
    app.connect("autodoc-process-docstring", napoleon_for_code, priority=500)
    app.connect("builder-inited", _missing_modules)
    return {"parallel_read_safe": True}
