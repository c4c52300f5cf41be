"""The MPC's results on the paper's runs, written into ``docs/mpc.md``: the names of
:mod:`cacc_mpc.reports.mpc` (where the document is computed) under this older home."""

from __future__ import annotations

from .reports.mpc import (
    GAIN_WINDOW_S,
    GRAVITY_MPS2,
    LATENCIES_S,
    LOSSES,
    PAPER_CACC_RMS_MPS2,
    PAPER_WINDOW_S,
    STUDY_CONTROLLERS,
    TEMPLATE,
    TIME_GAP_GRID_S,
    analysis_table,
    braking_table,
    channel_for,
    degraded_table,
    oscillation_table,
    passes,
    smallest_passing_time_gap,
    solver_table,
    study_markdown,
    time_gap_study,
    write,
    write_report,
)

__all__ = [
    "GAIN_WINDOW_S",
    "GRAVITY_MPS2",
    "LATENCIES_S",
    "LOSSES",
    "PAPER_CACC_RMS_MPS2",
    "PAPER_WINDOW_S",
    "STUDY_CONTROLLERS",
    "TEMPLATE",
    "TIME_GAP_GRID_S",
    "analysis_table",
    "braking_table",
    "channel_for",
    "degraded_table",
    "oscillation_table",
    "passes",
    "smallest_passing_time_gap",
    "solver_table",
    "study_markdown",
    "time_gap_study",
    "write",
    "write_report",
]
