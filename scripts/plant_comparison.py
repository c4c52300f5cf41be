"""Write docs/plant_comparison.md: every factory and controller on the lag and on the
detailed plant (:mod:`cacc_mpc.reports.plant_comparison`); about 5 min on two cores.

Run: ``python scripts/plant_comparison.py [--out docs/plant_comparison.md]``."""

from __future__ import annotations

import argparse
from pathlib import Path

from cacc_mpc.reports.markdown import write_text
from cacc_mpc.reports.plant_comparison import comparison_table, document


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/plant_comparison.md")
    args = parser.parse_args()
    text = document(comparison_table())
    write_text(Path(args.out), text)
    print(text)


if __name__ == "__main__":
    main()
