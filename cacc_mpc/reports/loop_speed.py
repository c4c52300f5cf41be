"""``docs/loop_speed.md``: how much the harness costs over a bare NumPy loop of the same cars.

Both integrate the 8-car ``paper_oscillation`` with the CTG law (h = 1.2 s) and the exact
lag discretisation: ``cacc_mpc.simulate`` against the vectorised reference
:func:`bare_ctg_loop` (the speed floor; ``benchmarks/bench_loop.py`` times the same pair). The two take turns
(the order alternates from round to round, so that other work on a shared machine weighs on
both alike); the ratio reported is the median of the per-round ratios, next to the median
time of each. The speeds of the two must agree (checked) before anything is timed.

    cacc-mpc docs loop_speed --out docs
    loop_speed.write(Path("docs"), duration_s=300.0, rounds=9)

A timing: the runs are timed here, in this process, never through a sweep's pool or cache.
"""

from __future__ import annotations

import contextlib
import math
import os
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .. import scenarios
from ..controllers.base import ControllerContext, Observation
from ..errors import SimulationError
from ..leader import leader_trajectory
from ..plants import PlantGroups
from ..scenario import Scenario
from ..simulation import simulate
from .markdown import write_text

NAME = "loop_speed.md"
N_VEHICLES = 8
TIME_GAP_S = 1.2


def oscillation(duration_s: float = 300.0) -> Scenario:
    """The run both loops integrate."""
    return scenarios.paper_oscillation(
        n_vehicles=N_VEHICLES, controller="ctg", time_gap_s=TIME_GAP_S, duration_s=duration_s
    )


def bare_ctg_loop(scenario: Scenario) -> np.ndarray:
    """Integrate ``scenario`` (CTG followers, lag plant) and return the speeds (vehicles × steps)."""
    dt, n_steps = scenario.step_s, scenario.n_steps
    t = np.arange(n_steps) * dt
    lx, lv, la = leader_trajectory(scenario.leader.profile, scenario.leader.initial_position_m, t)
    f = scenario.followers
    laws: list[Any] = [c.controller for c in f]  # CTG configs (the loop computes their law)
    h = np.array([law.time_gap_s for law in laws])
    lam = np.array([law.gain_lambda_1ps for law in laws])
    d0 = np.array([law.standstill_gap_m for law in laws])
    tau = np.array([c.plant.lag_s for c in f])
    length = np.array([scenario.leader.length_m] + [c.length_m for c in f])
    decay = np.exp(-dt / tau)
    c_v, c_x = tau * (1 - decay), tau * (dt - tau * (1 - decay))
    x = np.empty(len(f) + 1)
    x[0] = lx[0]
    for i, c in enumerate(f, 1):
        x[i] = x[i - 1] - length[i - 1] - c.initial_gap_m
    v = np.array([lv[0]] + [c.initial_speed_mps for c in f])
    a = np.zeros(len(f) + 1)
    speeds = np.empty((len(f) + 1, n_steps))
    tyre = scenario.road.mu * 9.81
    for k in range(n_steps):
        speeds[:, k] = v
        gap = x[:-1] - length[:-1] - x[1:]
        u = np.clip(((v[:-1] - v[1:]) - lam * (d0 + h * v[1:] - gap)) / h, -min(5.0, tyre), min(2.0, tyre))
        da = a[1:] - u
        x[1:] += v[1:] * dt + 0.5 * dt * dt * u + da * c_x
        v[1:] += u * dt + da * c_v
        a[1:] = u + da * decay
        if k + 1 < n_steps:
            x[0], v[0], a[0] = lx[k + 1], lv[k + 1], la[k + 1]
    if not math.isfinite(speeds.sum()):
        raise SimulationError("the bare NumPy loop diverged (non-finite speeds)")
    return speeds


def machine() -> str:
    """Processor, core count, Python and NumPy versions."""
    cpu = platform.processor() or platform.machine()
    with contextlib.suppress(OSError, StopIteration):  # no /proc/cpuinfo: platform's name stays
        with open("/proc/cpuinfo", encoding="utf-8") as info:
            cpu = next(line.split(":", 1)[1].strip() for line in info if line.startswith("model name"))
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, NumPy {np.__version__}"


def _parts(scenario: Scenario) -> dict[str, float]:
    """Wall times [s] of what the harness cannot do without, run alone for as many steps: the
    plants' integration (:class:`~cacc_mpc.plants.PlantGroups`, all followers per step) and
    the control laws (each follower's ``step`` on a fixed observation in steady following, which may
    take a shorter path through a law than live inputs do)."""
    followers, n_steps, dt = scenario.followers, scenario.n_steps, scenario.step_s
    n = len(followers)
    v, a, x, u, mu = np.full(n, 20.0), np.zeros(n), np.zeros(n), np.zeros(n), np.full(n, scenario.road.mu)
    plants = PlantGroups([f.plant for f in followers], dt, v, a)
    start = time.perf_counter()
    for _ in range(n_steps):
        plants.step(x, v, a, u, mu)
    plant_s = time.perf_counter() - start
    steps = []
    for i, f in enumerate(followers, start=1):
        controller = f.controller.build(ControllerContext(i, f.length_m, f.plant.lag_s, dt, scenario.radar))
        controller.reset()
        steps.append(controller.step)
    obs = Observation(speed_mps=20.0, range_m=26.0, range_rate_mps=0.0, target_id=0, set_speed_mps=f.set_speed_mps)
    start = time.perf_counter()
    for k in range(n_steps):
        obs.time_s = k * dt
        for step in steps:
            step(obs)
    return {"plant_s": plant_s, "laws_s": time.perf_counter() - start}


