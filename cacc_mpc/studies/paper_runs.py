"""The runs of the paper comparison (``cacc-mpc reproduce``, ``docs/paper_reproduction.md``):
each of the paper's named runs (:data:`cacc_mpc.paper.PAPER_RUNS`) for each of its controllers
(:func:`cacc_mpc.paper.controllers_for`), simulated through the sweep's executors
(:func:`~cacc_mpc.studies.runner.simulate_all`: serial, processes or Dask).

A :class:`Run` keeps the whole result, since the figures, the reaction times and the traces
behind the report's claims need every signal, not only the scalar metrics of a sweep row.
With a ``cache_dir`` the results go to a :class:`~cacc_mpc.studies.cache.ResultCache`
instead (the process that runs a scenario saves it) and the runs are :class:`StoredRun` runs,
which read their result from its file when asked: a second call with unchanged code
computes nothing, and no process holds all the results at once (a result of the paper's
8-car, 300 s runs is about 40 MB in memory).
"""

from __future__ import annotations

import functools
import os
import tempfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import paper, scenarios
from ..controllers import controller_config
from ..errors import ConfigError
from ..result import Result
from ..scenario import Scenario
from .cache import ResultCache, default_cache_dir, result_key
from .runner import TimedSimulation, simulate_all, simulate_to_files

__all__ = [
    "RUNS",
    "Job",
    "Run",
    "StoredRun",
    "cache_folder",
    "comparison_jobs",
    "job_scenario",
    "paper_scenario",
    "run_all",
    "run_jobs",
]


@dataclass(frozen=True)
class Run:
    """One run of the comparison and its result (``controller`` is the label of the
    :data:`cacc_mpc.paper.ControllerSpec`)."""

    run: str
    controller: str
    time_gap_s: float
    result: Result


class StoredRun(Run):
    """A :class:`Run` whose result is the file ``path`` (written by
    :meth:`Result.save <cacc_mpc.result.Result.save>`), read again at every access of
    ``result`` and never kept: take ``run.result`` once where it is used several times."""

    path: Path

    def __init__(self, run: str, controller: str, time_gap_s: float, path: str | os.PathLike[str]) -> None:
        for name, value in (("run", run), ("controller", controller), ("time_gap_s", time_gap_s), ("path", Path(path))):
            object.__setattr__(self, name, value)

    @property
    def result(self) -> Result:
        """The run's result, loaded from :attr:`path` (checked as every result file is)."""
        return Result.load(self.path)

    def __repr__(self) -> str:
        fields = f"run={self.run!r}, controller={self.controller!r}, time_gap_s={self.time_gap_s!r}"
        return f"StoredRun({fields}, path={str(self.path)!r})"

    def __eq__(self, other: object) -> bool:
        if isinstance(other, StoredRun):
            return (self.run, self.controller, self.time_gap_s, self.path) == (
                other.run, other.controller, other.time_gap_s, other.path
            )  # fmt: skip
        return NotImplemented

    def __hash__(self) -> int:
        return hash((self.run, self.controller, self.time_gap_s, self.path))


@contextmanager
def cache_folder(cache_dir: str | os.PathLike[str] | bool | None = None) -> Iterator[Path]:
    """The folder of the result cache for :func:`run_jobs`: ``cache_dir`` itself; None for
    :func:`~cacc_mpc.studies.cache.default_cache_dir`; False for a temporary folder removed
    on leaving (nothing is reused, but the results still go through files, one at a time)."""
    if cache_dir is False:
        with tempfile.TemporaryDirectory(prefix="cacc-mpc-runs-") as tmp:
            yield Path(tmp)
        return
    if cache_dir is True:
        cache_dir = None
    yield Path(default_cache_dir() if cache_dir is None else cache_dir)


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
    jobs: list[Job],
    progress: Callable[[str], None] | None = None,
    workers: int = 1,
    executor: str | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    timed: TimedSimulation | None = None,
) -> list[Run]:
    """Simulate ``jobs`` and return their runs in the same order.

    ``executor`` one of the sweep's (:data:`~cacc_mpc.studies.runner.EXECUTORS`); None runs
    them here when ``workers`` is 1, else in ``workers`` processes (the runs are
    deterministic: the results are the same). Every scenario is built before any run starts
    (a bad job is a :class:`~cacc_mpc.errors.ConfigError` at once). ``progress``, if given, is
    called with one line per run as it ends ("[3/26] done braking_mu0.8 cacc h=0.6 s").

    ``cache_dir`` (a folder, see :func:`cache_folder`): the results are saved there
    (:class:`~cacc_mpc.studies.cache.ResultCache`, keyed by the scenario and the package's
    code) and the runs returned are :class:`StoredRun` runs; a job whose result is there
    already is not run again ("[3/26] cached ..."). None: the results are kept in memory.
    ``timed`` (with a cache): how each missing run is made, with its MPC steps timed
    (:func:`~cacc_mpc.studies.runner.simulate_to_files`).
    """
    say = progress or (lambda line: None)
    chosen = executor or ("serial" if workers <= 1 else "processes")
    built = [job_scenario(job) for job in jobs]
    if cache_dir is None:

        def done(n: int, total: int, k: int) -> None:
            fields = jobs[k][5]
            plant = fields.get("plant") or ("last car detailed" if fields.get("last_plant") == "detailed" else None)
            say(
                f"[{n}/{total}] done {jobs[k][0]} {jobs[k][1]} h={jobs[k][3]} s" + (f", {plant} plant" if plant else "")
            )

        results = simulate_all(built, executor=chosen, workers=None if chosen == "serial" else workers, progress=done)
        return [Run(job[0], job[1], job[3], res) for job, res in zip(jobs, results, strict=True)]
    cache = ResultCache(cache_dir)
    keys = [result_key(sc) for sc in built]
    files = [cache.file(key) for key in keys]
    missing = [k for k, key in enumerate(keys) if not cache.has(key)]
    cached = len(jobs) - len(missing)
    if cached:
        say(f"[{cached}/{len(jobs)}] cached in {cache.path} (same scenario, same code)")

    def saved(n: int, total: int, i: int) -> None:
        job = jobs[missing[i]]
        say(f"[{cached + n}/{len(jobs)}] done {job[0]} {job[1]} h={job[3]} s")

    outcomes = simulate_to_files(
        [built[k] for k in missing],
        [files[k] for k in missing],
        executor=chosen,
        workers=None if chosen == "serial" else workers,
        progress=saved,
        timed=timed,
    )
    kept = {k: res for k, res in zip(missing, outcomes, strict=True) if isinstance(res, Result)}
    if kept:
        say(f"{len(kept)} results could not be written to {cache.path}: kept in memory")
    return [
        Run(job[0], job[1], job[3], kept[k]) if k in kept else StoredRun(job[0], job[1], job[3], files[k])
        for k, job in enumerate(jobs)
    ]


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
    cache_dir: str | os.PathLike[str] | None = None,
    **scenario_fields: Any,
) -> list[Run]:
    """Simulate every (run, controller, time gap) of the comparison, in that order.

    ``extra``: further (label, controller, h, fields) run in every run (e.g.
    :data:`cacc_mpc.paper.COMPARED`); ``run_names``: a subset of :data:`RUNS`;
    ``scenario_fields`` go to every scenario (e.g. ``plant="detailed"``, ``duration_s`` for a
    short check); ``progress``, ``workers`` and ``cache_dir`` as in :func:`run_jobs`.
    """
    return run_jobs(comparison_jobs(extra, run_names, **scenario_fields), progress, workers, cache_dir=cache_dir)
