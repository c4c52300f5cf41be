"""``docs/solve_time_bench.md`` (and ``.json``): the MPC's per-step solve time with every
solver on recorded QP steps, against the bare solvers and the floor, per horizon
(:func:`cacc_mpc.bench.bench_table`, a warm cache), the same path on a cold cache with its
re-solves and the floor given the same data (:func:`cacc_mpc.bench.cold_table`), the step
times inside the main job's MPC runs (:func:`cacc_mpc.bench.in_run_table`), the controllers'
step times in the paper's runs (:func:`cacc_mpc.bench.controller_table`) and the cost of
``import cacc_mpc`` and ``cacc-mpc --help`` (:func:`cacc_mpc.bench.import_costs`). Every
table states its clock; the document states the machine's load at its start and end.

The same text as ``cacc-mpc bench --markdown``, with the machine named in its first line. A
timing: every row is measured here, in this process; a sweep's cache or pool would replay or
spread the work and falsify the times.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterable
from pathlib import Path

import pandas as pd

from .. import bench
from .markdown import markdown_table, write_text

NAME = "solve_time_bench.md"
JSON_NAME = "solve_time_bench.json"
HORIZONS = (10, 20, 50, 100)
COLUMNS = [
    "row", "steps", "median_us", "p90_us", "p99_us", "max_us", "median_active_us", "median_inactive_us",
    "iterations_median", "active_share", "failed", "max_first_input_error_mps2", "within_1e-4", "ratio_to_fastest",
    "ratio_to_floor", "p99_share_of_period", "p99_per_1ms_slice",
]  # fmt: skip
"""The columns of the solve-time table the document shows (those of ``cacc-mpc bench``)."""


COLD_COLUMNS = [
    "row", "clock", "workspaces", "evicted_bytes", "steps", "median_us", "wall_median_us", "p90_us", "p99_us", "max_us",
    "resolves", "resolve_median_us", "shortcut_share", "active_share", "max_first_input_error_mps2",
    "in_run_cpu_median_us",
]  # fmt: skip
"""The columns of the cold-cache table (:func:`cacc_mpc.bench.cold_table`)."""
IN_RUN_TARGET = 1.3
"""The in-run median may be at most this multiple of the bench's cold-cache median (CPU clock)."""
FLOOR_TARGET = 4.0
"""The checked path at N = 50 may be at most this multiple of the floor given the same data."""
IMPORT_CPU_TARGET_S = 0.5
IMPORT_RSS_TARGET_MB = 100.0


def _verdict(value: float, limit: float) -> str:
    return f"{value:.2f} (target ≤ {limit:g}: {'met' if value <= limit else 'not met'})"


def findings(cold: pd.DataFrame, in_run: pd.DataFrame, imports: pd.DataFrame, horizon: int = 50) -> list[str]:
    """The sentences the document states, each computed from the tables."""
    lines = []
    at = cold[cold["horizon"] == horizon].set_index("row")
    if len(at):
        checked, floor = at.loc["cold checked daqp"], at.loc["cold loaded floor"]
        lines.append(
            f"N = {horizon}, 8-car T = 20 s oscillation: in-run median / cold-cache median (CPU) = "
            + _verdict(checked["in_run_cpu_median_us"] / checked["median_us"], IN_RUN_TARGET)
        )
        if "cold checked daqp, evicted" in at.index:
            evicted = at.loc["cold checked daqp, evicted"]
            lines.append(
                f"N = {horizon}: in-run median / cold median with {evicted['evicted_bytes'] / 2**20:g} MiB written "
                f"between steps = {checked['in_run_cpu_median_us'] / evicted['median_us']:.2f}"
            )
        lines.append(
            f"N = {horizon}: checked path / floor given the same data (cold, CPU medians) = "
            + _verdict(checked["median_us"] / floor["median_us"], FLOOR_TARGET)
        )
    for row in in_run.itertuples(index=False):
        lines.append(
            f"{row.run} (N = {row.horizon}, {row.workspaces} workspaces): in-run / cold median (CPU) = "
            f"{row.in_run_over_cold_cpu:.2f}; {row.resolves} re-solves in {row.steps} steps; unconstrained "
            f"shortcut on {100 * row.shortcut_share:.1f} % of the run's QP steps"
        )
    growth = bench.growth_table(cold)
    for row in growth.itertuples(index=False):
        lines.append(f"{row.row}: median (CPU) grows as N^{row.growth_exponent:.2f} over N = {row.horizons}")
    large = bench.growth_table(cold, min_horizon=50)
    for row in large.itertuples(index=False):
        lines.append(f"{row.row}: N^{row.growth_exponent:.2f} over N = {row.horizons}")
    cost = imports.set_index("command")
    for name in ("import cacc_mpc", "cacc-mpc --help"):
        if name in cost.index:
            lines.append(
                f"`{name}`: CPU {_verdict(cost.loc[name, 'cpu_s_median'], IMPORT_CPU_TARGET_S)} s, peak RSS "
                f"{cost.loc[name, 'peak_rss_mb_median']:.0f} MB"
                + (f" (target ≤ {IMPORT_RSS_TARGET_MB:g} MB)" if name == "import cacc_mpc" else "")
            )
    return lines


