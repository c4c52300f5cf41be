"""The speed floor: a bare NumPy loop integrating the 8-car ``paper_oscillation`` with the
CTG law and the exact lag, vectorised over vehicles, no channel, no recording of extras.

The harness is measured against it (our budget: at most 10× this loop's time).
"""

from __future__ import annotations

from cacc_mpc.reports.loop_speed import bare_ctg_loop

__all__ = ["bare_ctg_loop"]
