"""Every scenario factory with every reference controller and the MPC on two plants: does a
controller that is safe on the first-order lag stay safe on the detailed plant (engine,
gearbox, brake actuator, tyre slip)? ``comparison_table()`` runs them all (70 runs, about
5 minutes on two cores); :func:`write` writes ``docs/plant_comparison.md``
(``cacc-mpc docs plant_comparison --out docs``).

The 70 runs go through :func:`cacc_mpc.studies.sweep` over (case, controller, plant) of
:func:`case_scenario`, with :func:`safety` as the metric: its executors, its progress bar and
its run cache (``cache_dir``) serve this page as they serve a study.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pandas as pd

from .. import metrics, scenarios
from ..errors import SimulationError
from ..result import Result
from ..scenario import Scenario
from ..simulation import simulate
from ..studies import sweep
from .markdown import markdown_table, write_text

NAME = "plant_comparison.md"

CONTROLLERS = ("acc", "cacc", "ploeg", "ctg", "mpc")
CASES = {
    "paper_braking mu=0.8": lambda c, p: scenarios.paper_braking(0.8, c, plant=p),
    "paper_braking mu=0.5": lambda c, p: scenarios.paper_braking(0.5, c, plant=p),
    "paper_oscillation T=40 s": lambda c, p: scenarios.paper_oscillation(40.0, c, plant=p),
    "paper_oscillation T=20 s": lambda c, p: scenarios.paper_oscillation(20.0, c, plant=p),
    "cut_in": lambda c, p: scenarios.cut_in(c, plant=p, leader_lag_s=None),
    "stop_and_go": lambda c, p: scenarios.stop_and_go(c, plant=p, leader_lag_s=None),
    "wet_patch": lambda c, p: scenarios.wet_patch(c, plant=p, leader_lag_s=None),
}
"""The runs of each comparison; the leader lag-free in every one (the paper's imposed leader),
so that only the followers' plant differs between the columns."""


PLANTS = ("lag", "detailed")


def case_scenario(case: str = "cut_in", controller: str = "acc", plant: str = "lag") -> Scenario:
    """The scenario of ``case`` (a key of :data:`CASES`) with ``controller`` on ``plant``."""
    return CASES[case](controller, plant)


def safety_figures(result: Result) -> dict[str, Any]:
    """A run's safety figures over every follower: collision, the smallest gap and the
    follower that has it, the largest deceleration.

    :func:`metrics.summarize` has one row per vehicle, leader first;
    :func:`metrics.worst_follower` leaves the leader out itself, and the deceleration is the
    largest of rows 1 … n−1 (the leader's braking is imposed, not a controller's)."""
    table = metrics.summarize(result)
    worst, gap = metrics.worst_follower(table, "min_gap_m")
    return {
        "collided": result.collided,
        "min_gap_m": gap,
        "worst_vehicle": worst,
        "max_decel_mps2": float(table["max_decel_mps2"].iloc[1:].max()),
    }


safety = safety_figures
"""The sweep metric of :func:`comparison_table` (the same function)."""


def run_case(case: str, controller: str, plant: str) -> dict[str, object]:
    """One run's safety figures over every follower."""
    return {
        "case": case,
        "controller": controller,
        "plant": plant,
        **safety(simulate(case_scenario(case, controller, plant))),
    }


def comparison_table(
    workers: int | None = None,
    *,
    executor: str = "processes",
    cache_dir: str | os.PathLike[str] | None = None,
    progress: bool = False,
) -> pd.DataFrame:
    """Both plants side by side, one row per case and controller (the runs through
    :func:`cacc_mpc.studies.sweep` with ``executor``, ``workers``, ``cache_dir``, ``progress``).

    Raises :class:`SimulationError` naming the runs that raised: a page with a hole in it
    would read as a safe run.
    """
    grid = {"case": list(CASES), "controller": list(CONTROLLERS), "plant": list(PLANTS)}
    long = sweep(
        case_scenario, grid, metrics=safety, executor=executor, workers=workers, cache_dir=cache_dir, progress=progress
    )
    failed = long[long["status"] == "error"]
    if not failed.empty:
        raise SimulationError(
            "plant comparison runs failed: "
            + "; ".join(f"{r.case} {r.controller} {r.plant}: {r.error}" for r in failed.itertuples())
        )
    wide = long.pivot_table(
        index=["case", "controller"],
        columns="plant",
        values=["collided", "min_gap_m", "worst_vehicle", "max_decel_mps2"],
        aggfunc="first",
    )
    wide.columns = [f"{value}_{plant}" for value, plant in wide.columns]
    wide = wide.reset_index()
    wide["only_detailed_collides"] = wide["collided_detailed"].astype(bool) & ~wide["collided_lag"].astype(bool)
    return wide


def document(table: pd.DataFrame) -> str:
    """The Markdown page of :func:`comparison_table`."""
    worse = table[table["only_detailed_collides"]]
    lines = [
        "# The controllers on the lag plant and on the detailed plant",
        "",
        "Written by `cacc-mpc docs plant_comparison --out docs`. Every scenario factory with every controller, on",
        'the first-order lag (τ = 0.5 s) and on the detailed plant (`plant="detailed"`, see',
        "`docs/detailed_plant.md`); the smallest gap and the largest deceleration over every",
        "follower (`worst_vehicle`: the follower with the smallest gap, 1 = the first behind the leader).",
        "",
        markdown_table(table.round(3)),
        "",
        f"Runs that collide on the detailed plant but not on the lag plant: {len(worse)}"
        + ("." if worse.empty else ": " + "; ".join(f"{r.case} with {r.controller}" for r in worse.itertuples()) + "."),
        "",
    ]
    return "\n".join(lines)


def write(out_dir: Path, progress: Callable[[str], None] | None = None, workers: int | None = None) -> Path:
    """Run both plants (on ``workers`` processes, one per core if None) and write
    ``out_dir/plant_comparison.md``."""
    if progress is not None:
        progress(f"{len(CASES) * len(CONTROLLERS) * len(PLANTS)} runs on both plants")
    return write_text(Path(out_dir) / NAME, document(comparison_table(workers, progress=progress is not None)))
