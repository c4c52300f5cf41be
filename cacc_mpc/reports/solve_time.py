"""``docs/solve_time_bench.md`` (and ``.json``): the MPC's per-step solve time with every
solver on recorded QP steps, against the bare solvers and the floor, per horizon
(:func:`cacc_mpc.bench.bench_table`), and the controllers' step times in the paper's runs
(:func:`cacc_mpc.bench.controller_table`).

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


def document(table: pd.DataFrame, command: str, controllers: pd.DataFrame | None = None) -> str:
    """The Markdown: the machine and ``command``, one table per horizon, the controllers' table."""
    parts = [f"Measured on {bench.machine_description()} with `{command}`."]
    for horizon, block in table.groupby("horizon"):
        parts += [f"N = {horizon}", markdown_table(block[COLUMNS].round(4))]
    if controllers is not None:
        parts += ["Controller step times", markdown_table(controllers.round(2))]
    return "\n\n".join(parts) + "\n"


def write(
    out_dir: Path,
    progress: Callable[[str], None] | None = None,
    horizons: Iterable[int] = HORIZONS,
    solvers: Iterable[str] | None = None,
) -> Path:
    """Time every solver at every horizon and the controllers; write ``out_dir/solve_time_bench.md``
    and the table as ``solve_time_bench.json`` beside it."""
    horizons = tuple(horizons)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # solver back ends warn about matrix conversions
        table = bench.bench_table(horizons, solvers, progress=progress)
    if progress is not None:
        progress("controller step times in the paper runs")
    controllers = bench.controller_table()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    bench.write_json(table, out_dir / JSON_NAME)
    command = "cacc-mpc docs solve_time" + ("" if horizons == HORIZONS else f" (N = {', '.join(map(str, horizons))})")
    return write_text(out_dir / NAME, document(table, command, controllers))
