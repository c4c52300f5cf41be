"""The runs of the paper comparison (``cacc-mpc reproduce``, ``docs/paper_reproduction.md``):
each of the paper's named runs (:data:`cacc_mpc.paper.PAPER_RUNS`) for each of its controllers
(:func:`cacc_mpc.paper.controllers_for`), simulated through the sweep's executors
(:func:`~cacc_mpc.studies.runner.simulate_all`: serial, processes or Dask).

A :class:`Run` keeps the whole result, since the figures, the reaction times and the traces
behind the report's claims need every signal, not only the scalar metrics of a sweep row.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from .. import paper, scenarios
from ..controllers import controller_config
from ..errors import ConfigError
from ..result import Result
from ..scenario import Scenario
from .runner import simulate_all

__all__ = ["RUNS", "Job", "Run", "comparison_jobs", "job_scenario", "paper_scenario", "run_all", "run_jobs"]


@dataclass(frozen=True)
class Run:
    """One run of the comparison and its result (``controller`` is the label of the
    :data:`cacc_mpc.paper.ControllerSpec`)."""

    run: str
    controller: str
    time_gap_s: float
    result: Result


def paper_scenario(run_name: str, controller: Any, time_gap_s: float | None = None, **fields: Any) -> Scenario:
    """The scenario of the paper's run ``run_name`` (:data:`cacc_mpc.paper.PAPER_RUNS`) for
    ``controller``; ``fields`` as the scenario factories take them (``duration_s``, ``plant``)."""
    if run_name not in paper.PAPER_RUNS:
        raise ConfigError(f"run must be one of {', '.join(paper.PAPER_RUNS)}, got {run_name!r}")
    spec = paper.PAPER_RUNS[run_name]
    if spec.period_s is None:  # a braking run
        return scenarios.paper_braking(spec.mu, controller, time_gap_s, **fields)
    return scenarios.paper_oscillation(spec.period_s, controller, time_gap_s, **fields)


def _factory(run_name: str) -> Callable[[Any, float | None], Scenario]:
    return functools.partial(paper_scenario, run_name)


RUNS: dict[str, Callable[[Any, float | None], Scenario]] = {name: _factory(name) for name in paper.PAPER_RUNS}
"""run name → (controller config, time gap) → scenario, for each of the paper's runs."""

Job = tuple[str, str, str, float, dict[str, Any], dict[str, Any]]
"""(run name, label, registered controller, time gap [s], config fields, scenario fields)."""


def job_scenario(job: Job) -> Scenario:
    """The scenario of ``job``."""
    run_name, _label, name, h, config_fields, scenario_fields = job
    return paper_scenario(run_name, controller_config(name, time_gap_s=h, **config_fields), None, **scenario_fields)


def run_jobs(
    jobs: list[Job], progress: Callable[[str], None] | None = None, workers: int = 1, executor: str | None = None
) -> list[Run]:
    """Simulate ``jobs`` and return their runs in the same order.

    ``executor`` one of the sweep's (:data:`~cacc_mpc.studies.runner.EXECUTORS`); None runs
    them here when ``workers`` is 1, else in ``workers`` processes (the runs are
    deterministic: the results are the same). Every scenario is built before any run starts
    (a bad job is a :class:`~cacc_mpc.errors.ConfigError` at once). ``progress``, if given, is
    called with one line per run as it ends ("[3/26] done braking_mu0.8 cacc h=0.6 s").
    """
    say = progress or (lambda line: None)
    chosen = executor or ("serial" if workers <= 1 else "processes")
    built = [job_scenario(job) for job in jobs]

    def done(n: int, total: int, k: int) -> None:
        plant = jobs[k][5].get("plant")
        say(f"[{n}/{total}] done {jobs[k][0]} {jobs[k][1]} h={jobs[k][3]} s" + (f", {plant} plant" if plant else ""))

    results = simulate_all(built, executor=chosen, workers=None if chosen == "serial" else workers, progress=done)
    return [Run(job[0], job[1], job[3], res) for job, res in zip(jobs, results, strict=True)]


def comparison_jobs(
    extra: tuple[paper.ControllerSpec, ...] = (),
    run_names: Iterable[str] | None = None,
    **scenario_fields: Any,
) -> list[Job]:
    """The jobs of :func:`run_all`: every run of ``run_names`` (all of :data:`RUNS` if None)
    with :func:`cacc_mpc.paper.controllers_for` it and ``extra``, each scenario with
    ``scenario_fields``."""
    names = list(RUNS if run_names is None else run_names)
    return [(r, *spec, dict(scenario_fields)) for r in names for spec in paper.controllers_for(r, extra)]


def run_all(
    progress: Callable[[str], None] | None = None,
    *,
    extra: tuple[paper.ControllerSpec, ...] = (),
    run_names: Iterable[str] | None = None,
    workers: int = 1,
    **scenario_fields: Any,
) -> list[Run]:
    """Simulate every (run, controller, time gap) of the comparison, in that order.

    ``extra``: further (label, controller, h, fields) run in every run (e.g.
    :data:`cacc_mpc.paper.COMPARED`); ``run_names``: a subset of :data:`RUNS`;
    ``scenario_fields`` go to every scenario (e.g. ``plant="detailed"``, ``duration_s`` for a
    short check); ``progress`` and ``workers`` as in :func:`run_jobs`.
    """
    return run_jobs(comparison_jobs(extra, run_names, **scenario_fields), progress, workers)
