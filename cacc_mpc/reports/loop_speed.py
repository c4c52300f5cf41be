"""``docs/loop_speed.md``: how much the harness costs over loops of the same cars that do
nothing but the law and the plant.

All integrate the CTG ``paper_oscillation`` (h = 1.2 s) on the exact lag discretisation:
``cacc_mpc.simulate`` against the vectorised reference :func:`bare_ctg_loop` (the speed
floor) and the plain Python loop over the vehicles :func:`plain_ctg_loop`, at 8 cars over
the whole run and at :data:`FLEET_SIZES` cars over a shorter one (``benchmarks/bench_loop.py``
times the same functions). The loops take turns (the order changes from round to round, so
that other work on a shared machine weighs on all alike); each ratio reported is the median
of the per-round ratios, next to the median time of each. Every time is CPU time of this
process (``time.process_time``), and the page states the machine's load before and after.
The speeds of the loops must agree (checked) before anything is timed. The memory of a run
is stated per car and step: the bytes of the recorded arrays and the traced peak.

    cacc-mpc docs loop_speed --out docs
    loop_speed.write(Path("docs"), duration_s=300.0, rounds=9)

A timing: the runs are timed here, in this process, never through a sweep's pool or cache.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import platform
import statistics
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .. import scenarios
from ..controllers.base import ControllerContext, Observation
from ..errors import SimulationError
from ..leader import leader_trajectory
from ..plants import PlantGroups
from ..result import Result
from ..scenario import Scenario
from ..simulation import simulate
from .markdown import write_text

NAME = "loop_speed.md"
N_VEHICLES = 8
TIME_GAP_S = 1.2
FLEET_SIZES = (4, 8, 16, 32, 64)
"""Platoon sizes (cars, leader included) of the scaling table."""
TARGET_OVER_PLAIN = 2.0
"""Budget: the harness at most this many times the plain Python loop's CPU time, at every size."""
TARGET_OVER_BARE_64 = 4.0
"""Budget: the harness at most this many times the vectorised loop's CPU time at 64 cars."""


