"""Write ``docs/detailed_plant.md`` and ``docs/figures/detailed_plant_*.png``
(:mod:`cacc_mpc.reports.detailed_plant`; about two minutes on two cores). Same as
``cacc-mpc docs detailed_plant --out docs``."""

import sys
from pathlib import Path

import matplotlib

from cacc_mpc.reports import detailed_plant

if __name__ == "__main__":
    matplotlib.use("Agg")
    root = Path(__file__).resolve().parent.parent
    print(detailed_plant.write(root / "docs", progress=lambda m: print(m, file=sys.stderr, flush=True)))