def document(
    table: pd.DataFrame,
    command: str,
    controllers: pd.DataFrame | None = None,
    *,
    cold: pd.DataFrame | None = None,
    in_run: pd.DataFrame | None = None,
    imports: pd.DataFrame | None = None,
    load: tuple[str, str] | None = None,
    overhead_ns: tuple[float, float] | None = None,
) -> str:
    """The Markdown: the machine, ``command`` and the load (at the start and the end), the
    findings, then the tables, each with the clock it shows."""
    parts = [f"Measured on {bench.machine_description()} with `{command}`."]
    if load is not None:
        parts.append(f"Machine load: at the start {load[0]}; at the end {load[1]}.")
    if overhead_ns is not None:
        parts.append(
            f"Reading both clocks around an empty call costs {overhead_ns[0]:.0f} ns of thread CPU time and "
            f"{overhead_ns[1]:.0f} ns of wall time (median); every in-run and cold-cache step time includes "
            "it once per `qp.update` and once per solver call."
        )
    if cold is not None and in_run is not None and imports is not None:
        parts += ["Findings", "\n".join(f"- {line}" for line in findings(cold, in_run, imports))]
    if in_run is not None:
        parts += [
            "In-run step times (the main job's MPC runs)",
            "Per QP step of every MPC follower: the time of its `qp.update` and solver calls (a re-solve "
            "included) on the thread's CPU clock (`time.thread_time_ns`) and on the wall clock "
            "(`time.perf_counter_ns`), in the run and with the same steps replayed cold (fresh workspaces, "
            "interleaved as in the run); the floor is the unconstrained law given the same data through "
            "`qp.update`; the shortcut share is over the whole run, from its recorded statuses "
            "(OPTIMAL with 0 iterations).",
            markdown_table(in_run.round(4)),
        ]
    if cold is not None:
        parts.append(
            "Cold cache: every step of the 8-car T = 20 s oscillation (7 MPC followers, so 7 workspaces "
            "interleaved per sample instant) replayed on fresh workspaces with the controller's re-solve "
            "(the `evicted` row also writes a buffer of `evicted_bytes` before each step, untimed, as the "
            "loop's other work between two MPC steps displaces the caches); "
            "clock: thread CPU time (`median_us` … `max_us`), `wall_median_us` on the wall clock; "
            "`in_run_cpu_median_us` the same steps timed in the run."
        )
        for horizon, block in cold.groupby("horizon"):
            parts += [f"Cold cache, N = {horizon}", markdown_table(block[COLD_COLUMNS].round(4))]
        parts += ["Growth with N (cold, CPU medians)", markdown_table(bench.growth_table(cold).round(3))]
    parts.append(
        "Warm cache (the rows below): recorded steps of runs with one or two MPC followers, each row "
        "replayed in a tight loop; clock: wall time (`time.perf_counter`)."
    )
    for horizon, block in table.groupby("horizon"):
        parts += [f"N = {horizon}", markdown_table(block[COLUMNS].round(4))]
    counts = table.groupby("row")["horizon"].transform("count")
    widest = table[counts == counts.max()]
    parts += [
        "Growth with N (warm, wall-clock medians; the rows timed at every horizon)",
        markdown_table(bench.growth_table(widest).round(3)),
    ]
    if controllers is not None:
        parts += [
            "Controller step times",
            "Clock: wall time (`time.perf_counter`) of each controller `step` call.",
            markdown_table(controllers.round(2)),
        ]
    if imports is not None:
        parts += [
            "Import and start-up cost",
            "Each command in its own interpreter (`sys.executable -c`), medians of interleaved runs: CPU "
            "time (user + system, `os.wait4`), peak RSS (`VmHWM`), wall time; the whole interpreter, so "
            "the first row is the part that is Python itself.",
            markdown_table(imports.round(3)),
        ]
    return "\n\n".join(parts) + "\n"


WIDE_HORIZONS = (200,)
"""Horizons of the warm table with the DAQP rows only (the other solvers take minutes there)."""


def write(
    out_dir: Path,
    progress: Callable[[str], None] | None = None,
    horizons: Iterable[int] = HORIZONS,
    solvers: Iterable[str] | None = None,
) -> Path:
    """Time every solver at every horizon (the DAQP rows also at :data:`WIDE_HORIZONS`), the
    cold-cache rows, the in-run step times, the controllers and the imports; write
    ``out_dir/solve_time_bench.md`` and the rows as ``solve_time_bench.json`` beside it (a
    ``table`` key tells warm, cold, in-run and import rows apart)."""
    horizons = tuple(horizons)
    say = progress or (lambda _m: None)
    start_load = bench.load_text()
    overhead = bench.clock_overhead_ns()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # solver back ends warn about matrix conversions
        table = bench.bench_table(horizons, solvers, progress=progress)
        if horizons == HORIZONS:
            wide = bench.bench_table(WIDE_HORIZONS, ("daqp",), progress=progress)
            table = pd.concat([table, wide], ignore_index=True)
        cold_horizons = bench.COLD_HORIZONS if horizons == HORIZONS else horizons
        cold = bench.cold_table(cold_horizons, progress=progress)
        in_run = bench.in_run_table(progress=progress)
    say("controller step times in the paper runs")
    controllers = bench.controller_table()
    say("import and start-up cost")
    imports = bench.import_costs()
    load = (start_load, bench.load_text())
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = pd.concat(
        [
            table.assign(table="warm", clock="wall"),
            cold.assign(table="cold"),
            in_run.assign(table="in_run"),
            imports.assign(table="imports"),
        ],
        ignore_index=True,
    )
    bench.write_json(rows, out_dir / JSON_NAME)
    command = "cacc-mpc docs solve_time" + ("" if horizons == HORIZONS else f" (N = {', '.join(map(str, horizons))})")
    text = document(
        table, command, controllers, cold=cold, in_run=in_run, imports=imports, load=load, overhead_ns=overhead
    )
    return write_text(out_dir / NAME, text)
