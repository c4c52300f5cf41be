"""Run the MPC's result tables and rewrite ``docs/mpc.md`` (:mod:`cacc_mpc.reports.mpc`).

The time-gap study (36 searches, about 15 minutes on two cores) is cached in
``docs/mpc_time_gap_study.csv``; delete that file to compute it again. Same as
``cacc-mpc docs mpc --out docs``.
"""

import sys
from pathlib import Path

from cacc_mpc.reports import mpc

if __name__ == "__main__":
    root = Path(__file__).resolve().parent.parent
    print(mpc.write(root / "docs", progress=lambda message: print(message, file=sys.stderr, flush=True)))
