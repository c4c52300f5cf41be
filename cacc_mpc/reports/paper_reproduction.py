"""``docs/paper_reproduction.md``: the paper's four runs for its reference controllers beside
its published values, the shipped template ``paper_reproduction.md`` filled with numbers
computed from the runs and its prose's claims checked (:func:`cacc_mpc.reproduction.write_report`).

``cacc-mpc reproduce --doc`` writes the same document after the main job (which adds the MPC
and the CTG law, left out of this report). The runs are whole results (the figures, the
reaction times and the traces behind the claims need every signal), so they go through
:func:`cacc_mpc.reproduction.run_all` and its process pool rather than a sweep, whose rows
are scalar metrics.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from .. import reproduction

NAME = "paper_reproduction.md"
TEMPLATE = NAME
"""The shipped template this document fills."""


def write(out_dir: Path, progress: Callable[[str], None] | None = None, workers: int = 1) -> Path:
    """Run the paper's runs for the reference controllers (on ``workers`` processes) and write
    ``out_dir/paper_reproduction.md``."""
    reproduction.check_template(reproduction.REPORT_TEMPLATE)  # before the runs
    runs = reproduction.run_all(progress, workers=workers)
    table = reproduction.reproduction_table(runs)
    return reproduction.write_report(table, Path(out_dir) / NAME, runs, progress=progress)
