"""Soak run: 8 MPC cars, one hour of simulated stop and go over a lossy, bursty channel.

Measures the wall time and the resident memory along the run (sampled through the progress
stream, 50 samples), and checks that memory stays flat (the result is allocated before the
first step; nothing grows with simulated time) and that the same seed gives the same run.
Not in the default suite (marked slow): ``python -m pytest benchmarks/bench_soak.py -m slow
-n 0 --benchmark-enable -s``; ``python benchmarks/bench_soak.py`` prints the same figures.
"""

from __future__ import annotations

import resource
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import cacc_mpc
from cacc_mpc import scenarios
from cacc_mpc.channel import ChannelConfig

SOAK_CYCLES = 30
"""Stop-and-go cycles of 120 s: one hour."""
SOAK_CHANNEL = ChannelConfig(loss_model="gilbert_elliott", loss_probability=0.1, burst_mean_length=3.0)


def soak_scenario(cycles: int = SOAK_CYCLES, seed: int = 0) -> cacc_mpc.Scenario:
    """8 cars (leader included) with the MPC, ``cycles`` stop-and-go cycles, 10 % bursty loss."""
    return scenarios.stop_and_go("mpc", n_vehicles=8, cycles=cycles, channel=SOAK_CHANNEL, seed=seed)


def _rss_bytes() -> int:
    """Resident set size of this process now (Linux /proc; else the peak so far)."""
    status = Path("/proc/self/status")
    if status.exists():
        for line in status.read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


class MemoryProbe:
    """A text stream for ``simulate(progress=...)`` that samples the resident memory at every
    progress update (50 per run) instead of drawing a bar."""

    def __init__(self) -> None:
        self.samples_bytes: list[int] = []

    def write(self, text: str) -> int:
        if text.startswith("\r"):
            self.samples_bytes.append(_rss_bytes())
        return len(text)

    def flush(self) -> None:
        pass


def soak(cycles: int = SOAK_CYCLES) -> dict[str, float]:
    """Run the soak twice with the same seed; wall time, memory along the first run, equality."""
    sc = soak_scenario(cycles)
    before = _rss_bytes()
    probe = MemoryProbe()
    start = time.perf_counter()
    first = cacc_mpc.simulate(sc, progress=probe)
    wall_s = time.perf_counter() - start
    second = cacc_mpc.simulate(sc)
    samples = np.array(probe.samples_bytes, dtype=float)
    identical = all(
        np.array_equal(first[name], second[name], equal_nan=True)
        for name in ("position_m", "speed_mps", "accel_cmd_mps2", "msg_age_s", "mode", "solver_status")
    )
    return {
        "simulated_s": sc.duration_s,
        "wall_s": wall_s,
        "real_time_factor": sc.duration_s / wall_s,
        "result_estimate_mb": sc.estimated_result_bytes / 1e6,
        "rss_before_mb": before / 1e6,
        "rss_at_10pct_mb": float(samples[len(samples) // 10]) / 1e6,
        "rss_at_end_mb": float(samples[-1]) / 1e6,
        "rss_growth_after_10pct_mb": float(samples[-1] - samples[len(samples) // 10]) / 1e6,
        "collided": float(first.collided),
        "fallback_share": float((first.solver_status[1:] == 2).mean()),
        "identical_for_same_seed": float(identical),
    }


@pytest.mark.slow
def test_bench_soak_one_hour_stop_and_go(benchmark):
    figures = benchmark.pedantic(soak, rounds=1, iterations=1)
    benchmark.extra_info.update(figures)
    print(figures)
    assert figures["identical_for_same_seed"] == 1.0
    assert figures["collided"] == 0.0
    # flat: what the run adds after its first tenth is small against the result itself
    assert figures["rss_growth_after_10pct_mb"] < 0.05 * figures["result_estimate_mb"] + 20.0


def test_soak_scenario_is_one_hour_and_memory_probe_samples():
    # the default suite checks the soak's set-up on one cycle
    sc = soak_scenario(cycles=1)
    assert soak_scenario().duration_s == 3600.0 and sc.n_vehicles == 8
    probe = MemoryProbe()
    cacc_mpc.simulate(sc.replace(duration_s=5.0), progress=probe)
    assert 50 <= len(probe.samples_bytes) <= 51 and min(probe.samples_bytes) > 0


if __name__ == "__main__":
    for name, value in soak(int(sys.argv[1]) if len(sys.argv) > 1 else SOAK_CYCLES).items():
        print(f"{name}: {value:.4g}")
