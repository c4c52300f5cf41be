"""Parameter sweeps: every grid point × seed simulated once, on local processes or Dask.

:func:`sweep` builds the scenario of every run in the parent process (so bad names and values
are rejected before any run starts), sends each *resolved* scenario with the metric spec to
an executor, records each finished run in the cache at once (:mod:`.cache`) and returns one
table row per run in grid order.

Status of a row (column ``status``):

- ``"ok"``: the run finished without a collision;
- ``"collision"``: it finished and some follower hit the vehicle ahead (the run stops
  there; the metrics cover the time up to it, see :mod:`cacc_mpc.metrics`);
- ``"error"``: the simulation or a metric raised; ``error`` holds ``"Type: message"`` and
  the metrics are NaN. Such a record is cached like any other (the same scenario raises the
  same way), unless ``retry_errors=True``. A run lost by the infrastructure (a Dask worker
  killed again and again, ``KilledWorker``) is an ``"error"`` row too, but is not cached, so
  the next sweep tries it again.

A process worker that dies (SIGKILL, out of memory) breaks a
:class:`~concurrent.futures.ProcessPoolExecutor` and every run still pending with it; the
sweep then raises :class:`SweepInterrupted` (with the finished rows in ``.table``) after
every finished run is in the cache, so running the same sweep again computes only the
missing runs. Ctrl-C (KeyboardInterrupt) leaves the cache just as consistent.
"""

from __future__ import annotations

import contextlib
import functools
import math
import multiprocessing
import os
import pickle
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures import as_completed as futures_completed
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._version import __version__
from ..errors import CaccError, ConfigError, check_bool
from ..result import Result
from ..scenario import Scenario
from ..simulation import simulate
from .cache import CACHE_COMPRESSLEVEL, STATUSES, CacheWarning, RunCache, run_key, step_times_file, store_step_times
from .grid import GridSpec, ScenarioSource
from .measures import MetricContractError, MetricSpec, Window
from .scheduler import DEFAULT_CONNECT_TIMEOUT_S, check_address, check_timeout, dask_client

if TYPE_CHECKING:
    import pandas as pd  # imported where a table is made: a worker process that only runs never pays it

__all__ = ["EXECUTORS", "STATUSES", "SweepInterrupted", "run_task", "simulate_all", "sweep"]

EXECUTORS = ("serial", "processes", "dask")
RESERVED_COLUMNS = ("seed", "status", "error", "wall_time_s")

Task = tuple[Scenario, MetricSpec]
Record = dict[str, Any]


class SweepInterrupted(CaccError, RuntimeError):
    """A sweep stopped before every run finished (a process worker died).

    ``table`` holds the rows of the runs that did finish; all of them are in the cache when a
    ``cache_dir`` was given.
    """

    def __init__(self, message: str, table: pd.DataFrame) -> None:
        super().__init__(message)
        self.table = table


Runner = Callable[[Scenario], Result]
"""What turns a resolved scenario into a result: :func:`~cacc_mpc.simulation.simulate` by
default; another engine (e.g. :class:`cacc_mpc.cosim.study.MixedTrafficRun`, the scenario in
SUMO) is a picklable callable passed as ``sweep(run=...)``."""


def run_task(task: Task, run: Runner | None = None) -> Record:
    """Simulate one resolved scenario (with ``run``, default :func:`simulate`) and compute
    its metrics (what a worker runs).

    Returns ``{"metrics", "status", "error", "wall_time_s"}``; an exception of the run or of
    a metric becomes an ``"error"`` record, so one bad run does not stop a sweep; a metric
    that breaks its contract (:class:`~.measures.MetricContractError`) is raised, since it
    would break it in every run.
    """
    scenario, spec = task
    start = time.perf_counter()
    try:
        result = (simulate if run is None else run)(scenario)
        values = spec.compute(result)
        status, error = ("collision" if result.collided else "ok"), None
    except MetricContractError:
        raise
    except Exception as err:  # recorded in the row, the sweep goes on
        values, status, error = {}, "error", f"{type(err).__name__}: {err}"
    return {"metrics": values, "status": status, "error": error, "wall_time_s": time.perf_counter() - start}


