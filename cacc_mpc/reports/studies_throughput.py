"""Runs per second of one sweep on each executor: the throughput section of ``docs/studies.md``.

The sweep: the 3-vehicle paper braking (:func:`cacc_mpc.scenarios.paper_braking`) with the
commercial ACC, time gap 0.6 … 1.5 s (10 values) × μ ∈ {0.5, 0.6, 0.7, 0.8, 1.0} × 4 seeds
= 200 runs, no cache, on

- ``serial``: this process;
- ``processes``: a ProcessPoolExecutor of ``--workers`` processes (its start inside the time);
- ``dask``: a dask.distributed LocalCluster of ``--workers`` single-threaded worker
  processes, started and warmed up (cacc_mpc imported, one run done on each worker) before
  the clock starts; its start-up is reported on its own.

The executors take turns on one block of 40 runs per μ, in rotating order (see
:func:`measure`), so that other work on a shared machine weighs on all three alike, and a
block during which other processes took more than ``--max-others`` of the CPU is timed again.

The three tables must agree apart from ``wall_time_s`` (checked). The numbers land between
the markers ``<!-- throughput:begin -->`` and ``<!-- throughput:end -->`` of the document;
the rest of it (prose about the study API) is left as it is; a document without the markers
gets the section appended.

A timing of the executors themselves, so it calls :func:`cacc_mpc.studies.sweep` with the
cache off: a cached run would be read, not timed.

    cacc-mpc docs studies_throughput --out docs
    studies_throughput.write(Path("docs"), duration_s=200.0, workers=2, max_others=0.1, tries=6)
"""

from __future__ import annotations

import logging
import os
import re
import sys
import time
from collections.abc import Callable
from importlib.metadata import version
from pathlib import Path

import pandas as pd

from .. import bench, scenarios
from ..scenario import Scenario
from ..studies import sweep
from .markdown import markdown_table

NAME = "studies.md"
BEGIN, END = "<!-- throughput:begin -->", "<!-- throughput:end -->"
GRID = {
    "time_gap_s": [round(0.6 + 0.1 * k, 1) for k in range(10)],
    "mu": [0.5, 0.6, 0.7, 0.8, 1.0],
}
SEEDS = (0, 1, 2, 3)


def _factory(duration_s: float) -> Callable[..., Scenario]:
    import functools

    return functools.partial(scenarios.paper_braking, controller="acc", duration_s=duration_s)


def cpu_seconds() -> tuple[float, float]:
    """(CPU seconds the whole machine has been busy, CPU seconds of this process and its live
    and reaped descendants), from /proc (Linux); NaN elsewhere. Their differences over a block
    give the CPU time that other work took from it."""
    tick = os.sysconf("SC_CLK_TCK")
    try:
        with open("/proc/stat", encoding="utf-8") as fh:
            fields = [int(x) for x in fh.readline().split()[1:]]
    except OSError:
        return float("nan"), float("nan")
    busy = sum(fields) - fields[3] - fields[4]  # all but idle and iowait
    stats: dict[int, tuple[int, float]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", encoding="utf-8") as fh:
                rest = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        # after the name: state ppid ... utime (12th) stime cutime cstime
        stats[int(entry)] = (int(rest[1]), sum(int(x) for x in rest[11:15]) / tick)
    own, frontier = 0.0, [os.getpid()]
    while frontier:
        pid = frontier.pop()
        own += stats.get(pid, (0, 0.0))[1]
        frontier += [child for child, (ppid, _) in stats.items() if ppid == pid]
    return busy / tick, own


def _wait_for_quiet(max_others: float, probe_s: float = 3.0, max_wait_s: float = 600.0) -> float:
    """Wait until other processes use at most ``max_others`` of the CPU over ``probe_s``
    (this script idle meanwhile), at most ``max_wait_s``; returns the time waited [s]."""
    start = time.perf_counter()
    while time.perf_counter() - start < max_wait_s:
        busy0, own0 = cpu_seconds()
        time.sleep(probe_s)
        busy1, own1 = cpu_seconds()
        if ((busy1 - busy0) - (own1 - own0)) / (probe_s * (os.cpu_count() or 1)) <= max_others:
            break
    return time.perf_counter() - start


def _warm_up() -> None:
    """One short run, so that a worker has imported the package and compiled what it needs."""
    from ..simulation import simulate

    simulate(scenarios.paper_braking(controller="acc", duration_s=1.0))


def measure(
    duration_s: float, workers: int, max_others: float = 0.1, tries: int = 6
) -> tuple[pd.DataFrame, dict[str, pd.DataFrame], float]:
    """(rows executor/runs/wall/runs per s/speed-up, the tables, Dask start-up [s]).

    The sweep is cut into one block per μ (40 runs) and the executors take turns block by
    block, in an order that rotates, so that load from other work on a shared machine falls
    on all three alike; an executor's time is the sum over its blocks. Before each block the
    script waits (at most 10 min) until other processes use at most ``max_others`` of the CPU,
    and a block during which they took more is timed again (at most ``tries`` times; the last
    try counts).
    """
    from distributed import Client, LocalCluster

    factory = _factory(duration_s)
    executors = ("serial", "processes", "dask")
    timings = dict.fromkeys(executors, 0.0)
    others = dict.fromkeys(executors, 0.0)
    retried = dict.fromkeys(executors, 0)
    loads: dict[str, list[float]] = {name: [] for name in executors}
    parts: dict[str, list[pd.DataFrame]] = {name: [] for name in executors}
    start = time.perf_counter()
    with (
        LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=logging.ERROR
        ) as cluster,
        Client(cluster) as client,
    ):
        client.run(_warm_up)  # every worker imports cacc_mpc and does one short run before timing
        startup = time.perf_counter() - start
        for k, mu in enumerate(GRID["mu"]):
            block = {"time_gap_s": GRID["time_gap_s"], "mu": [mu]}
            for name in executors[k % 3 :] + executors[: k % 3]:
                address = client if name == "dask" else None
                for attempt in range(1, tries + 1):
                    _wait_for_quiet(max_others)
                    load = os.getloadavg()[0]
                    busy0, own0 = cpu_seconds()
                    start = time.perf_counter()
                    table = sweep(factory, block, seeds=SEEDS, executor=name, workers=workers, address=address)
                    elapsed = time.perf_counter() - start
                    busy1, own1 = cpu_seconds()
                    taken = max((busy1 - busy0) - (own1 - own0), 0.0)
                    share = taken / (elapsed * (os.cpu_count() or 1))
                    print(f"block mu={mu} {name} try {attempt}: {elapsed:.1f} s, others {share:.0%}", file=sys.stderr)
                    if share <= max_others or attempt == tries:
                        break
                    retried[name] += 1
                loads[name].append(load)
                timings[name] += elapsed
                others[name] += taken
                parts[name].append(table)
    tables = {name: pd.concat(parts[name], ignore_index=True) for name in executors}
    reference = tables["serial"].drop(columns="wall_time_s")
    for name, table in tables.items():
        pd.testing.assert_frame_equal(table.drop(columns="wall_time_s"), reference, obj=f"{name} table")
    runs = len(reference)
    rows = [
        {
            "executor": name if name == "serial" else f"{name} ({workers} workers)",
            "runs": runs,
            "wall_s": round(timings[name], 2),
            "runs_per_s": round(runs / timings[name], 2),
            "speed_up": round(timings["serial"] / timings[name], 2),
            "run_time_sum_s": round(float(tables[name]["wall_time_s"].sum()), 1),
            "mean_load_1min": round(float(sum(loads[name]) / len(loads[name])), 2),
            "others_cpu_share": round(others[name] / (timings[name] * (os.cpu_count() or 1)), 3),
            "blocks_retimed": retried[name],
        }
        for name in executors
    ]
    return pd.DataFrame(rows), tables, startup


