"""The package's layers (the import-linter contracts in pyproject.toml) and an import graph
without cycles, counting every import statement: at module level, inside a function (a lazy
import) and under ``if TYPE_CHECKING:``."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "cacc_mpc"


def module_files(package_dir: Path) -> dict[str, tuple[Path, bool]]:
    """Dotted module name → (file, is a package ``__init__``) for every ``.py`` below ``package_dir``."""
    modules = {}
    for path in sorted(package_dir.rglob("*.py")):
        parts = list(path.relative_to(package_dir.parent).with_suffix("").parts)
        is_package = parts[-1] == "__init__"
        if is_package:
            parts.pop()
        modules[".".join(parts)] = (path, is_package)
    return modules


def _absolute(module: str, is_package: bool, level: int, target: str | None) -> str:
    """The absolute name of ``from <level dots><target> import ...`` written in ``module``."""
    base = module.split(".") if is_package else module.split(".")[:-1]
    if level > 1:
        base = base[: len(base) - (level - 1)]
    return ".".join([*base, target] if target else base)


def _ancestors(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:k]) for k in range(1, len(parts))]


def import_graph(package_dir: Path) -> dict[str, set[str]]:
    """importer → imported modules of the package, from every import statement of each file.

    ``from pkg import name`` points at ``pkg.name`` when that is a module, else at ``pkg``.
    Importing ``a.b.c`` also runs the ``__init__`` of ``a.b`` (Python imports a module's
    packages first), so an edge to a module adds one to each of its packages that is not
    already a package of the importer.
    """
    modules = module_files(package_dir)
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, (path, is_package) in modules.items():
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Import):
                targets.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = _absolute(name, is_package, node.level, node.module) if node.level else (node.module or "")
                for alias in node.names:
                    sub = f"{base}.{alias.name}"
                    targets.add(sub if sub in modules else base)
        own_packages = {*_ancestors(name), name} if is_package else set(_ancestors(name))
        for target in targets:
            if target not in modules:
                continue  # outside the package
            graph[name].add(target)
            graph[name].update(p for p in _ancestors(target) if p in modules and p not in own_packages)
        graph[name].discard(name)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan, iterative), each
    sorted; a package ``__init__`` and the children it re-exports count only when a child
    imports the ``__init__`` back."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    found: list[list[str]] = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def _write(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return root / "pkg"


def test_the_checker_sees_lazy_type_checking_and_package_init_cycles(tmp_path: Path) -> None:
    package = _write(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/low.py": "def f():\n    from .high import g\n    return g\n",  # lazy, inside a function
            "pkg/high.py": "from .low import f\n",
            "pkg/typed.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .sub.leaf import X\n",
            "pkg/sub/__init__.py": "from .leaf import X\n",
            "pkg/sub/leaf.py": "X = 1\n",
            "pkg/sub/other.py": "from .. import typed\n",
            "pkg/fine.py": "from . import low\nimport pkg.sub.leaf\n",
        },
    )
    graph = import_graph(package)
    assert graph["pkg.low"] == {"pkg.high"}
    assert graph["pkg.typed"] == {"pkg.sub", "pkg.sub.leaf"}  # importing sub.leaf runs sub/__init__
    assert graph["pkg.fine"] == {"pkg.low", "pkg.sub", "pkg.sub.leaf"}
    assert graph["pkg.sub.other"] == {"pkg.typed"}
    # typed → sub.leaf is no cycle by itself; typed → sub (__init__) → leaf, and other is not imported
    assert cycles(graph) == [["pkg.high", "pkg.low"]]
    (package / "sub" / "__init__.py").write_text("from .leaf import X\nfrom . import other\n", encoding="utf-8")
    assert sorted(cycles(import_graph(package))) == [["pkg.high", "pkg.low"], ["pkg.sub", "pkg.sub.other", "pkg.typed"]]


def test_the_package_has_no_import_cycle() -> None:
    found = cycles(import_graph(PACKAGE))
    assert found == [], "import cycles (lazy and TYPE_CHECKING imports included):\n" + "\n".join(
        " <-> ".join(c) for c in found
    )


def _python(code: str, *args: str) -> subprocess.CompletedProcess[str]:
    """``code`` run in a fresh interpreter that imports the package of this checkout."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run(
        [sys.executable, "-c", code, *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120
    )


def test_the_layer_contracts_hold() -> None:
    pytest.importorskip("importlinter", reason="import-linter is not installed (pip install 'cacc-mpc[test]')")
    run = _python(
        "import sys; from importlinter.cli import lint_imports_command; sys.exit(lint_imports_command())",
        "--no-cache",
    )  # reads the contracts of pyproject.toml in ROOT
    assert run.returncode == 0, run.stdout + run.stderr


def test_the_layer_contracts_have_no_exceptions() -> None:
    # every import runs down the layers: no contract ignores an import, and the layers name
    # no module that is gone (lint-imports would not notice a stale name in an ignore list)
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    contracts = config["tool"]["importlinter"]["contracts"]
    assert [c["id"] for c in contracts if c.get("ignore_imports")] == []
    top = next(c for c in contracts if c["id"] == "layers")
    named = {m.strip("() ") for layer in top["layers"] for m in layer.split("|")}
    present = {p.stem for p in (ROOT / "cacc_mpc").glob("*.py")} | {
        p.parent.name for p in (ROOT / "cacc_mpc").glob("*/__init__.py")
    }
    assert named == present - {"__init__"}


def test_lint_imports_counts_lazy_and_type_checking_imports() -> None:
    pytest.importorskip("grimp", reason="import-linter (and its grimp) is not installed")
    # a lazy import inside MPCConfig.__post_init__, and one under `if TYPE_CHECKING:`
    pairs = [
        ("cacc_mpc.controllers.mpc.config", "cacc_mpc.controllers.mpc.solvers"),
        ("cacc_mpc.controllers.base", "cacc_mpc.channel"),
    ]
    run = _python(
        "import grimp, sys; g = grimp.build_graph('cacc_mpc', cache_dir=None); "
        "print(*(g.direct_import_exists(importer=a, imported=b) for a, b in zip(sys.argv[1::2], sys.argv[2::2])))",
        *(name for pair in pairs for name in pair),
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == ["True", "True"]


def test_moved_names_keep_their_old_homes() -> None:
    from cacc_mpc import __version__, channel, freqresp, signals, stability
    from cacc_mpc._version import __version__ as version
    from cacc_mpc.controllers import prediction
    from cacc_mpc.controllers.base import ControllerContext
    from cacc_mpc.controllers.mpc import condensed, config, controller, linear, solvers
    from cacc_mpc.result import INTEGER_SIGNALS, SIGNALS

    assert __version__ == version
    for name in freqresp.__all__:
        if name != "LawConfig":
            assert getattr(stability, name) is getattr(freqresp, name), name
    assert prediction.Plan is channel.Plan
    assert (SIGNALS, INTEGER_SIGNALS) == (signals.SIGNALS, signals.INTEGER_SIGNALS)
    assert (controller.build_qp, controller.weights_of) == (config.build_qp, config.weights_of)
    # the QP's names left the prediction model for condensed (CHANGELOG): one home, no cycle
    assert (solvers.QPOutcome, solvers.QPSolver) == (condensed.QPOutcome, condensed.QPSolver)
    # the config builds what sits above it without importing it
    mpc = config.MPCConfig()
    assert isinstance(mpc.build(ControllerContext(1, 4.1, 0.5, 0.01)), controller.MPCController)
    assert isinstance(mpc.string_transfer_function(0.5, 0.1), linear.SampledStringResponse)