# --- executors: each yields (key, record) as runs finish ------------------------------------


Options = dict[str, Any]
"""What an executor needs besides the tasks: ``workers``, ``address``, ``connect_timeout_s``,
and optionally ``work``, the function each task runs in a worker (default :func:`run_task`;
:func:`simulate_all` runs whole simulations)."""


def _serial(tasks: dict[str, Task], options: Options) -> Iterator[tuple[str, Record]]:
    work = options.get("work", run_task)
    for key, task in tasks.items():
        yield key, work(task)


# Ctrl-C with process workers. A terminal's SIGINT reaches the workers too; a pool worker turns
# the KeyboardInterrupt of its task into that task's result and goes on with the next task, and
# ``shutdown(cancel_futures=True)`` does not cancel anything once the executor object has been
# collected (its manager thread holds it weakly), so the interpreter's exit would wait for every
# pending run (minutes of ``cacc-mpc reproduce``). On an interruption the parent therefore
# cancels every future itself and interrupts each worker; a worker once interrupted refuses
# every later task at once. Workers are never terminated: a worker killed while it writes a
# large result (a whole run) leaves a partial message that the pool's reader waits on for ever.

_worker_interrupted = False
"""In a worker: a SIGINT has come (from the terminal or from the parent)."""
_worker_busy = False
"""In a worker: a task is running (a SIGINT then stops it)."""


def _on_worker_interrupt(signum: int, frame: Any) -> None:
    global _worker_interrupted
    _worker_interrupted = True
    if _worker_busy:  # stop the task; an idle worker waits for the parent's shutdown instead
        raise KeyboardInterrupt


def _init_worker(sweep_pid: int) -> None:
    """Initializer of a pool worker: SIGINT stops the running task and every later one, and
    the worker ends once the sweep ``sweep_pid`` that started it is gone (:func:`_exit_with_parent`)."""
    signal.signal(signal.SIGINT, _on_worker_interrupt)
    _exit_with_parent(sweep_pid)


def _guarded(work: Callable[[Any], Any], task: Any) -> Any:
    """``work(task)`` in a worker, unless the worker has been interrupted."""
    global _worker_busy
    if _worker_interrupted:
        raise KeyboardInterrupt
    _worker_busy = True
    try:
        return work(task)
    finally:
        _worker_busy = False


def _interrupt_workers(pool: ProcessPoolExecutor) -> None:
    """Send SIGINT to the pool's live workers (a no-op for those a terminal reached already)."""
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        if process.is_alive() and process.pid is not None:
            with contextlib.suppress(OSError):  # gone meanwhile
                os.kill(process.pid, signal.SIGINT)


PARENT_POLL_S = 0.5
"""How often [s] a process worker checks that the sweep that started it is still there."""


def _exists(pid: int) -> bool:
    """Whether process ``pid`` exists (POSIX signal 0); always True where that cannot be
    asked without harm (on Windows ``os.kill(pid, 0)`` would end the process)."""
    if os.name != "posix":
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists, under another user
        return True
    return True


def _exit_with_parent(sweep_pid: int, poll_s: float = PARENT_POLL_S) -> None:
    """Initializer of the process workers: a daemon thread that ends this worker
    (:func:`os._exit`) once the sweep that started it is gone.

    A worker waits for its next task on a pipe whose writing end every worker holds too, so
    it never reads end-of-file: a sweep killed with SIGKILL (the OOM killer, ``kill -9``)
    used to leave its workers running for ever, each holding the memory of a run and the
    parent's stdout, so that ``cacc-mpc sweep … | tee log`` never ended. Two tests, every
    ``poll_s``: the worker's parent changed (on the parent's death the kernel gives the
    orphan a new one, init or a subreaper: the ``fork`` and ``spawn`` start methods, where
    the parent is the sweep), or the sweep's process ``sweep_pid`` no longer exists (the
    ``forkserver`` method, where the parent is the fork server, which outlives the sweep).
    Process ids are handed out in increasing order up to ``pid_max`` before any is reused, so
    the sweep's id is not taken by another process within one poll. Polling is chosen over
    Linux's ``prctl(PR_SET_PDEATHSIG)``, which fires when the *thread* that forked the worker
    ends (the pool also starts workers from its management thread), misses the fork server's
    case and exists on Linux only; the poll costs two system calls per ``poll_s``. A worker is
    ended in the middle of a run: its result could no longer be delivered, and the cache only
    holds records the sweep wrote whole, so running the sweep again computes exactly the
    missing runs. On Windows, where an orphan keeps its recorded parent id and signal 0 is not
    a query, the check never fires.
    """
    parent = os.getppid()

    def gone() -> bool:
        return os.getppid() != parent or not _exists(sweep_pid)

    if not _exists(sweep_pid):  # orphaned before this initializer ran
        os._exit(1)

    def watch() -> None:
        while not gone():
            time.sleep(poll_s)
        os._exit(1)

    threading.Thread(target=watch, name="cacc-mpc parent watch", daemon=True).start()


