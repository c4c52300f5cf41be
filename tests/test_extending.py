"""``docs/extending.md``'s controller recipe, followed literally on a copy of the package.

The page's blocks carry what to do with them in their info string: ```` ```python
file=PATH ```` is a new file, ```` ```python append=PATH ```` lines appended to a file,
```` ```python recipe ```` code and ```` ```bash recipe ```` commands run in the copy once the
files are in place (``python`` being this interpreter). The package and its tests are
copied into a temporary folder, so the registration happens there and never in this
process (the registries are global: a law registered here would change every other test's
list of controllers). The copy must then list the new law among the registered
controllers, in the manoeuvre suite (``cacc_mpc.maneuvers.suite_controllers``, which
``tests/test_maneuvers.py`` reads) and as a ``registered_controller`` case of
``tests/test_properties.py`` (``tests/conftest.py``), whose property test passes for it.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent
PAGE = ROOT / "docs" / "extending.md"
BLOCK = re.compile(r"^```(?P<lang>\w+) (?P<info>[^\n]+)\n(?P<code>.*?)^```", re.M | re.S)
NAME = "milanes_acc"
"""The registered name of the page's example law."""


def recipe_blocks() -> list[tuple[str, str, str]]:
    """(language, info, code) of every block of the page with an info string after its language."""
    return [(m["lang"], m["info"].strip(), m["code"]) for m in BLOCK.finditer(PAGE.read_text(encoding="utf-8"))]


def _run(args: list[str], cwd: Path) -> str:
    env = {**os.environ, "PYTHONPATH": str(cwd), "MPLBACKEND": "Agg", "CACC_MPC_PROPERTY_EXAMPLES": "6"}
    done = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, f"{shlex.join(args)}\n{done.stdout[-4000:]}\n{done.stderr[-4000:]}"
    return done.stdout


@pytest.fixture(scope="module")
def followed(tmp_path_factory):
    """The copy with the recipe applied, and what each of its runnable blocks printed."""
    repo = tmp_path_factory.mktemp("extended")
    shutil.copytree(ROOT / "cacc_mpc", repo / "cacc_mpc", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "tests", repo / "tests", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", repo / "pyproject.toml")
    printed = []
    for lang, info, code in recipe_blocks():
        key, _, value = info.partition("=")
        if key == "file":
            assert not (repo / value).exists(), f"the recipe's new file {value} exists already"
            (repo / value).write_text(code, encoding="utf-8")
        elif key == "append":
            with (repo / value).open("a", encoding="utf-8") as f:
                f.write(code)
        elif (lang, key) == ("python", "recipe"):
            printed.append(_run([sys.executable, "-c", code], repo))
        elif (lang, key) == ("bash", "recipe"):
            for line in code.strip().splitlines():
                args = shlex.split(line)
                args = [sys.executable if a == "python" else a for a in args]
                printed.append(_run([*args, "-p", "no:cacheprovider"], repo))
        else:
            raise AssertionError(f"a block of {PAGE.name} says {lang} {info!r}: file=, append= or recipe?")
    return repo, printed


def test_the_page_has_the_whole_recipe():
    kinds = [(lang, info.partition("=")[0]) for lang, info, _ in recipe_blocks()]
    assert kinds == [("python", "file"), ("python", "append"), ("python", "recipe"), ("bash", "recipe")]
    # the example law is not in the package: the recipe adds it
    assert not (ROOT / "cacc_mpc" / "controllers" / "milanes_acc.py").exists()
    from cacc_mpc.controllers import available_controllers

    assert NAME not in available_controllers()


def test_the_recipe_registers_a_law_the_suites_pick_up(followed):
    repo, printed = followed
    usage, properties, maneuver_tests = printed
    assert "registered: True | in the manoeuvre suite: True" in usage
    assert f"{NAME} passes " in usage and " of 13 regression manoeuvres" in usage
    assert f"controllers imposed, {NAME}, {NAME}, {NAME}" in usage  # the oscillation of 4 cars
    # the property test ran for the new law, and passed (the command's exit status)
    assert re.search(r"\b1 passed\b", properties), properties
    # tests/test_maneuvers.py parametrises its per-law tests with it
    assert f"[{NAME}]" in maneuver_tests
    # the command line lists it with the first line of its config's docstring
    listing = _run([sys.executable, "-m", "cacc_mpc", "controllers"], repo)
    line = next(row for row in listing.splitlines() if row.startswith(NAME))
    assert "h = 1.1" in line and "Milanés & Shladover 2014" in line


def test_the_law_computes_the_published_equation(followed):
    # a_des = k1 (R − d_min − h v) + k2 Ṙ with k1 = 0.23 1/s², k2 = 0.07 1/s: 25 m/s (set speed 40 m/s,
    # so that the cruise law k (v_set − v) = 0.3·15 = 4.5 m/s² caps nothing) at
    # R = 40 m, Ṙ = −2 m/s, h = 1.1 s, d_min = 2 m gives 0.23·(40 − 2 − 27.5) − 0.14 = 2.275
    # m/s², clipped to a_max; at R = 30 m: 0.23·0.5 − 0.14 = −0.025 m/s²
    repo, _ = followed
    code = """
from cacc_mpc.controllers import controller_config
from cacc_mpc.controllers.base import ControllerContext, Observation
config = controller_config("milanes_acc")
law = config.build(ControllerContext(1, 4.1, 0.5, 0.01))
for gap in (40.0, 30.0):
    law.reset()
    obs = Observation(time_s=1.0, speed_mps=25.0, range_m=gap, range_rate_mps=-2.0, set_speed_mps=40.0, target_id=0)
    print(law.step(obs).accel_mps2, config.accel_max_mps2, config.standstill_gap_m)
"""
    rows = [[float(x) for x in line.split()] for line in _run([sys.executable, "-c", code], repo).split("\n") if line]
    (far, a_max, d_min), (near, _, _) = rows
    assert d_min == 2.0
    assert far == pytest.approx(min(0.23 * (40.0 - 2.0 - 1.1 * 25.0) + 0.07 * -2.0, a_max), abs=1e-12)
    assert near == pytest.approx(0.23 * (30.0 - 2.0 - 1.1 * 25.0) - 0.14, abs=1e-12)
    assert near == pytest.approx(-0.025, abs=1e-12)
