"""Write docs/plant_comparison.md: every factory and controller on the lag and on the
detailed plant (:mod:`cacc_mpc.reports.plant_comparison`); about 5 min on two cores.

Run: ``python scripts/plant_comparison.py [--out docs/plant_comparison.md]``."""

from __future__ import annotations

import argparse
from pathlib import Path

from cacc_mpc.reports.plant_comparison import comparison_table
from cacc_mpc.reproduction import markdown_table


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
        "follower (`worst_vehicle`: the follower with the smallest gap, 1 = the first behind the leader).",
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