def section(
    table: pd.DataFrame,
    startup_s: float,
    duration_s: float,
    workers: int,
    command: str,
    max_others: float = 0.1,
    tries: int = 6,
) -> str:
    """The Markdown between the markers."""
    serial = table.iloc[0]
    per_run = serial["wall_s"] / serial["runs"]
    return "\n".join(
        [
            BEGIN,
            f"Measured with `{command}` on {bench.machine_description()}, dask {version('dask')}, "
            f"distributed {version('distributed')} (os.cpu_count() = {os.cpu_count()}); other work may have "
            "shared the machine.",
            "",
            f"{int(serial['runs'])} runs of the 3-vehicle `paper_braking` with `acc`, "
            f"{duration_s:g} s each ({'the full run' if duration_s >= 200.0 else 'shortened from 200 s'}), "
            f"{len(GRID['time_gap_s'])} time gaps × {len(GRID['mu'])} μ × {len(SEEDS)} seeds, no cache; "
            f"serially one run takes {per_run:.2f} s. `run_time_sum_s` adds up the runs' own wall times "
            "(simulation and metrics in the worker); `wall_s` is the sweep's elapsed time; "
            "`mean_load_1min` is the machine's 1-minute load average at the start of the executor's "
            f"blocks (work of others, or the tail of the previous block). The executors took turns on "
            f"{len(GRID['mu'])} blocks of {len(GRID['time_gap_s']) * len(SEEDS)} runs (one per μ), in "
            "rotating order, so that other work on the machine weighs on all three alike; a block on "
            "`processes` starts its own pool. `others_cpu_share` is the share of the machine's CPU "
            "time (all cores) that processes outside this script took during the executor's blocks "
            "(from /proc): on 2 cores a share s leaves at most 2·(1 − s) cores to the sweep. Each block "
            f"waited for a 3 s probe with that share ≤ {max_others:g} (at most 10 min), and a block during "
            f"which the share exceeded it was timed again, at most {tries} times (the last try counts); "
            "`blocks_retimed` counts the repeats.",
            "",
            markdown_table(table),
            "",
            f"The Dask LocalCluster ({workers} worker processes, 1 thread each) took {startup_s:.1f} s to start "
            "and warm up, outside the timed blocks; the process pools' starts are inside them. "
            "All three tables are equal apart from `wall_time_s` (checked by the script).",
            END,
        ]
    )


def splice(doc: Path, text: str) -> Path:
    """Put ``text`` between the markers of ``doc`` (appended if it has none)."""
    old = doc.read_text(encoding="utf-8") if doc.exists() else ""
    if BEGIN in old and END in old:
        new = re.sub(re.escape(BEGIN) + ".*?" + re.escape(END), lambda _m: text, old, flags=re.S)
    else:
        new = old.rstrip() + ("\n\n" if old else "") + text + "\n"
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text(new, encoding="utf-8")
    return doc


def write(
    out_dir: Path,
    progress: Callable[[str], None] | None = None,
    duration_s: float = 200.0,
    workers: int = 2,
    max_others: float = 0.1,
    tries: int = 6,
    command: str = "cacc-mpc docs studies_throughput",
) -> Path:
    """Time the sweep on every executor and put the section into ``out_dir/studies.md``."""
    if progress is not None:
        progress(f"the sweep on every executor ({workers} workers), blocks retimed under load")
    table, _, startup = measure(duration_s, workers, max_others, tries)
    return splice(Path(out_dir) / NAME, section(table, startup, duration_s, workers, command, max_others, tries))
