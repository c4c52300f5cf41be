"""Every scenario factory with every controller on the lag and on the detailed plant:
collisions and the smallest gap over every follower; writes docs/plant_comparison.md.

Run: ``python scripts/plant_comparison.py [--out docs/plant_comparison.md]`` (about 5 min
on two cores)."""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pandas as pd

from cacc_mpc import metrics, scenarios, simulate
from cacc_mpc.reproduction import markdown_table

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


def run_case(case: str, controller: str, plant: str) -> dict[str, object]:
    """One run's safety figures over every follower."""
    result = simulate(CASES[case](controller, plant))
    table = metrics.summarize(result).iloc[1:]
    worst, gap = metrics.worst_follower(table, "min_gap_m")
    return {
        "case": case,
        "controller": controller,
        "plant": plant,
        "collided": result.collided,
        "min_gap_m": gap,
        "worst_vehicle": worst,
        "max_decel_mps2": float(table["max_decel_mps2"].max()),
    }


def comparison_table(workers: int | None = None) -> pd.DataFrame:
    """Both plants side by side, one row per case and controller."""
    jobs = [(case, c, p) for case in CASES for c in CONTROLLERS for p in ("lag", "detailed")]
    with ProcessPoolExecutor(workers) as pool:
        rows = list(pool.map(run_case, *zip(*jobs, strict=True)))
    long = pd.DataFrame(rows)
    wide = long.pivot_table(
        index=["case", "controller"],
        columns="plant",
        values=["collided", "min_gap_m", "max_decel_mps2"],
        aggfunc="first",
    )
    wide.columns = [f"{value}_{plant}" for value, plant in wide.columns]
    wide = wide.reset_index()
    wide["only_detailed_collides"] = wide["collided_detailed"].astype(bool) & ~wide["collided_lag"].astype(bool)
    return wide


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/plant_comparison.md")
    args = parser.parse_args()
    table = comparison_table()
    worse = table[table["only_detailed_collides"]]
    lines = [
        "# The controllers on the lag plant and on the detailed plant",
        "",
        "Written by `scripts/plant_comparison.py`. Every scenario factory with every controller, on",
        'the first-order lag (τ = 0.5 s) and on the detailed plant (`plant="detailed"`, see',
        "`docs/detailed_plant.md`); the smallest gap and the largest deceleration over every",
        "follower.",
        "",
        markdown_table(table.round(3)),
        "",
        f"Runs that collide on the detailed plant but not on the lag plant: {len(worse)}"
        + ("." if worse.empty else ": " + "; ".join(f"{r.case} with {r.controller}" for r in worse.itertuples()) + "."),
        "",
    ]
    Path(args.out).write_text("\n".join(lines), encoding="utf-8")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
