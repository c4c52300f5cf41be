"""Write ``docs/degraded_modes.md`` (:mod:`cacc_mpc.reports.degraded_modes`; about two
minutes on two cores). Same as ``cacc-mpc docs degraded_modes --out docs``."""

import sys
from pathlib import Path

from cacc_mpc.reports import degraded_modes

if __name__ == "__main__":
    root = Path(__file__).resolve().parent.parent
    print(degraded_modes.write(root / "docs", progress=lambda m: print(m, file=sys.stderr, flush=True)))