def _processes(tasks: dict[str, Task], options: Options) -> Iterator[tuple[str, Record]]:
    pool = ProcessPoolExecutor(
        max_workers=options["workers"] or os.cpu_count() or 1, initializer=_init_worker, initargs=(os.getpid(),)
    )
    work = functools.partial(_guarded, options.get("work", run_task))
    futures: dict[Any, str] = {}
    finished = False
    try:
        for key, task in tasks.items():
            futures[pool.submit(work, task)] = key
        for future in futures_completed(futures):
            yield futures[future], future.result()
        finished = True
    finally:
        if not finished:  # Ctrl-C, the caller stopped, a broken pool: nothing more is wanted
            for future in futures:
                future.cancel()  # what has not started
            _interrupt_workers(pool)  # what has
        pool.shutdown(wait=False, cancel_futures=True)


def _lost(err: BaseException) -> Record:
    return {
        "metrics": {},
        "status": "error",
        "error": f"{type(err).__name__}: {err}",
        "wall_time_s": math.nan,
        "lost": True,
    }


BATCHES_PER_WORKER = 4
"""How many batches of runs a Dask sweep gives each worker thread (:func:`batches`)."""


def batches(keys: Sequence[str], threads: int) -> list[list[str]]:
    """``keys`` cut into consecutive batches, about :data:`BATCHES_PER_WORKER` per worker
    thread of the cluster (``threads``, at least 1): the unit a Dask sweep submits.

    One task per run costs the scheduler a task's bookkeeping and the client a round trip per
    run, which matter for short runs; one batch per worker would leave a worker idle while the
    last, slower batch of another runs. Four per worker keeps that tail to about a quarter of
    a worker's share. A run of the paper's 200 s scenarios lasts about a second, so a 16-run
    sweep on 2 workers sends 8 batches of 2 runs.
    """
    if threads < 1:
        raise ConfigError(f"threads must be an integer >= 1, got {threads!r}")
    size = max(1, math.ceil(len(keys) / (BATCHES_PER_WORKER * threads)))
    return [list(keys[k : k + size]) for k in range(0, len(keys), size)]


def _run_batch(work: Callable[[Any], Any], batch: list[Any]) -> list[Any]:
    """What a Dask worker runs: ``work`` on every task of ``batch``, the results in order."""
    return [work(task) for task in batch]


def _cluster_threads(client: Any) -> int:
    """Worker threads the scheduler of ``client`` has now (at least 1: a cluster still
    scaling up gets batches for one)."""
    try:
        return max(1, sum(client.nthreads().values()))
    except Exception:  # a scheduler that does not say: batch as for one thread
        return 1


def _dask(tasks: dict[str, Task], options: Options) -> Iterator[tuple[str, Record]]:
    from distributed import as_completed

    client, close = dask_client(options["address"], options["workers"], options["connect_timeout_s"])
    futures: dict[Any, list[str]] = {}
    try:
        work = options.get("work", run_task)
        for batch in batches(list(tasks), _cluster_threads(client)):
            futures[client.submit(_run_batch, work, [tasks[key] for key in batch], pure=False)] = batch
        for future in as_completed(list(futures)):
            keys = futures[future]
            try:
                records = future.result()
            except MetricContractError:
                raise
            except Exception as err:  # KilledWorker and the like: not the runs' fault
                records = [_lost(err) for _ in keys]
            future.release()
            yield from zip(keys, records, strict=True)
    finally:
        if futures:
            client.cancel(list(futures))
        close()


