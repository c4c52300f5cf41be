"""Write the throughput section of docs/studies.md: runs per second of one sweep on each
executor (:mod:`cacc_mpc.reports.studies_throughput`; about 10 min on two cores). Same as
``cacc-mpc docs studies_throughput --out docs``; the module's ``write`` takes the run's
options."""

import sys
from pathlib import Path

from cacc_mpc.cli import main

root = Path(__file__).resolve().parent.parent
sys.exit(main(["docs", "studies_throughput", "--out", str(root / "docs")]))
