"""Parameter studies: sweeps over scenario, controller and channel settings, and built-in studies.

- :func:`sweep` — every grid point × seed of a scenario or factory simulated once, serially,
  on local processes or on Dask, cached run by run (resumable), one table row per run;
- :mod:`.grid` — the grid names and the command line's value syntax;
- :mod:`.measures` — the named metrics a sweep records;
- :mod:`.plots` — heatmaps and line plots of a sweep table;
- built-in studies with their figures: :func:`min_stable_time_gap_vs_latency`,
  :func:`braking_vs_mu_and_h`, :func:`tradeoff`;
- :mod:`.ensemble` — statistics over seeds of a sweep table: collision counts with their
  Clopper–Pearson interval, gap percentiles, worst and mean string gains;
- :mod:`.search` — the one smallest-passing search (grid rule or bisection, many searches per
  sweep) and :func:`run_scenarios`, a sweep over a list of scenarios;
- :func:`simulate_all` — whole results of a list of scenarios on the same executors;
- :mod:`.paper_runs` — the paper's runs of the comparison (``cacc-mpc reproduce``) through it;
- :mod:`.validation_runs` — the MPC's tuning set (the paper's runs) and its validation set.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .builtin import (
        QUICK,
        STUDIES,
        StudyResult,
        braking_vs_mu_and_h,
        min_stable_time_gap_vs_latency,
        oscillation_at_latency,
        tradeoff,
    )
    from .ensemble import clopper_pearson, ensemble_table
    from .grid import GridSpec, parse_values
    from .measures import METRICS, MetricContractError, MetricSpec, default_metrics
    from .runner import EXECUTORS, STATUSES, SweepInterrupted, run_task, simulate_all, sweep
    from .scheduler import DEFAULT_CONNECT_TIMEOUT_S, SchedulerError
    from .search import run_scenarios, smallest_passing, smallest_passing_search
    from .validation_runs import TUNING_RUNS, VALIDATION_RUNS, NamedRun

__all__ = [
    "DEFAULT_CONNECT_TIMEOUT_S",
    "EXECUTORS",
    "METRICS",
    "QUICK",
    "STATUSES",
    "STUDIES",
    "TUNING_RUNS",
    "VALIDATION_RUNS",
    "GridSpec",
    "MetricContractError",
    "MetricSpec",
    "NamedRun",
    "SchedulerError",
    "StudyResult",
    "SweepInterrupted",
    "braking_vs_mu_and_h",
    "clopper_pearson",
    "default_metrics",
    "ensemble_table",
    "min_stable_time_gap_vs_latency",
    "oscillation_at_latency",
    "parse_values",
    "run_scenarios",
    "run_task",
    "simulate_all",
    "smallest_passing",
    "smallest_passing_search",
    "sweep",
    "tradeoff",
]

_LAZY = {
    "DEFAULT_CONNECT_TIMEOUT_S": "scheduler",
    "EXECUTORS": "runner",
    "GridSpec": "grid",
    "METRICS": "measures",
    "MetricContractError": "measures",
    "MetricSpec": "measures",
    "NamedRun": "validation_runs",
    "QUICK": "builtin",
    "STATUSES": "runner",
    "STUDIES": "builtin",
    "SchedulerError": "scheduler",
    "StudyResult": "builtin",
    "SweepInterrupted": "runner",
    "TUNING_RUNS": "validation_runs",
    "VALIDATION_RUNS": "validation_runs",
    "braking_vs_mu_and_h": "builtin",
    "clopper_pearson": "ensemble",
    "default_metrics": "measures",
    "ensemble_table": "ensemble",
    "min_stable_time_gap_vs_latency": "builtin",
    "oscillation_at_latency": "builtin",
    "parse_values": "grid",
    "run_scenarios": "search",
    "run_task": "runner",
    "simulate_all": "runner",
    "smallest_passing": "search",
    "smallest_passing_search": "search",
    "sweep": "runner",
    "tradeoff": "builtin",
}
"""Public name → the submodule that defines it. A name is imported on first use (PEP 562), so
``import cacc_mpc.studies.cli`` or a worker process that unpickles a run's task does not import
every study (SciPy's statistics, pandas) with it."""


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # the next lookup is a plain module attribute
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