_RUNNERS = {"serial": _serial, "processes": _processes, "dask": _dask}


# --- progress ----------------------------------------------------------------------------


class _Progress:
    """tqdm on stderr (rate and ETA), a plain line every 5 s without tqdm, or nothing."""

    def __init__(self, total: int, initial: int, enabled: bool) -> None:
        self.bar: Any = None
        self.enabled = enabled and sys.stderr is not None  # None: a process started with stderr closed
        self.total, self.done = total, initial
        self.start = self.last = time.perf_counter()
        self.initial = initial
        if not self.enabled:
            return
        try:
            from tqdm.auto import tqdm
        except ImportError:
            return
        self.bar = tqdm(total=total, initial=initial, unit="run", desc="sweep", file=sys.stderr, smoothing=0.1)

    def update(self) -> None:
        self.done += 1
        if self.bar is not None:
            self.bar.update(1)
        elif self.enabled and (time.perf_counter() - self.last > 5.0 or self.done == self.total):
            self.last = now = time.perf_counter()
            rate = (self.done - self.initial) / max(now - self.start, 1e-9)
            eta = (self.total - self.done) / rate if rate > 0 else math.inf
            print(f"sweep {self.done}/{self.total} runs, {rate:.2f} run/s, ETA {eta:.0f} s", file=sys.stderr)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# --- the sweep ---------------------------------------------------------------------------


def _workers(workers: Any) -> int | None:
    """``workers`` as an int >= 1 (NumPy integers and integral floats accepted), or None."""
    if workers is None:
        return None
    if isinstance(workers, np.generic):
        workers = workers.item()
    if isinstance(workers, float) and workers.is_integer():
        workers = int(workers)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers must be an integer >= 1, got {workers!r} ({type(workers).__name__})")
    return workers


def _check_dask_address(executor: str, address: Any) -> None:
    """An ``address`` only with the Dask executor, and of a valid form, before any work."""
    if executor != "dask":
        raise ConfigError(f"address={address!r} is for executor='dask', got executor={executor!r}")
    try:
        from distributed import Client
    except ImportError:
        raise ConfigError("executor='dask' needs dask.distributed: pip install 'cacc-mpc[dask]'") from None
    if not isinstance(address, Client):
        check_address(address)


def _broken_pool_advice() -> str:
    """What to do after a process worker died. Under the ``spawn`` and ``forkserver`` start
    methods (the default on macOS and Windows) every worker imports the calling script again;
    a script that calls :func:`sweep` at its top level then starts a pool inside each worker
    during its start-up, which multiprocessing refuses, so every worker dies and a rerun dies
    the same way. Under ``fork`` the usual cause is a worker killed (out of memory, a signal)."""
    method = multiprocessing.get_start_method(allow_none=True) or multiprocessing.get_context().get_start_method()
    rerun = "run the same sweep again: it computes only the missing runs"
    if method == "fork":
        return f"If a worker was killed (out of memory, a signal), {rerun}."
    return (
        f"Under the {method!r} start method every worker imports the calling script again, and a "
        'script that calls sweep() outside `if __name__ == "__main__":` kills every worker: put the '
        'script\'s code under that guard (or use executor="serial"). If a worker was killed for '
        f"another reason (out of memory, a signal), {rerun}."
    )


def _seeds(seeds: int | Iterable[int]) -> list[int]:
    listed = [seeds] if isinstance(seeds, int | np.integer) else list(seeds)
    listed = [s.item() if isinstance(s, np.integer) else s for s in listed]
    if not listed:
        raise ConfigError("seeds is empty")
    for s in listed:
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise ConfigError(f"seeds must be non-negative ints, got {s!r}")
    return listed


def _label(value: Any) -> Any:
    """A grid value as a table cell: plain scalars as they are, anything else as its repr."""
    if value is None or isinstance(value, bool | int | float | str):
        return value
    return repr(value)


def _check_window(scenario: Scenario, window_s: Window, point: Mapping[str, Any]) -> None:
    if window_s is None:
        return
    if window_s[0] < 0.0 or window_s[1] > scenario.duration_s + 1e-9:
        raise ConfigError(
            f"window_s={window_s} is outside the run [0, {scenario.duration_s}] s of grid point {dict(point)}"
        )


