"""Write docs/plant_comparison.md: every factory and controller on the lag and on the detailed
plant (:mod:`cacc_mpc.reports.plant_comparison`; about 5 min on two cores). Same as ``cacc-
mpc docs plant_comparison --out docs``; the module's ``write`` takes the run's options."""

import sys
from pathlib import Path

from cacc_mpc.cli import main

root = Path(__file__).resolve().parent.parent
sys.exit(main(["docs", "plant_comparison", "--out", str(root / "docs")]))
