"""How much the harness costs over a bare NumPy loop of the same cars, written into docs/loop_speed.md.

Both integrate the 8-car ``paper_oscillation`` with the CTG law (h = 1.2 s) and the exact
lag discretisation (:mod:`benchmarks.bench_loop`): ``cacc_mpc.simulate`` against the
vectorised reference :func:`benchmarks.numpy_floor.bare_ctg_loop`. The two take turns
(the order alternates from round to round, so that other work on a shared machine weighs on
both alike); the ratio reported is the median of the per-round ratios, next to the median
time of each. The speeds of the two must agree (checked) before anything is timed.

    python scripts/loop_speed.py [--duration-s 300] [--rounds 9] [--doc docs/loop_speed.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import cacc_mpc  # noqa: E402
from benchmarks.bench_loop import N_VEHICLES, TIME_GAP_S, oscillation  # noqa: E402
from benchmarks.numpy_floor import bare_ctg_loop  # noqa: E402
from cacc_mpc.controllers.base import ControllerContext, Observation  # noqa: E402
from cacc_mpc.plants import PlantGroups  # noqa: E402


def machine() -> str:
    """Processor, core count, Python and NumPy versions."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as info:
            cpu = next(line.split(":", 1)[1].strip() for line in info if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, NumPy {np.__version__}"


def _parts(scenario: cacc_mpc.Scenario) -> dict[str, float]:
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
        controller = f.controller.build(ControllerContext(i, f.length_m, f.plant.lag_s, dt))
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
    np.testing.assert_allclose(bare_ctg_loop(scenario), cacc_mpc.simulate(scenario).speed_mps, atol=1e-9)
    runs = {"harness": lambda: cacc_mpc.simulate(scenario), "bare": lambda: bare_ctg_loop(scenario)}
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


def document(numbers: dict[str, float], duration_s: float, rounds: int) -> str:
    steps = int(numbers["n_steps"])
    per_step = {name: 1e6 * numbers[f"{name}_s"] / steps for name in ("harness", "bare", "plant", "laws")}
    rest = numbers["harness_s"] - numbers["plant_s"] - numbers["laws_s"]
    return f"""# Cost of the harness over a bare NumPy loop

Written by `python scripts/loop_speed.py --duration-s {duration_s:g} --rounds {rounds}`;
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=300.0)
    parser.add_argument("--rounds", type=int, default=9)
    parser.add_argument("--doc", type=Path, default=ROOT / "docs" / "loop_speed.md")
    parser.add_argument("--no-doc", action="store_true", help="print the numbers only")
    args = parser.parse_args(argv)
    if args.rounds < 1 or not args.duration_s > 0:
        parser.error("--rounds must be >= 1 and --duration-s > 0")
    numbers = measure(args.duration_s, args.rounds)
    print(
        f"harness {numbers['harness_s']:.3f} s, bare {numbers['bare_s']:.3f} s, ratio {numbers['ratio']:.2f} "
        f"({numbers['ratio_min']:.2f}..{numbers['ratio_max']:.2f})"
    )
    if not args.no_doc:
        args.doc.write_text(document(numbers, args.duration_s, args.rounds), encoding="utf-8")
        print(f"wrote {args.doc}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