def _fits(record: Record, spec: MetricSpec) -> bool:
    """Whether a cached record can stand for a run of ``spec`` (:meth:`MetricSpec.fits`: the
    named metrics of their types, no column the spec does not compute)."""
    return spec.fits(record["status"], record["metrics"])


def _table(runs: list[tuple[dict[str, Any], int, str]], records: dict[str, Record], spec: MetricSpec) -> pd.DataFrame:
    rows = []
    for point, seed, key in runs:
        if key not in records:
            continue
        rec = records[key]
        row: dict[str, Any] = {name: _label(v) for name, v in point.items()}
        row["seed"] = seed
        row.update({n: math.nan for n in spec.names})
        row.update(rec["metrics"])
        row.update({"status": rec["status"], "error": rec["error"], "wall_time_s": rec["wall_time_s"]})
        rows.append(row)
    import pandas as pd

    front = [*runs[0][0], "seed"] if runs else ["seed"]
    frame = pd.DataFrame(rows)
    if frame.empty:
        return pd.DataFrame(columns=[*front, *spec.names, "status", "error", "wall_time_s"])
    tail = ["status", "error", "wall_time_s"]
    middle = [c for c in frame.columns if c not in front and c not in tail]
    return frame[[*front, *middle, *tail]].reset_index(drop=True)


def _warn_unusable(cache: RunCache) -> None:
    """One :class:`~.cache.CacheWarning` for the records of this sweep whose file name is taken
    by a folder or another non-file: computed again, not cached."""
    paths = cache.unusable
    more = f" and {len(paths) - 1} more" if len(paths) > 1 else ""
    warnings.warn(
        CacheWarning(
            f"cache record {str(paths[0])!r}{more} is not a regular file (a folder?): its run is computed "
            "again and not cached; remove it to cache the run"
        ),
        stacklevel=3,
    )