def oscillation(duration_s: float = 300.0, n_vehicles: int = N_VEHICLES) -> Scenario:
    """The run the loops integrate (``n_vehicles`` cars, leader included)."""
    return scenarios.paper_oscillation(
        n_vehicles=n_vehicles, controller="ctg", time_gap_s=TIME_GAP_S, duration_s=duration_s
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


def plain_ctg_loop(scenario: Scenario) -> np.ndarray:
    """Integrate ``scenario`` (CTG followers, lag plant) car by car in plain Python floats and
    return the speeds (vehicles × steps): the same law and the same exact lag discretisation
    as :func:`bare_ctg_loop`, a ``for`` loop over the vehicles instead of array operations
    (what a researcher writes first), keeping the state it computes (position, speed,
    acceleration and command of every car at every step, as the harness records them). The
    cars are visited from the back of the platoon, so that each law reads the state of the
    car ahead before that car is advanced."""
    dt, n_steps = scenario.step_s, scenario.n_steps
    t = np.arange(n_steps) * dt
    lx, lv, la = (
        row.tolist() for row in leader_trajectory(scenario.leader.profile, scenario.leader.initial_position_m, t)
    )
    f = scenario.followers
    laws: list[Any] = [c.controller for c in f]
    h = [0.0] + [law.time_gap_s for law in laws]
    lam = [0.0] + [law.gain_lambda_1ps for law in laws]
    d0 = [0.0] + [law.standstill_gap_m for law in laws]
    length = [scenario.leader.length_m] + [c.length_m for c in f]
    decay = [0.0] + [math.exp(-dt / c.plant.lag_s) for c in f]
    c_v = [0.0] + [c.plant.lag_s * (1 - d) for c, d in zip(f, decay[1:], strict=True)]
    c_x = [0.0] + [c.plant.lag_s * (dt - c.plant.lag_s * (1 - d)) for c, d in zip(f, decay[1:], strict=True)]
    x = [lx[0]]
    for i, c in enumerate(f, 1):
        x.append(x[i - 1] - length[i - 1] - c.initial_gap_m)
    v = [lv[0]] + [c.initial_speed_mps for c in f]
    a = [0.0] * (len(f) + 1)
    tyre = scenario.road.mu * 9.81
    low, high = -min(5.0, tyre), min(2.0, tyre)
    half_dt2 = 0.5 * dt * dt
    rows = []
    u_all = [la[0]] + [0.0] * len(f)
    back = range(len(f), 0, -1)
    for k in range(n_steps):
        state = (x[:], v[:], a[:])
        for i in back:
            u = ((v[i - 1] - v[i]) - lam[i] * (d0[i] + h[i] * v[i] - (x[i - 1] - length[i - 1] - x[i]))) / h[i]
            u_all[i] = u = low if u < low else high if u > high else u
            da = a[i] - u
            x[i] += v[i] * dt + half_dt2 * u + da * c_x[i]
            v[i] += u * dt + da * c_v[i]
            a[i] = u + da * decay[i]
        rows.append((*state, u_all[:]))
        if k + 1 < n_steps:
            x[0], v[0], a[0] = lx[k + 1], lv[k + 1], la[k + 1]
            u_all[0] = a[0]
    speeds = np.array([row[1] for row in rows]).T
    if not math.isfinite(speeds.sum()):
        raise SimulationError("the plain Python loop diverged (non-finite speeds)")
    return speeds


def machine() -> str:
    """Processor, core count, Python and NumPy versions."""
    cpu = platform.processor() or platform.machine()
    with contextlib.suppress(OSError, StopIteration):  # no /proc/cpuinfo: platform's name stays
        with open("/proc/cpuinfo", encoding="utf-8") as info:
            cpu = next(line.split(":", 1)[1].strip() for line in info if line.startswith("model name"))
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, NumPy {np.__version__}"


def _parts(scenario: Scenario) -> dict[str, float]:
    """CPU times [s] (``time.process_time``) of what the harness cannot do without, run alone
    for as many steps: the plants' integration (:class:`~cacc_mpc.plants.PlantGroups`, all
    followers per step) and the control laws (each follower's ``step`` on a fixed
    observation in steady following, which may take a shorter path through a law than live
    inputs do)."""
    followers, n_steps, dt = scenario.followers, scenario.n_steps, scenario.step_s
    n = len(followers)
    v, a, x, u, mu = np.full(n, 20.0), np.zeros(n), np.zeros(n), np.zeros(n), np.full(n, scenario.road.mu)
    plants = PlantGroups([f.plant for f in followers], dt, v, a)
    start = time.process_time()
    for _ in range(n_steps):
        plants.step(x, v, a, u, mu)
    plant_s = time.process_time() - start
    steps = []
    for i, f in enumerate(followers, start=1):
        controller = f.controller.build(ControllerContext(i, f.length_m, f.plant.lag_s, dt, scenario.radar))
        controller.reset()
        steps.append(controller.step)
    obs = Observation(speed_mps=20.0, range_m=26.0, range_rate_mps=0.0, target_id=0, set_speed_mps=f.set_speed_mps)
    start = time.process_time()
    for k in range(n_steps):
        obs.time_s = k * dt
        for step in steps:
            step(obs)
    return {"plant_s": plant_s, "laws_s": time.process_time() - start}


def measure(duration_s: float, rounds: int) -> dict[str, float]:
    """Median CPU times [s] (``time.process_time``) of the harness and the bare loop (the
    8-car run) and the median of their per-round ratios."""
    scenario = oscillation(duration_s)
    np.testing.assert_allclose(bare_ctg_loop(scenario), simulate(scenario).speed_mps, atol=1e-9)
    runs = {"harness": lambda: simulate(scenario), "bare": lambda: bare_ctg_loop(scenario)}
    times: dict[str, list[float]] = {"harness": [], "bare": [], "plant": [], "laws": []}
    for k in range(rounds):
        for name in ("harness", "bare") if k % 2 == 0 else ("bare", "harness"):
            start = time.process_time()
            runs[name]()
            times[name].append(time.process_time() - start)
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


def _cpu_s(run: Callable[[], object]) -> float:
    """CPU time [s] of ``run()`` in this process (``time.process_time``: the machine's other
    work does not count, as wall time would on a shared machine)."""
    start = time.process_time()
    run()
    return time.process_time() - start


def measure_sizes(duration_s: float, rounds: int, sizes: tuple[int, ...] = FLEET_SIZES) -> list[dict[str, float]]:
    """Per platoon size: median CPU times [s] of the harness, the vectorised loop and the plain
    Python loop over the same run, and the medians of the per-round ratios harness / loop.
    The three take turns within each round, the order rotating from round to round; the
    loops' speeds are checked against the harness's (1e-9 m/s) before anything is timed."""
    rows = []
    for n in sizes:
        scenario = oscillation(duration_s, n)
        speeds = simulate(scenario).speed_mps
        np.testing.assert_allclose(bare_ctg_loop(scenario), speeds, atol=1e-9)
        np.testing.assert_allclose(plain_ctg_loop(scenario), speeds, atol=1e-9)
        runs: dict[str, Callable[[], object]] = {
            "harness": functools.partial(simulate, scenario),
            "bare": functools.partial(bare_ctg_loop, scenario),
            "plain": functools.partial(plain_ctg_loop, scenario),
        }
        names = list(runs)
        times: dict[str, list[float]] = {name: [] for name in names}
        for k in range(rounds):
            for name in names[k % 3 :] + names[: k % 3]:
                times[name].append(_cpu_s(runs[name]))
        rows.append(
            {
                "n_vehicles": n,
                "n_steps": scenario.n_steps,
                **{f"{name}_s": statistics.median(values) for name, values in times.items()},
                "over_bare": statistics.median(h / b for h, b in zip(times["harness"], times["bare"], strict=True)),
                "over_plain": statistics.median(h / p for h, p in zip(times["harness"], times["plain"], strict=True)),
            }
        )
    return rows


def recorded_bytes_per_car_step(result: Result) -> float:
    """Bytes of the vehicle × step arrays a :class:`~cacc_mpc.result.Result` holds, per car and
    step (every signal, diagnostic and plant signal): the constant of a run's memory, which
    grows as cars × steps."""
    n, steps = result.position_m.shape
    arrays = [v for v in vars(result).values() if isinstance(v, np.ndarray) and v.shape == (n, steps)]
    arrays += [v for d in (result.diagnostics, result.plant_signals) for v in d.values()]
    return sum(a.nbytes for a in arrays) / (n * steps)


def traced_peak_bytes(scenario: Scenario) -> int:
    """Peak bytes allocated through Python's allocator (:mod:`tracemalloc`, NumPy's arrays
    included) while ``scenario`` runs and its result is built."""
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        simulate(scenario)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def measure_memory(n_vehicles: int = 64, durations_s: tuple[float, float] = (10.0, 20.0)) -> dict[str, Any]:
    """The recorded bytes per car-step and the peak memory of two runs of ``n_vehicles`` cars
    that differ in duration only, with the slope between them per car-step (the memory a
    further car-step costs) and, for linearity in cars, the peak of a run of half the cars."""
    short, long = (oscillation(d, n_vehicles) for d in durations_s)
    half = oscillation(durations_s[1], n_vehicles // 2)
    peaks = [traced_peak_bytes(s) for s in (short, long, half)]
    slope = (peaks[1] - peaks[0]) / (n_vehicles * (long.n_steps - short.n_steps))
    return {
        "n_vehicles": n_vehicles,
        "durations_s": durations_s,
        "recorded": recorded_bytes_per_car_step(simulate(short)),
        "peak_short": peaks[0],
        "peak_long": peaks[1],
        "peak_half": peaks[2],
        "slope": slope,
        "per_car_step_long": peaks[1] / (n_vehicles * long.n_steps),
        "per_car_step_half": peaks[2] / (n_vehicles // 2 * half.n_steps),
    }


def load() -> str:
    """The machine's load averages over 1, 5 and 15 minutes (``os.getloadavg``)."""
    with contextlib.suppress(OSError, AttributeError):
        return ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return "not available"


def _command(duration_s: float, rounds: int) -> str:
    """How the page was made: the docs command for the defaults, else the call with its options."""
    if (duration_s, rounds) == (300.0, 9):
        return "`cacc-mpc docs loop_speed --out docs` (300 s, 9 rounds)"
    return f"`cacc_mpc.reports.loop_speed.write(out_dir, duration_s={duration_s:g}, rounds={rounds})`"


SCALING_DURATION_S = 60.0
"""Longest run [s] of the scaling table and of the memory runs' longer one (shorter when the page is
made with a shorter ``duration_s``)."""
SCALING_ROUNDS = 5
"""Most rounds per size of the scaling table."""


def _verdict(ok: bool) -> str:
    return "met" if ok else "**not met**"


def _scaling_table(rows: list[dict[str, float]]) -> str:
    lines = [
        "| cars | harness [µs/step] | vectorised NumPy [µs/step] | plain Python [µs/step] | "
        f"harness / vectorised | harness / plain Python (budget ≤ {TARGET_OVER_PLAIN:g}) |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        steps = r["n_steps"]
        lines.append(
            f"| {int(r['n_vehicles'])} | {1e6 * r['harness_s'] / steps:.1f} | {1e6 * r['bare_s'] / steps:.1f} | "
            f"{1e6 * r['plain_s'] / steps:.1f} | {r['over_bare']:.2f} | {r['over_plain']:.2f} "
            f"({_verdict(r['over_plain'] <= TARGET_OVER_PLAIN)}) |"
        )
    return "\n".join(lines)


def document(
    numbers: dict[str, float],
    duration_s: float,
    rounds: int,
    scaling: list[dict[str, float]] | None = None,
    memory: dict[str, Any] | None = None,
    loads: tuple[str, str] = ("not measured", "not measured"),
) -> str:
    """The page: the 8-car comparison and its breakdown, and (when given) the scaling table
    over :data:`FLEET_SIZES` and the memory per car-step."""
    steps = int(numbers["n_steps"])
    per_step = {name: 1e6 * numbers[f"{name}_s"] / steps for name in ("harness", "bare", "plant", "laws")}
    rest = numbers["harness_s"] - numbers["plant_s"] - numbers["laws_s"]
    text = f"""# Cost of the harness over a bare NumPy loop

Written by {_command(duration_s, rounds)};
measured on {machine()}. **Clock: CPU time of this process** (`time.process_time`), not wall
time. The machine's load (`os.getloadavg`, 1, 5 and 15 min) was {loads[0]} when the
measurements started and {loads[1]} when they ended: other work shared the two cores, and
even CPU time grows on a loaded machine (shared caches, frequency), so the loops take turns,
the order changing from round to round, and each ratio is the median of the per-round
ratios.

The run: the {N_VEHICLES}-car `paper_oscillation` ({duration_s:g} s, {steps} steps of
10 ms), CTG law with h = {TIME_GAP_S} s on the lag plant. The harness is
`cacc_mpc.simulate` (sensors, V2V channel, one controller object per car or a batch of
them, every signal recorded); the bare loop (`benchmarks/numpy_floor.py`) computes the same law and the same
exact lag discretisation for all cars in a few NumPy operations per step, without a channel
(the CTG law uses none). Their speeds agree within 1e-9 m/s (checked before timing). The
same pair runs side by side in `pytest benchmarks/bench_loop.py -n 0 --benchmark-enable`.

| loop | median CPU time [s] | per step [µs] |
|---|---|---|
| harness (`cacc_mpc.simulate`) | {numbers["harness_s"]:.3f} | {per_step["harness"]:.1f} |
| bare NumPy loop | {numbers["bare_s"]:.3f} | {per_step["bare"]:.1f} |

**Ratio harness / bare: {numbers["ratio"]:.2f}** (median of {rounds} rounds; they ranged from
{numbers["ratio_min"]:.2f} to {numbers["ratio_max"]:.2f}).

Where the harness's time goes, each part run alone for as many steps (medians, CPU time):

| part | CPU time [s] | per step [µs] | share of the harness |
|---|---|---|---|
| plant integration (`PlantGroups.step`, all followers) | {numbers["plant_s"]:.3f} | {per_step["plant"]:.1f} | \
{numbers["plant_s"] / numbers["harness_s"]:.0%} |
| control laws ({N_VEHICLES - 1} controllers' `step`) | {numbers["laws_s"]:.3f} | {per_step["laws"]:.1f} | \
{numbers["laws_s"] / numbers["harness_s"]:.0%} |
| the rest: the loop (sensing, V2V channel, observations, contract checks, recording), setup and result | {rest:.3f} | \
{1e6 * rest / steps:.1f} | {rest / numbers["harness_s"]:.0%} |
"""
    if scaling:
        largest = scaling[-1]
        bare_ok = largest["over_bare"] <= TARGET_OVER_BARE_64
        text += f"""
## Against the number of cars

The same oscillation with {", ".join(str(int(r["n_vehicles"])) for r in scaling)} cars (leader
included), {scaling[0]["n_steps"] - 1:g} steps each, {min(rounds, SCALING_ROUNDS)} rounds, the
three loops taking turns (medians of CPU time per step and of the per-round ratios). The plain
Python loop (`plain_ctg_loop`, `benchmarks/numpy_floor.py`) is the same law and plant as a
`for` loop over the cars in Python floats, keeping each car's position, speed, acceleration
and command at every step; the vectorised loop is `bare_ctg_loop`. From
`BATCH_MIN_FOLLOWERS` consecutive followers of one law (`cacc_mpc.simulation`) the harness
steps a law that offers it (`BatchLaw`: CTG) for all of them in array operations, with the
same commands to the last bit; below that it calls each follower's `step`.

{_scaling_table(scaling)}

At {int(largest["n_vehicles"])} cars the harness takes {largest["over_bare"]:.2f} times the
vectorised loop (budget ≤ {TARGET_OVER_BARE_64:g}: {_verdict(bare_ok)}).
"""
    if memory:
        text += f"""
## Memory

A result holds {memory["recorded"]:.0f} bytes per car and step recorded (every vehicle × step
array of `Result`: the float64 signals, the int8 mode and status, the int32 iterations), so
{memory["recorded"] * 6000 / 2**20:.1f} MiB per car-minute at 100 Hz. The peak of a whole
run, traced with `tracemalloc` (NumPy's arrays included; the recorder's step-major buffers
and the result's vehicle-major arrays coexist at the end), for {memory["n_vehicles"]} cars:
{memory["peak_short"] / 2**20:.1f} MiB over {memory["durations_s"][0]:g} s and
{memory["peak_long"] / 2**20:.1f} MiB over {memory["durations_s"][1]:g} s, i.e.
{memory["per_car_step_long"]:.0f} bytes per car-step, and {memory["slope"]:.0f} bytes for
each further car-step (the slope between the two); {memory["n_vehicles"] // 2} cars over
{memory["durations_s"][1]:g} s peak at {memory["peak_half"] / 2**20:.1f} MiB
({memory["per_car_step_half"]:.0f} bytes per car-step): linear in cars × steps.
"""
    return text


def write(
    out_dir: Path, progress: Callable[[str], None] | None = None, duration_s: float = 300.0, rounds: int = 9
) -> Path:
    """Time the loops and write ``out_dir/loop_speed.md``: the 8-car pair ``rounds`` times
    over ``duration_s``, the scaling table over at most :data:`SCALING_DURATION_S` and
    :data:`SCALING_ROUNDS` rounds, and the memory of the largest size."""
    if progress is not None:
        progress(f"harness against the bare loop, {rounds} rounds of {duration_s:g} s")
    start_load = load()
    numbers = measure(duration_s, rounds)
    scaling_s = min(duration_s, SCALING_DURATION_S)
    if progress is not None:
        progress(f"harness, vectorised and plain loops at {FLEET_SIZES} cars, {scaling_s:g} s")
    scaling = measure_sizes(scaling_s, min(rounds, SCALING_ROUNDS))
    memory = measure_memory(FLEET_SIZES[-1], (scaling_s / 2, scaling_s))
    loads = (start_load, load())
    return write_text(Path(out_dir) / NAME, document(numbers, duration_s, rounds, scaling, memory, loads))