def measure(duration_s: float, rounds: int) -> dict[str, float]:
    """Median wall times [s] of the harness and the bare loop and the median of their ratios."""
    scenario = oscillation(duration_s)
    np.testing.assert_allclose(bare_ctg_loop(scenario), simulate(scenario).speed_mps, atol=1e-9)
    runs = {"harness": lambda: simulate(scenario), "bare": lambda: bare_ctg_loop(scenario)}
    times: dict[str, list[float]] = {"harness": [], "bare": [], "plant": [], "laws": []}
    for k in range(rounds):
        for name in ("harness", "bare") if k % 2 == 0 else ("bare", "harness"):
            start = time.perf_counter()
            runs[name]()
            times[name].append(time.perf_counter() - start)
        parts = _parts(scenario)
        times["plant"].append(parts["plant_s"])
        times["laws"].append(parts["laws_s"])
    ratios = [h / b for h, b in zip(times["harness"], times["bare"], strict=True)]
    return {
        "harness_s": statistics.median(times["harness"]),
        "bare_s": statistics.median(times["bare"]),
        "plant_s": statistics.median(times["plant"]),
        "laws_s": statistics.median(times["laws"]),
        "ratio": statistics.median(ratios),
        "ratio_min": min(ratios),
        "ratio_max": max(ratios),
        "n_steps": scenario.n_steps,
    }


def _command(duration_s: float, rounds: int) -> str:
    """How the page was made: the docs command for the defaults, else the call with its options."""
    if (duration_s, rounds) == (300.0, 9):
        return "`cacc-mpc docs loop_speed --out docs` (300 s, 9 rounds)"
    return f"`cacc_mpc.reports.loop_speed.write(out_dir, duration_s={duration_s:g}, rounds={rounds})`"


def document(numbers: dict[str, float], duration_s: float, rounds: int) -> str:
    steps = int(numbers["n_steps"])
    per_step = {name: 1e6 * numbers[f"{name}_s"] / steps for name in ("harness", "bare", "plant", "laws")}
    rest = numbers["harness_s"] - numbers["plant_s"] - numbers["laws_s"]
    return f"""# Cost of the harness over a bare NumPy loop

Written by {_command(duration_s, rounds)};
measured on {machine()}. Other work may have shared the machine: the two loops take turns,
the order alternating from round to round, and the ratio is the median of the {rounds}
per-round ratios.

The run: the {N_VEHICLES}-car `paper_oscillation` ({duration_s:g} s, {steps} steps of
10 ms), CTG law with h = {TIME_GAP_S} s on the lag plant. The harness is
`cacc_mpc.simulate` (sensors, V2V channel, one controller object per car, every signal
recorded); the bare loop (`benchmarks/numpy_floor.py`) computes the same law and the same
exact lag discretisation for all cars in a few NumPy operations per step, without a channel
(the CTG law uses none). Their speeds agree within 1e-9 m/s (checked before timing). The
same pair runs side by side in `pytest benchmarks/bench_loop.py --benchmark-enable`.

| loop | median wall time [s] | per step [µs] |
|---|---|---|
| harness (`cacc_mpc.simulate`) | {numbers["harness_s"]:.3f} | {per_step["harness"]:.1f} |
| bare NumPy loop | {numbers["bare_s"]:.3f} | {per_step["bare"]:.1f} |

**Ratio harness / bare: {numbers["ratio"]:.2f}** (median; the rounds ranged from
{numbers["ratio_min"]:.2f} to {numbers["ratio_max"]:.2f}).

Where the harness's time goes, each part run alone for as many steps (medians):

| part | wall time [s] | per step [µs] | share of the harness |
|---|---|---|---|
| plant integration (`PlantGroups.step`, all followers) | {numbers["plant_s"]:.3f} | {per_step["plant"]:.1f} | \
{numbers["plant_s"] / numbers["harness_s"]:.0%} |
| control laws ({N_VEHICLES - 1} controllers' `step`) | {numbers["laws_s"]:.3f} | {per_step["laws"]:.1f} | \
{numbers["laws_s"] / numbers["harness_s"]:.0%} |
| the rest: the loop (sensing, V2V channel, observations, contract checks, recording), setup and result | {rest:.3f} | \
{1e6 * rest / steps:.1f} | {rest / numbers["harness_s"]:.0%} |
"""


def write(
    out_dir: Path, progress: Callable[[str], None] | None = None, duration_s: float = 300.0, rounds: int = 9
) -> Path:
    """Time both loops ``rounds`` times over ``duration_s`` and write ``out_dir/loop_speed.md``."""
    if progress is not None:
        progress(f"harness against the bare loop, {rounds} rounds of {duration_s:g} s")
    return write_text(Path(out_dir) / NAME, document(measure(duration_s, rounds), duration_s, rounds))
