"""The names of the per-vehicle signals a run records, shared by what a run is
(:mod:`cacc_mpc.scenario`, which sizes a run's memory from them) and what it gives
(:mod:`cacc_mpc.result`, which holds one array per name and re-exports them)."""

from __future__ import annotations

__all__ = ["INTEGER_SIGNALS", "SIGNALS"]

SIGNALS = (
    "position_m",
    "speed_mps",
    "accel_mps2",
    "accel_cmd_mps2",
    "gap_m",
    "range_rate_mps",
    "ttc_inv_1ps",
    "mode",
    "msg_age_s",
    "solve_time_s",
    "iterations",
    "solver_status",
    "mu",
    "mu_estimate",
)
"""The per-vehicle arrays of a :class:`~cacc_mpc.result.Result` (besides ``time_s``)."""
INTEGER_SIGNALS = ("mode", "iterations", "solver_status")
"""The integer-coded ones among :data:`SIGNALS` (the others are float, NaN where not applicable)."""
