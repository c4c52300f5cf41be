"""Write docs/loop_speed.md: how much the harness costs over a bare NumPy loop
(:mod:`cacc_mpc.reports.loop_speed`; a few minutes). Same as ``cacc-mpc docs loop_speed
--out docs``; the module's ``write`` takes the run's options."""

import sys
from pathlib import Path

from cacc_mpc.cli import main

root = Path(__file__).resolve().parent.parent
sys.exit(main(["docs", "loop_speed", "--out", str(root / "docs")]))
