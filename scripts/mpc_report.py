"""Run the MPC's result tables and rewrite ``docs/mpc.md``.

The time-gap study (36 searches, about 15 minutes on two cores) is cached in
``docs/mpc_time_gap_study.csv``; delete that file to compute it again.
"""

import sys
from pathlib import Path

from cacc_mpc.mpc_report import write_report

root = Path(__file__).resolve().parent.parent
path = write_report(
    root / "docs" / "mpc.md",
    study_csv=root / "docs" / "mpc_time_gap_study.csv",
    progress=lambda message: print(message, file=sys.stderr, flush=True),
)
print(path)
