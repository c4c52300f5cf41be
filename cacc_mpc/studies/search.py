"""The smallest value of a grid that passes a test, and lists of scenarios run through a sweep.

One search for every "smallest passing time gap" of the package (the built-in study
:func:`~cacc_mpc.studies.min_stable_time_gap_vs_latency` and the MPC report's latency × loss
table): :func:`smallest_passing_search`, with the answer defined by :func:`smallest_passing`
— the smallest grid value from which every larger one passes (inf when the largest fails).

- ``bisect=False`` evaluates every grid value and applies that rule exactly: a pass below a
  failure does not count, no monotonicity is assumed.
- ``bisect=True`` assumes that a larger value passes whenever a smaller one does, and finds
  the same value in ⌈log₂(n + 1)⌉ evaluations per search instead of n: the largest value
  first (when it fails the answer is inf), then the halving of the bracket [last failure,
  first pass]. Under the assumption the answer equals the exact rule's.

Many searches run together: each round gathers the next point of every unfinished search and
hands them to ``evaluate`` as one batch, so a sweep over the batch keeps every worker busy.
:func:`run_scenarios` is that sweep for a list of arbitrary scenarios (not a Cartesian grid).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Hashable, Sequence
from typing import TYPE_CHECKING, Any, TypeVar

from ..errors import ConfigError
from ..scenario import Scenario
from .runner import sweep

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["run_scenarios", "smallest_passing", "smallest_passing_search"]

K = TypeVar("K", bound=Hashable)
Verdict = tuple[bool, str]
"""(passed, why not): the reason is "" for a pass."""


def smallest_passing(values: Sequence[float], passed: Sequence[bool]) -> float:
    """The smallest value from which every larger one passes; inf when the largest fails.

    ``values`` sorted ascending, ``passed`` aligned with them. This needs no monotonicity
    (unlike a bisection): a pass below a failure does not count.
    """
    best = math.inf
    for value, ok in sorted(zip(values, passed, strict=True), reverse=True):
        if not ok:
            break
        best = value
    return best


def smallest_passing_search(
    keys: Sequence[K],
    grid: Sequence[float],
    evaluate: Callable[[list[tuple[K, float]]], Sequence[Verdict]],
    *,
    bisect: bool = True,
) -> dict[K, tuple[float, str]]:
    """For every search ``key``: (the smallest passing value of ``grid``, why the grid value
    just below it fails — "below the grid" when it is the grid's first, the largest value's
    reason when none passes).

    ``evaluate(points)`` gets a batch of (key, value) pairs and returns one (passed, why)
    per pair, in order. See the module docstring for ``bisect``.
    """
    values = sorted(float(v) for v in grid)
    if not values:
        raise ConfigError("grid is empty: nothing to search")
    if len(set(values)) != len(values):
        raise ConfigError(f"grid repeats a value: {values}")
    keys = list(dict.fromkeys(keys))

    def run(points: list[tuple[K, int]]) -> list[Verdict]:
        verdicts = list(evaluate([(k, values[i]) for k, i in points]))
        if len(verdicts) != len(points):
            raise ConfigError(f"evaluate returned {len(verdicts)} verdicts for {len(points)} points")
        return verdicts

    found: dict[K, tuple[float, str]] = {}
    if not bisect:
        verdicts = run([(k, i) for k in keys for i in range(len(values))])
        for j, key in enumerate(keys):
            mine = verdicts[j * len(values) : (j + 1) * len(values)]
            best = smallest_passing(values, [ok for ok, _ in mine])
            if math.isinf(best):
                found[key] = (best, mine[-1][1])
            else:
                i = values.index(best)
                found[key] = (best, mine[i - 1][1] if i else "below the grid")
        return found
    # bracket (lo, hi): values[lo] fails (lo = -1: below the grid), values[hi] passes
    top = run([(k, len(values) - 1) for k in keys])
    brackets: dict[K, list[Any]] = {}
    for key, (ok, why) in zip(keys, top, strict=True):
        if ok:
            brackets[key] = [-1, len(values) - 1, "below the grid"]
        else:
            found[key] = (math.inf, why)
    while brackets:
        pending = [k for k, (lo, hi, _) in brackets.items() if hi - lo > 1]
        for key in [k for k in brackets if k not in pending]:
            _, hi, why = brackets.pop(key)
            found[key] = (values[hi], why)
        if not pending:
            break
        points = [(k, (brackets[k][0] + brackets[k][1]) // 2) for k in pending]
        for (key, mid), (ok, why) in zip(points, run(points), strict=True):
            if ok:
                brackets[key][1] = mid
            else:
                brackets[key][0], brackets[key][2] = mid, why
    return {k: found[k] for k in keys}


def _case(cases: tuple[Scenario, ...], case: int = 0) -> Scenario:
    return cases[case]


def run_scenarios(cases: Sequence[Scenario], *, seeds: Any = (0,), **sweep_options: Any) -> pd.DataFrame:
    """Every scenario of ``cases`` × ``seeds`` through :func:`~cacc_mpc.studies.sweep` (its
    cache, executors and progress; ``sweep_options`` are passed on): one row per run, column
    ``case`` the index into ``cases``, ordered case by case, seed by seed."""
    cases = tuple(cases)
    if not cases:
        raise ConfigError("cases is empty: no scenario to run")
    for k, sc in enumerate(cases):
        if not isinstance(sc, Scenario):
            raise ConfigError(f"cases[{k}] must be a Scenario, got {type(sc).__name__}")
    return sweep(functools.partial(_case, cases), {"case": list(range(len(cases)))}, seeds=seeds, **sweep_options)
