"""Run the paper's four runs for the reference controllers and rewrite the report.

Same as ``cacc-mpc reproduce --out out/paper --doc docs/paper_reproduction.md``.
"""

import sys
from pathlib import Path

from cacc_mpc.cli import main

root = Path(__file__).resolve().parent.parent
sys.exit(
    main(["reproduce", "--out", str(root / "out" / "paper"), "--doc", str(root / "docs" / "paper_reproduction.md")])
)