def sweep(
    scenario: ScenarioSource,
    grid: Mapping[str, Iterable[Any]],
    *,
    metrics: Any = None,
    seeds: int | Iterable[int] = (0,),
    executor: str = "processes",
    address: Any = None,
    cache_dir: str | os.PathLike[str] | None = None,
    progress: bool = True,
    window_s: Window = None,
    workers: int | None = None,
    retry_errors: bool = False,
    connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
    run: Runner | None = None,
) -> pd.DataFrame:
    """Simulate every grid point × seed and return one row per run.

    Parameters
    ----------
    scenario:
        A :class:`~cacc_mpc.scenario.Scenario`, or a factory such as
        :func:`cacc_mpc.scenarios.paper_braking` (any callable returning a Scenario).
    grid:
        Name → list of values; the runs are the Cartesian product (first name slowest).
        Names: parameters of the factory (passed to it), dotted fields of the scenario
        (``channel.latency_mean_s``, ``road.mu``, ``duration_s``), ``controller.<field>``,
        ``plant.<field>`` and ``vehicle.<field>`` for every follower (see
        :mod:`cacc_mpc.studies.grid`). Unknown names raise :class:`~cacc_mpc.ConfigError`
        listing the valid ones, before any run starts; so does any invalid value.
    metrics:
        None (every named metric of :mod:`cacc_mpc.studies.measures`), a list of metric
        names and/or callables ``f(result) -> dict``, or one callable.
    seeds:
        Values of ``Scenario.seed``; every grid point runs once per seed.
    executor:
        ``"serial"`` (in this process), ``"processes"`` (a
        :class:`~concurrent.futures.ProcessPoolExecutor`, ``workers`` or one per core) or
        ``"dask"`` (dask.distributed: a ``LocalCluster`` of ``workers`` single-threaded
        worker processes, or the scheduler at ``address``). Every executor gives the same
        table apart from ``wall_time_s``. Metric callables must be picklable for
        ``"processes"`` (module-level functions).
    address:
        Dask scheduler address (``"tcp://host:8786"``) or a ``distributed.Client`` (the way
        to reach a TLS scheduler: a client made with its ``Security``). Only with
        ``executor="dask"``. Results come back pickled: connect only to a scheduler you trust
        (see :mod:`cacc_mpc.studies.scheduler`). Without it the sweep starts a
        ``LocalCluster`` of its own on 127.0.0.1, secured by mutual TLS with temporary
        credentials.
    cache_dir:
        Folder of the run cache (:mod:`cacc_mpc.studies.cache`): runs already there are
        read, not computed; each finished run is written at once.
    progress:
        A progress bar with rate and ETA on stderr (tqdm).
    window_s:
        (start_s, end_s) window of the named metrics; None: the whole run.
    retry_errors:
        Recompute runs whose cached record is an error.
    connect_timeout_s:
        Bound [s] on reaching the Dask scheduler at ``address`` (default 10 s): an address
        that does not answer as a Dask scheduler within it raises
        :class:`~cacc_mpc.studies.scheduler.SchedulerError` (a ``ConfigError``) before any
        run is submitted.
    run:
        What runs each resolved scenario (:data:`Runner`; default
        :func:`~cacc_mpc.simulation.simulate`): a picklable callable ``run(scenario) ->
        Result`` with a deterministic repr (a frozen dataclass), which is part of every run's
        cache key.

    Returns
    -------
    pandas.DataFrame
        Columns: one per grid name (non-scalar values as their repr), ``seed``, the metrics,
        ``status`` (``"ok"``, ``"collision"`` or ``"error"``), ``error`` (None or
        ``"Type: message"``) and ``wall_time_s`` (simulation plus metrics in the worker
        [s]; as recorded when the row came from the cache). ``table.attrs`` holds
        ``computed`` and ``cached`` (run counts) and ``cache_dir``.

    Raises
    ------
    ConfigError
        Any bad input, before any run starts; a metric callable that returns something other
        than a dict of scalars, or a name of another column, at its first run
        (:class:`~cacc_mpc.studies.measures.MetricContractError`).
    SweepInterrupted
        A process worker died; finished runs are cached and in ``.table``.
    """
    if executor not in EXECUTORS:
        raise ConfigError(f"executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    workers = _workers(workers)
    progress, retry_errors = (
        check_bool("progress", progress),
        check_bool("retry_errors", retry_errors),
    )  # "no" is not true
    timeout_s = check_timeout(connect_timeout_s)
    if address is not None:
        _check_dask_address(executor, address)
    spec_grid = GridSpec(scenario, grid)
    clash = [n for n in spec_grid.names if n in RESERVED_COLUMNS]
    if clash:
        raise ConfigError(f"grid name(s) {clash} clash with the table's columns {RESERVED_COLUMNS}")
    seed_list = _seeds(seeds)
    spec = MetricSpec(metrics, window_s, reserved=[*spec_grid.names, *RESERVED_COLUMNS])
    if run is not None and not callable(run):
        raise ConfigError(f"run must be a callable run(scenario) -> Result, got {run!r}")
    if executor == "processes":
        try:
            pickle.dumps((spec, run))
        except Exception as err:
            raise ConfigError(
                f"metric callables and run must be picklable (module-level functions) for executor='processes': {err}"
            ) from None

    runs: list[tuple[dict[str, Any], int, str]] = []
    tasks: dict[str, Task] = {}
    # the spec's key names its callables in the cache; without a cache it is not needed (and a
    # callable that cannot be keyed may still run)
    metric_key = spec.key() if cache_dir is not None else "uncached"
    runner_key = "" if run is None else f" run by {run!r}"  # "": the caches of simulate() stay valid
    for point in spec_grid.points():
        for seed in seed_list:
            resolved = spec_grid.resolve(point, seed)
            _check_window(resolved, spec.window_s, point)
            key = run_key(repr(resolved) + runner_key, metric_key, __version__)
            runs.append((point, seed, key))
            tasks.setdefault(key, (resolved, spec))

    cache = RunCache(cache_dir) if cache_dir is not None else None
    records: dict[str, Record] = {}
    if cache is not None:
        for key in tasks:
            rec = cache.load(key)
            if rec is not None and _fits(rec, spec) and not (retry_errors and rec["status"] == "error"):
                records[key] = rec
    missing = {k: t for k, t in tasks.items() if k not in records}
    cached = len(tasks) - len(missing)
    if cache is not None and cache.unusable:
        _warn_unusable(cache)

    bar = _Progress(len(tasks), cached, progress)
    computed = 0
    try:
        if missing:
            options: Options = {"workers": workers, "address": address, "connect_timeout_s": timeout_s}
            if run is not None:
                options["work"] = functools.partial(run_task, run=run)
            for key, record in _RUNNERS[executor](missing, options):
                records[key] = record
                if cache is not None and not record.get("lost"):
                    cache.store(
                        key,
                        {**record, "scenario": repr(tasks[key][0]), "metric_spec": metric_key, "version": __version__},
                    )
                computed += 1
                bar.update()
    except BrokenProcessPool as err:
        partial = _table(runs, records, spec)
        where = f" and cached in {cache.path}" if cache is not None else ""
        raise SweepInterrupted(
            f"a worker process died ({err}); {len(records)} of {len(tasks)} runs finished{where}. "
            f"{_broken_pool_advice()}",
            partial,
        ) from err
    finally:
        bar.close()

    table = _table(runs, records, spec)
    table.attrs.update(
        {
            "computed": computed,
            "cached": cached,
            "cache_dir": None if cache is None else str(cache.path),
            "window_s": spec.window_s,
        }
    )
    return table


# --- whole results -----------------------------------------------------------------------


def _simulate_task(task: tuple[Scenario, None]) -> Result:
    """What a worker runs for :func:`simulate_all`: the whole result of one scenario."""
    return simulate(task[0])


def _simulate_and_save_task(task: tuple[Scenario, str]) -> str | Result:
    """What a worker runs for :func:`simulate_to_files`: simulate, save the result to the
    task's file (compressed, in the worker, so the parent never holds it) and return the path;
    the result itself when the file cannot be written (a full disk, a file-size limit)."""
    return _saved(simulate(task[0]), task[1])


def _saved(result: Result, path: str) -> str | Result:
    """``result`` saved to ``path`` and the path, or the result itself if it cannot be written."""
    try:
        return str(result.save(path, compresslevel=CACHE_COMPRESSLEVEL))
    except OSError:  # Result.save leaves no partial file
        return result


TimedSimulation = Callable[[Scenario], tuple[Result, Any, str]]
"""``scenario → (result, per-step CPU times [s] of its MPC followers, load text)``: a run with
a clock on its solver steps (the reports' :func:`cacc_mpc.reports.main_job.timed_mpc_run`; a
module-level function, so that it reaches a worker process)."""


def _simulate_time_and_save_task(task: tuple[Scenario, str, TimedSimulation]) -> str | Result:
    """:func:`_simulate_and_save_task` with the run made by ``task[2]``, which also measures
    the MPC followers' per-step QP CPU time in the same run; the times are kept beside the
    result file (:func:`~.cache.step_times_file`) with the machine's load, so the run need not
    be simulated a second time to time it."""
    result, cpu_s, load = task[2](task[0])
    saved = _saved(result, task[1])
    if isinstance(saved, str) and len(cpu_s):  # a run without MPC followers has none
        store_step_times(step_times_file(saved), cpu_s, load)
    return saved


def _checked_options(
    scenarios: Sequence[Scenario], executor: str, workers: Any, address: Any, connect_timeout_s: float
) -> dict[str, Any]:
    if executor not in EXECUTORS:
        raise ConfigError(f"executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    checked_workers = _workers(workers)
    timeout_s = check_timeout(connect_timeout_s)
    if address is not None:
        _check_dask_address(executor, address)
    for k, sc in enumerate(scenarios):
        if not isinstance(sc, Scenario):
            raise ConfigError(f"scenarios[{k}] must be a Scenario, got {type(sc).__name__}")
    return {"workers": checked_workers, "address": address, "connect_timeout_s": timeout_s}


def _each_run(
    tasks: dict[str, Any], executor: str, options: dict[str, Any], progress: Callable[[int, int, int], None] | None
) -> Iterator[tuple[int, Any]]:
    """(index, what the work returned) of every task as it ends, on ``executor``; a run
    lost by the infrastructure stops it with :class:`SweepInterrupted`."""
    import pandas as pd  # for the (empty) table of an interrupted run

    done = 0
    try:
        for key, record in _RUNNERS[executor](tasks, options):
            if isinstance(record, dict) and record.get("lost"):  # a Dask run lost by the infrastructure
                raise SweepInterrupted(f"run {key} was lost: {record.get('error')}", pd.DataFrame())
            done += 1
            if progress is not None:
                progress(done, len(tasks), int(key))
            yield int(key), record
    except BrokenProcessPool as err:
        raise SweepInterrupted(
            f"a worker process died ({err}); {done} of {len(tasks)} runs finished. {_broken_pool_advice()}",
            pd.DataFrame(),
        ) from err


def simulate_all(
    scenarios: Sequence[Scenario],
    *,
    executor: str = "processes",
    workers: int | None = None,
    address: Any = None,
    connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
    progress: Callable[[int, int, int], None] | None = None,
) -> list[Result]:
    """Simulate every scenario once on one of the sweep's executors and return the whole
    results, in the order of ``scenarios``.

    For work that needs every signal of a run (figures, traces behind a report's claims)
    rather than the scalar metrics a :func:`sweep` row holds; nothing is cached. ``executor``,
    ``workers``, ``address`` and ``connect_timeout_s`` as in :func:`sweep`; the runs are
    deterministic, so every executor gives the same results. ``progress(done, total, index)``
    is called as each run ends (``index`` into ``scenarios``). Ctrl-C (KeyboardInterrupt)
    stops at once: the runs not started are dropped (the executors' own handling, as in
    :func:`sweep`). An exception of a run is raised here; a run lost by the infrastructure
    (a process worker died: :class:`SweepInterrupted`; a Dask worker killed again and again)
    stops the whole call. :func:`simulate_to_files` holds none of the results.
    """
    options = _checked_options(scenarios, executor, workers, address, connect_timeout_s)
    tasks: dict[str, Any] = {str(k): (sc, None) for k, sc in enumerate(scenarios)}  # (scenario, no metric spec)
    results = dict(_each_run(tasks, executor, {**options, "work": _simulate_task}, progress))
    return [results[k] for k in range(len(tasks))]


def simulate_to_files(
    scenarios: Sequence[Scenario],
    paths: Sequence[str | os.PathLike[str]],
    *,
    executor: str = "processes",
    workers: int | None = None,
    address: Any = None,
    connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
    progress: Callable[[int, int, int], None] | None = None,
    timed: TimedSimulation | None = None,
) -> list[Path | Result]:
    """Simulate every scenario once, as :func:`simulate_all` does, and save its result to the
    path of the same index (:meth:`Result.save <cacc_mpc.result.Result.save>`, by the process
    that ran it). Only paths travel back, so no process holds more than the one result it
    computes: the memory of a call does not grow with the number of runs (a result of the
    paper's 8-car, 300 s runs is 40 MB). Returns, in the order of ``scenarios``, the path
    written, or the result itself where its file could not be written (a full disk, a
    file-size limit: the run is not lost). The options as in :func:`simulate_all`.
    ``timed``: make each run with it instead, which also measures its MPC followers' per-step
    QP CPU time, kept beside each file (:func:`_simulate_time_and_save_task`)."""
    if len(paths) != len(scenarios):
        raise ConfigError(f"simulate_to_files needs one path per scenario, got {len(paths)} for {len(scenarios)}")
    options = _checked_options(scenarios, executor, workers, address, connect_timeout_s)
    if timed is not None and not callable(timed):
        raise ConfigError(f"timed must be a function scenario -> (result, cpu_s, load), got {timed!r}")
    pairs = enumerate(zip(scenarios, paths, strict=True))
    if timed is None:
        tasks: dict[str, Any] = {str(k): (sc, os.fspath(path)) for k, (sc, path) in pairs}
        work: Callable[[Any], Any] = _simulate_and_save_task
    else:
        tasks = {str(k): (sc, os.fspath(path), timed) for k, (sc, path) in pairs}
        work = _simulate_time_and_save_task
    done = dict(_each_run(tasks, executor, {**options, "work": work}, progress))
    return [Path(done[k]) if isinstance(done[k], str) else done[k] for k in range(len(tasks))]
