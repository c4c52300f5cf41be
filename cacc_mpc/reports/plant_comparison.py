"""Every scenario factory with every reference controller and the MPC on two plants: does a
controller that is safe on the first-order lag stay safe on the detailed plant (engine,
gearbox, brake actuator, tyre slip)? ``comparison_table()`` runs them all (70 runs, about
5 minutes on two cores); ``scripts/plant_comparison.py`` writes ``docs/plant_comparison.md``.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

import pandas as pd

from .. import metrics, scenarios
from ..result import Result
from ..simulation import simulate

CONTROLLERS = ("acc", "cacc", "ploeg", "ctg", "mpc")
CASES = {
    "paper_braking mu=0.8": lambda c, p: scenarios.paper_braking(0.8, c, plant=p),
    "paper_braking mu=0.5": lambda c, p: scenarios.paper_braking(0.5, c, plant=p),
    "paper_oscillation T=40 s": lambda c, p: scenarios.paper_oscillation(40.0, c, plant=p),
    "paper_oscillation T=20 s": lambda c, p: scenarios.paper_oscillation(20.0, c, plant=p),
    "cut_in": lambda c, p: scenarios.cut_in(c, plant=p),
    "stop_and_go": lambda c, p: scenarios.stop_and_go(c, plant=p),
    "wet_patch": lambda c, p: scenarios.wet_patch(c, plant=p),
}


def safety_figures(result: Result) -> dict[str, object]:
    """Collision, smallest gap (and whose) and largest deceleration over every follower.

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


def run_case(case: str, controller: str, plant: str) -> dict[str, object]:
    """One run's safety figures over every follower (:func:`safety_figures`)."""
    result = simulate(CASES[case](controller, plant))
    return {"case": case, "controller": controller, "plant": plant, **safety_figures(result)}


def comparison_table(workers: int | None = None) -> pd.DataFrame:
    """Both plants side by side, one row per case and controller."""
    jobs = [(case, c, p) for case in CASES for c in CONTROLLERS for p in ("lag", "detailed")]
    with ProcessPoolExecutor(workers) as pool:
        rows = list(pool.map(run_case, *zip(*jobs, strict=True)))
    long = pd.DataFrame(rows)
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
