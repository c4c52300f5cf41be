"""The paper's evaluation setup shared by the reports and the studies: windows, the published
reference values the MPC is compared with, and the latency and loss grid of the time-gap study.

These are facts of the experiment, not of one document, so the built-in studies
(:mod:`cacc_mpc.studies.builtin`) and the MPC report (:mod:`cacc_mpc.mpc_report`) read them
from here (``mpc_report`` re-exports them under the names it always had).
"""

from __future__ import annotations

from dataclasses import dataclass

from .channel import ChannelConfig

__all__ = [
    "GAIN_WINDOW_S",
    "LATENCIES_S",
    "LOSSES",
    "PAPER_ACC_RMS_MPS2",
    "PAPER_CACC_RMS_MPS2",
    "PAPER_RUNS",
    "PAPER_WINDOW_S",
    "TIME_GAP_GRID_S",
    "PaperRun",
    "channel_for",
]

PAPER_ACC_RMS_MPS2 = {40.0: 0.121, 20.0: 0.248}
"""The paper's RMS acceleration of the 8th car with the commercial ACC, h = 1.1 s, in the
window :data:`PAPER_WINDOW_S` [m/s²], by oscillation period T [s] (*reference*)."""
PAPER_CACC_RMS_MPS2 = {40.0: 0.101, 20.0: 0.170}
"""The paper's RMS acceleration of the 8th car with its CACC, h = 0.6 s (*reference*)."""
PAPER_WINDOW_S = (130.0, 210.0)
"""The paper's plot and RMS window of the oscillatory runs [s]."""
GAIN_WINDOW_S = (130.0, 300.0)
"""Window of the acceleration string gains [s]: from the leader's first oscillation to the end
of the 300 s run, so that the gain sees the steady oscillation, not only its onset."""


@dataclass(frozen=True)
class PaperRun:
    """One of the paper's four runs: ``kind`` "braking" (approach and hard braking of the
    leader on a road of friction ``mu``) or "oscillation" (the leader's sine of period
    ``period_s`` [s] on the dry road)."""

    kind: str
    mu: float = 0.8
    period_s: float | None = None


PAPER_RUNS = {
    "braking_mu0.8": PaperRun("braking", mu=0.8),
    "braking_mu0.5": PaperRun("braking", mu=0.5),
    "oscillation_T40": PaperRun("oscillation", period_s=40.0),
    "oscillation_T20": PaperRun("oscillation", period_s=20.0),
}
"""The paper's named runs, in the paper's order: "Vehicle approaching and sudden braking" on
dry (μ = 0.8) and wet (μ = 0.5) road, "Oscillatory movement" 1 and 2 (T = 40 s, 20 s)."""
LATENCIES_S = (0.02, 0.05, 0.1, 0.2)
"""Mean V2V latencies of the time-gap study [s]: the default 20 ms up to ten times it."""
LOSSES = (0.01, 0.1, 0.3)
"""Packet loss probabilities of the time-gap study [–]."""
TIME_GAP_GRID_S = tuple(round(0.2 + 0.1 * k, 1) for k in range(19))
"""0.2 … 2.0 s: the grid of the smallest-time-gap search."""


def channel_for(latency_s: float, loss: float) -> ChannelConfig:
    """The default channel scaled to mean latency ``latency_s``: std and minimum a quarter of
    it, maximum three times (20 ms gives the default 20 ± 5 ms in [5, 60] ms), the paper's
    loss model (a lost message arrives one broadcast period late) with probability ``loss``."""
    return ChannelConfig(
        latency_mean_s=latency_s,
        latency_std_s=0.25 * latency_s,
        latency_min_s=0.25 * latency_s,
        latency_max_s=3.0 * latency_s,
        loss_probability=loss,
    )
