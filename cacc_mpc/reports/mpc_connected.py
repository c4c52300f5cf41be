"""``docs/mpc_connected.md``: what the MPC's connected credit buys, measured.

The MPC credits what the predecessor's V2V message declares (its braking limit and its lag,
:mod:`cacc_mpc.controllers.mpc.connected`), so behind a predecessor that declares its lag it
plans on d_min + h·v instead of the gap a stop against a lag-free predecessor needs. This page
measures, on the lag plant with the default 5G channel and h = 0.6 s:

- the gap each follower keeps (:func:`cacc_mpc.metrics.effective_time_gaps_s`, gap/v in
  steady following) in the paper's oscillations, behind a leader that passes its profile
  through a 0.5 s lag and declares it (``LeaderSpec.lag_s``) and behind the paper's lag-free
  leader, which declares none (car 1 then gets no credit);
- the L2 and L∞ string gains of every follower over seeds, and over 20 seeds at four periods,
  for 20 cars, for a plant at the upper end of the lag interval and behind random speed steps;
- standstill stops the defaults were not tuned on (other speeds, μ and fractions of μ g),
  behind the declared-lag leader: collisions and the smallest gap of every follower;
- a 1-s braking pulse of the leader from 90 km/h: car 1's lowest speed against the leader's;
- stops with every follower's grip estimate 0.2 too low (the emergency authority whatever μ̂);
- a leader whose messages lie (hide or understate its braking, claim a lag or a braking limit
  it does not have), with an ideal and an ordinary radar;
- an outage of every link at phases around the leader's stop, the MPC beside the CACC.

Usage::

    cacc-mpc docs mpc_connected --out docs
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .. import metrics, paper, scenarios
from ..controllers.mpc.config import MPCConfig
from ..faults import LyingMessages, V2VOutage, WrongGripEstimate
from ..leader import ConstantSpeed, PiecewiseSpeed, SpeedChange
from ..plants import LagPlantConfig
from ..plotting import mean_interval
from ..result import Result
from ..scenario import Scenario
from ..sensors import RadarConfig
from ..studies.runner import simulate_all
from .markdown import markdown_rows, write_text

NAME = "mpc_connected.md"
TIME_GAP_S = 0.6
"""The MPC's default h [s], the paper's CACC gap."""
LEADER_LAG_S = 0.5
"""The lag the declaring leader passes its profile through and declares [s] (the followers' plant lag)."""
SEEDS = (0, 1, 2)
"""Seeds of the oscillation ensemble (the channel's and the sensors' draws)."""
PERIODS_S = (40.0, 20.0)
"""The paper's two oscillation periods [s]."""
STOP_SPEEDS_KMH = (70.0, 110.0, 150.0)
STOP_MUS = (0.4, 0.7, 1.0)
STOP_FRACTIONS = (0.7, 0.95)
"""The held-out standstill stops: initial speed [km/h] × μ × the leader's deceleration as a fraction of μ g."""
PULSES_MPS2 = (7.0, 5.0)
"""The leader's 1-s braking pulses from 90 km/h [m/s²]."""
PULSE_START_S = 60.0


def _declaring(sc: Scenario, lag_s: float | None = LEADER_LAG_S) -> Scenario:
    """``sc`` (built with a lag-free leader, ``leader_lag_s=None``) with its leader's lag set to
    ``lag_s``: the followers start where they settle behind a leader that declares nothing
    (car 1 without a credit) and close up to their credited gap before the leader's event."""
    return dataclasses.replace(sc, leader=dataclasses.replace(sc.leader, lag_s=lag_s))


def oscillation_runs() -> dict[tuple[float, str, int], Scenario]:
    """(period, leader, seed) → the paper's 8-car oscillation with the MPC at h = 0.6 s;
    leader ``"declared"`` (lag 0.5 s, declared) over :data:`SEEDS`, ``"lag-free"`` at seed 0."""
    out = {}
    for period in PERIODS_S:
        base = scenarios.paper_oscillation(period, "mpc", TIME_GAP_S)
        for seed in SEEDS:
            out[(period, "declared", seed)] = dataclasses.replace(_declaring(base), seed=seed)
        out[(period, "lag-free", 0)] = _declaring(base, None)
    return out


def stop_runs() -> dict[tuple[float, float, float], Scenario]:
    """(speed [km/h], μ, fraction) → a 4-car standstill stop behind the declared-lag leader."""
    return {
        (v, mu, f): _declaring(
            scenarios.braking_to_standstill(
                "mpc", TIME_GAP_S, n_vehicles=4, mu=mu, decel_fraction=f, initial_speed_kmh=v, leader_lag_s=None
            )
        )
        for v, mu, f in itertools.product(STOP_SPEEDS_KMH, STOP_MUS, STOP_FRACTIONS)
    }


def pulse_runs() -> dict[float, Scenario]:
    """Deceleration → the leader (declaring its lag) brakes for 1 s from 90 km/h and drives on."""
    out = {}
    for decel in PULSES_MPS2:
        sc = scenarios.braking_to_standstill("mpc", TIME_GAP_S, n_vehicles=2, initial_speed_kmh=90.0, leader_lag_s=None)
        v0 = 90.0 / 3.6
        profile = PiecewiseSpeed(v0, (SpeedChange(PULSE_START_S, v0 - decel, decel),))
        leader = dataclasses.replace(sc.leader, profile=profile, lag_s=LEADER_LAG_S)
        out[decel] = dataclasses.replace(sc, leader=leader, duration_s=PULSE_START_S + 15.0)
    return out


def steady_run(speed_kmh: float) -> Scenario:
    """4 cars behind the declared-lag leader at a constant ``speed_kmh`` for 60 s."""
    sc = scenarios.braking_to_standstill(
        "mpc", TIME_GAP_S, n_vehicles=4, initial_speed_kmh=speed_kmh, leader_lag_s=None
    )
    leader = dataclasses.replace(sc.leader, profile=ConstantSpeed(speed_kmh / 3.6), lag_s=LEADER_LAG_S)
    return dataclasses.replace(sc, leader=leader, duration_s=60.0)


GRIP_SPEEDS_KMH = (90.0, 130.0)
GRIP_MUS = (0.6, 0.8, 1.0)
GRIP_ERROR = 0.2
"""The grip runs: μ̂ = μ − this for every follower, the leader stopping at 0.95 μ g."""


def grip_runs() -> dict[tuple[float, float, str], Scenario]:
    """(speed [km/h], μ, leader) → 4 cars whose μ̂ reads μ − :data:`GRIP_ERROR` (a
    :class:`~cacc_mpc.faults.WrongGripEstimate` of every follower), the leader (``"lag-free"``,
    the paper's, or ``"declared"``) stopping at 0.95 μ g."""
    out = {}
    for v, mu, leader in itertools.product(GRIP_SPEEDS_KMH, GRIP_MUS, ("lag-free", "declared")):
        sc = scenarios.braking_to_standstill(
            "mpc", TIME_GAP_S, n_vehicles=4, mu=mu, decel_fraction=0.95, initial_speed_kmh=v,
            faults=(WrongGripEstimate(mu - GRIP_ERROR),), leader_lag_s=None,
        )  # fmt: skip
        out[(v, mu, leader)] = _declaring(sc, LEADER_LAG_S if leader == "declared" else None)
    return out


LIES: dict[str, tuple[float | None, dict[str, float]]] = {
    "hides its braking": (LEADER_LAG_S, {"braking_shown": 0.0}),
    "shows half its braking": (LEADER_LAG_S, {"braking_shown": 0.5}),
    "claims a 1.0 s lag": (LEADER_LAG_S, {"declared_lag_s": 1.0}),
    "declares −3 m/s², brakes harder": (LEADER_LAG_S, {"declared_brake_limit_mps2": -3.0}),
    "lag-free, claims 0.5 s, hides its braking": (None, {"declared_lag_s": 0.5, "braking_shown": 0.0}),
}
"""Each lie of the leader's messages (:class:`~cacc_mpc.faults.LyingMessages`): (the lag the
leader really has, None: none; the fault's fields)."""
LIE_SPEEDS_KMH = (90.0, 130.0)
LIE_MUS = (0.4, 0.8)
ORDINARY_RADAR = RadarConfig(range_rate_noise_std_mps=0.2, range_noise_std_m=0.1)
"""An ordinary automotive radar's noise (σ_Ṙ = 0.2 m/s, σ_R = 0.1 m)."""


def lie_runs() -> dict[tuple[str, float, float, str], Scenario]:
    """(lie, speed [km/h], μ, radar) → 3 cars behind a leader whose messages lie from the start
    and which stops at 0.95 μ g; radar ``"ideal"`` or ``"ordinary"`` (:data:`ORDINARY_RADAR`)."""
    out = {}
    for (lie, (lag, fields)), v, mu, radar in itertools.product(
        LIES.items(), LIE_SPEEDS_KMH, LIE_MUS, ("ideal", "ordinary")
    ):
        sc = scenarios.braking_to_standstill(
            "mpc", TIME_GAP_S, n_vehicles=3, mu=mu, decel_fraction=0.95, initial_speed_kmh=v,
            faults=(LyingMessages(0, 0.0, **fields),), seed=1,
            radar=ORDINARY_RADAR if radar == "ordinary" else RadarConfig(), leader_lag_s=None,
        )  # fmt: skip
        out[(lie, v, mu, radar)] = _declaring(sc, lag)
    return out


OUTAGE_PHASES_S = tuple(round(-1.0 + 0.1 * k, 1) for k in range(15))
"""When every V2V link goes down, relative to the start of the leader's stop [s] (−1.0 … +0.4)."""
OUTAGE_MU = 0.5
"""The outage runs' road: the leader's 0.95 μ g = 4.66 m/s² lies within every law's authority
(the reference laws' −5 m/s²), so the comparison is of the gap, not of the brakes."""


def outage_runs() -> dict[tuple[str, float | None], Scenario]:
    """(law, phase [s] or None for no outage) → 4 cars of ``"mpc"`` or ``"cacc"`` at h = 0.6 s
    behind the declaring leader, which stops at 0.95 μ g from 90 km/h on μ = :data:`OUTAGE_MU`;
    every link lost from :data:`scenarios.STANDSTILL_BRAKING_START_S` + phase to the end."""
    start = scenarios.STANDSTILL_BRAKING_START_S
    out = {}
    for law, phase in itertools.product(("mpc", "cacc"), (None, *OUTAGE_PHASES_S)):
        faults = () if phase is None else tuple(V2VOutage(s, start + phase, math.inf) for s in range(3))
        sc = scenarios.braking_to_standstill(
            law,
            TIME_GAP_S,
            n_vehicles=4,
            mu=OUTAGE_MU,
            decel_fraction=0.95,
            initial_speed_kmh=90.0,
            faults=faults,
            leader_lag_s=None,
        )
        out[(law, phase)] = _declaring(sc)
    return out


POOR_RADARS = {
    "ideal": RadarConfig(),
    "30 % dropouts": RadarConfig(dropout_probability=0.3),
    "σ_Ṙ 0.3 m/s": RadarConfig(range_rate_noise_std_mps=0.3, range_noise_std_m=0.1),
}
"""The radars of the slippery-road outage runs: ideal, one sample in three missing, a poor radar."""
SLIPPERY_MU = 0.3
SLIPPERY_SPEED_KMH = 130.0
SLIPPERY_PHASES_S = (None, -0.5, 0.0, 0.2)
SLIPPERY_SEEDS = (1, 2, 3)


def slippery_outage_runs() -> dict[tuple[str, str, float | None, int], Scenario]:
    """(law, radar, phase [s] or None, seed) → 4 cars at h = 0.6 s behind the factory's
    default leader (a car declaring its lag, the MPC placed at its credited gap), which stops
    at μ g from :data:`SLIPPERY_SPEED_KMH` on μ = :data:`SLIPPERY_MU`: the grip limit, where
    no follower can brake harder than the leader and a late reaction is never made up; every
    link lost from the stop's start + phase on."""
    start = scenarios.STANDSTILL_BRAKING_START_S
    out = {}
    for law, radar, phase, seed in itertools.product(("mpc", "cacc"), POOR_RADARS, SLIPPERY_PHASES_S, SLIPPERY_SEEDS):
        faults = () if phase is None else tuple(V2VOutage(s, start + phase, math.inf) for s in range(3))
        out[(law, radar, phase, seed)] = scenarios.braking_to_standstill(
            law, TIME_GAP_S, n_vehicles=4, mu=SLIPPERY_MU, decel_fraction=1.0,
            initial_speed_kmh=SLIPPERY_SPEED_KMH, faults=faults, radar=POOR_RADARS[radar], seed=seed,
        )  # fmt: skip
    return out


STABILITY_SEEDS = tuple(range(20))
"""Seeds of the string-stability ensemble (the channel's latency and loss draws; the random
leader's steps)."""
STABILITY_PERIODS_S = (10.0, 20.0, 40.0, 60.0)
"""Oscillation periods of the ensemble [s]: the paper's 20 and 40 s and two it does not run."""
SLOW_PLANT_LAG_S = 0.6
"""The plant lag at the upper end of the MPC's lag interval (``model_lag_max_s`` = 1.2 τ̂ with
the model's τ̂ = 0.5 s) [s]."""
STEP_PERIOD_S = 15.0
STEP_SPREAD_KMH = 10.0
STEP_ACCEL_MPS2 = 1.0


def random_speed_steps(seed: int, duration_s: float = 300.0) -> PiecewiseSpeed:
    """A leader profile of random speed steps: from 80 km/h, every :data:`STEP_PERIOD_S` from
    20 s on a new speed drawn uniformly in 80 ± :data:`STEP_SPREAD_KMH` km/h, reached at
    :data:`STEP_ACCEL_MPS2` (a driver's ordinary speed changes, not a sine's single frequency)."""
    rng = np.random.default_rng(seed)
    v0 = 80.0 / 3.6
    starts = np.arange(20.0, duration_s - STEP_PERIOD_S, STEP_PERIOD_S)
    speeds = v0 + rng.uniform(-STEP_SPREAD_KMH, STEP_SPREAD_KMH, starts.size) / 3.6
    return PiecewiseSpeed(
        v0, tuple(SpeedChange(float(t), float(v), STEP_ACCEL_MPS2) for t, v in zip(starts, speeds, strict=True))
    )


def stability_runs() -> dict[tuple[str, int], Scenario]:
    """(case, seed) → the MPC at h = 0.6 s behind the declaring leader over
    :data:`STABILITY_SEEDS`: the 8-car oscillation at each of :data:`STABILITY_PERIODS_S`, 20
    cars and a plant at :data:`SLOW_PLANT_LAG_S` (model τ̂ 0.5 s) at the paper's periods, and
    8 cars behind :func:`random_speed_steps`."""
    cases: dict[str, Callable[[int], Scenario]] = {}
    for period in STABILITY_PERIODS_S:
        cases[f"T = {period:g} s, 8 cars"] = functools.partial(_oscillation, period)
    for period in PERIODS_S:
        cases[f"T = {period:g} s, 20 cars"] = functools.partial(_oscillation, period, n_vehicles=20)
        cases[f"T = {period:g} s, plant lag {SLOW_PLANT_LAG_S:g} s"] = functools.partial(
            _oscillation, period, controller=MPCConfig(time_gap_s=TIME_GAP_S, model_lag_s=LEADER_LAG_S),
            plant=LagPlantConfig(lag_s=SLOW_PLANT_LAG_S),
        )  # fmt: skip
    cases["random speed steps, 8 cars"] = _random_steps
    return {(case, seed): make(seed) for case, make in cases.items() for seed in STABILITY_SEEDS}


def _oscillation(
    period_s: float,
    seed: int,
    *,
    n_vehicles: int = 8,
    controller: str | MPCConfig = "mpc",
    plant: str | LagPlantConfig = "lag",
) -> Scenario:
    sc = scenarios.paper_oscillation(period_s, controller, TIME_GAP_S, n_vehicles, plant=plant)
    return dataclasses.replace(_declaring(sc), seed=seed)


def _random_steps(seed: int) -> Scenario:
    sc = _oscillation(40.0, seed)
    return dataclasses.replace(sc, leader=dataclasses.replace(sc.leader, profile=random_speed_steps(seed)))


def stability_window_s(case: str) -> tuple[float, float]:
    """The gains' window of a case [s]: the paper's for the oscillations, from the first step on
    for the random leader."""
    return (20.0, 300.0) if case.startswith("random") else paper.GAIN_WINDOW_S


def pulse_response(result: Result) -> tuple[float, float]:
    """(how far car 1's lowest speed falls below the leader's [m/s], the time after the pulse's
    end until car 1 stays within 0.5 m/s of the leader [s])."""
    lead, car = result.speed_mps[0], result.speed_mps[1]
    during = result.time_s >= PULSE_START_S
    end = PULSE_START_S + 1.0
    off = np.flatnonzero((result.time_s >= end) & (np.abs(car - lead) > 0.5))
    return float(lead[during].min() - car[during].min()), float(result.time_s[off[-1]] - end) if off.size else 0.0


def _fmt(value: float, digits: int = 3) -> str:
    return "–" if not np.isfinite(value) else f"{value:.{digits}f}"


def write(out_dir: Path, progress: Callable[[str], None] | None = None, workers: int = 2) -> Path:
    """Run every scenario of this page and write ``out_dir/mpc_connected.md``."""
    say = progress or (lambda _line: None)
    osc, stops, pulses = oscillation_runs(), stop_runs(), pulse_runs()
    steady = {v: steady_run(v) for v in (50.0, 90.0, 130.0)}
    grips, lies, outages, stability = grip_runs(), lie_runs(), outage_runs(), stability_runs()
    slippery = slippery_outage_runs()
    groups: list[dict[Any, Scenario]] = [osc, stops, pulses, steady, grips, lies, outages, stability, slippery]
    named = [sc for group in groups for sc in group.values()]
    say(f"{len(named)} runs")
    results = simulate_all(named, executor="processes" if workers > 1 else "serial", workers=workers)
    it = iter(results)
    osc_r, stop_r, pulse_r, steady_r, grip_r, lie_r, outage_r, stability_r, slippery_r = (
        {k: next(it) for k in group} for group in groups
    )

    gap_rows, gain_rows = [], []
    for (period, leader, seed), res in osc_r.items():
        window = paper.GAIN_WINDOW_S
        gaps = metrics.effective_time_gaps_s(res)[1:]
        l2 = metrics.string_gain(res, norm="l2", window_s=window)
        linf = metrics.string_gain(res, norm="linf", window_s=window)
        gap_rows.append([
            f"T = {period:g} s", leader, str(seed), _fmt(gaps[0]), _fmt(float(np.nanmax(gaps[1:]))),
            _fmt(float(np.nanmin(gaps[1:]))), "yes" if res.collided else "no",
        ])  # fmt: skip
        if leader == "declared":
            gain_rows.append([
                f"T = {period:g} s", str(seed), _fmt(float(np.nanmax(l2))), str(int(np.nanargmax(l2)) + 1),
                _fmt(float(np.nanmax(linf))), str(int(np.nanargmax(linf)) + 1),
            ])  # fmt: skip
    steady_rows = [
        [f"{v:g}", _fmt(float(np.nanmin(g))), _fmt(float(np.nanmax(g)))]
        for v, g in ((v, metrics.effective_time_gaps_s(r)[1:]) for v, r in steady_r.items())
    ]
    stop_rows, hits = [], 0
    worst_gap, worst_at = np.inf, ""
    for (v, mu, f), res in stop_r.items():
        per_car = np.nanmin(res.gap_m[1:], axis=1)
        car = int(np.argmin(per_car)) + 1
        hits += bool(res.collided)
        if per_car.min() < worst_gap:
            worst_gap, worst_at = float(per_car.min()), f"{v:g} km/h, μ {mu:g}, {f:g} μg, car {car}"
        stop_rows.append(
            [f"{v:g}", f"{mu:g}", f"{f:g}", "yes" if res.collided else "no", _fmt(per_car.min()), str(car)]
        )
    pulse_rows = []
    for decel, res in pulse_r.items():
        shortfall, recovery = pulse_response(res)
        lowest = (_fmt(float(res.speed_mps[0].min()), 2), _fmt(float(res.speed_mps[1].min()), 2))
        pulse_rows.append([f"−{decel:g}", *lowest, _fmt(shortfall, 2), _fmt(recovery, 1)])
    grip_rows, grip_hits = [], 0
    for (v, mu, leader), res in grip_r.items():
        per_car = np.nanmin(res.gap_m[1:], axis=1)
        grip_hits += bool(res.collided)
        grip_rows.append([
            f"{v:g}", f"{mu:g}", f"{mu - GRIP_ERROR:.1f}", leader, "yes" if res.collided else "no",
            _fmt(float(per_car.min()), 2), str(int(np.argmin(per_car)) + 1),
            _fmt(float(np.nanmin(res.accel_cmd_mps2[1:])), 2), _fmt(float(np.nanmin(res.accel_mps2[1:])), 2),
        ])  # fmt: skip
    lie_rows, lie_hits, lie_short = [], 0, []
    for (lie, v, mu, radar), res in lie_r.items():
        per_car = np.nanmin(res.gap_m[1:], axis=1)
        lie_hits += bool(res.collided)
        start = round(scenarios.STANDSTILL_BRAKING_START_S / res.step_s)
        withdrawn = np.flatnonzero(res.diagnostics["credit_withdrawn"][1, start:] == 1.0)
        caught = _fmt(float(withdrawn[0] * res.step_s), 2) if withdrawn.size else "never"
        if per_car.min() < 2.0:
            lie_short.append(f"{lie} ({v:g} km/h, μ {mu:g}, {radar} radar: {per_car.min():.2f} m)")
        lie_rows.append([
            lie, f"{v:g}", f"{mu:g}", radar, "yes" if res.collided else "no", _fmt(float(per_car.min()), 2), caught,
        ])  # fmt: skip
    outage_rows = []
    outage_gaps: dict[str, list[float]] = {"mpc": [], "cacc": []}
    outage_none = {law: float(np.nanmin(outage_r[(law, None)].gap_m[1:])) for law in outage_gaps}
    for law, at in itertools.product(outage_gaps, OUTAGE_PHASES_S):
        outage_gaps[law].append(float(np.nanmin(outage_r[(law, at)].gap_m[1:])))
    phases: tuple[float | None, ...] = (None, *OUTAGE_PHASES_S)
    for phase in phases:
        mpc_r, cacc_r = outage_r[("mpc", phase)], outage_r[("cacc", phase)]
        since = mpc_r.time_s >= scenarios.STANDSTILL_BRAKING_START_S + OUTAGE_PHASES_S[0]  # not the start's
        exposure = float(np.nanmax(mpc_r.diagnostics["exposure_m"][1:, since]))
        outage_rows.append([
            "none" if phase is None else f"{phase:+.1f}",
            _fmt(float(np.nanmin(mpc_r.gap_m[1:])), 2), "yes" if mpc_r.collided else "no", _fmt(exposure, 2),
            _fmt(float(np.nanmin(cacc_r.gap_m[1:])), 2), "yes" if cacc_r.collided else "no",
        ])  # fmt: skip
    slippery_rows, slippery_collisions, slippery_clean = [], {"mpc": 0, "cacc": 0}, {"mpc": 0, "cacc": 0}
    for radar, phase in itertools.product(POOR_RADARS, SLIPPERY_PHASES_S):
        row = [radar, "none" if phase is None else f"{phase:+.1f}"]
        for law in ("mpc", "cacc"):
            runs = [slippery_r[(law, radar, phase, seed)] for seed in SLIPPERY_SEEDS]
            slippery_hits = sum(bool(r.collided) for r in runs)
            (slippery_collisions if phase is not None else slippery_clean)[law] += slippery_hits
            row += [f"{slippery_hits} of {len(runs)}", _fmt(min(float(np.nanmin(r.gap_m[1:])) for r in runs), 2)]
        slippery_rows.append(row)
    slippery_total = (len(SLIPPERY_PHASES_S) - 1) * len(POOR_RADARS) * len(SLIPPERY_SEEDS)
    stability_rows, stability_all_below = [], True
    for case in dict.fromkeys(case for case, _ in stability_r):
        worst: dict[str, list[tuple[float, int, int]]] = {"l2": [], "linf": []}
        collided = alarmed = 0
        for seed in STABILITY_SEEDS:
            res = stability_r[(case, seed)]
            collided += bool(res.collided)
            alarmed += bool(np.nansum(res.diagnostics["emergency"][1:]) > 0)
            for norm in worst:
                gains = metrics.string_gain(res, norm=norm, window_s=stability_window_s(case))
                worst[norm].append((float(np.nanmax(gains)), int(np.nanargmax(gains)) + 1, seed))
        cells = [case, str(len(STABILITY_SEEDS)), str(collided), str(alarmed)]
        for norm in worst:
            value, car, seed = max(worst[norm])
            mean, half = mean_interval(np.array([w for w, _, _ in worst[norm]]))
            stability_all_below &= value <= 1.0
            cells += [f"{value:.3f} (car {car}, seed {seed})", f"{mean:.3f} ± {half:.3f}"]
        stability_rows.append(cells)
    worst_l2 = max(float(r[2]) for r in gain_rows)
    worst_linf = max(float(r[4]) for r in gain_rows)
    declared_gaps = [float(r[4]) for r in gap_rows if r[1] == "declared"]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")

    text = f"""# The MPC's connected credit, measured

*Written by `cacc-mpc docs mpc_connected --out docs` (`cacc_mpc.reports.mpc_connected`); every
number is computed by that module: lag plant τ = 0.5 s, default 5G channel, h = {TIME_GAP_S:g} s,
{len(named)} runs (load average {load:.1f} when written). `docs/mpc.md` holds the MPC's full
report, which takes hours to recompute; where it was computed before the connected credit,
this page's numbers are the current ones.*

The MPC credits what the predecessor's message declares, its braking limit and its lag
(`V2VMessage.brake_limit_mps2`, `decel_lag_s`), as a lower bound of the extra distance the
predecessor needs to stop, shrinking with the message's age (`controllers.mpc.connected`).
The paper's leader is an imposed profile without a lag and declares none, so car 1 gets no
credit behind it; a leader that passes its profile through a {LEADER_LAG_S:g} s lag and declares
it (`LeaderSpec.lag_s`) is what a connected car ahead would send.

## The gap each follower keeps

Effective time gap gap/v in steady following (`metrics.effective_time_gaps_s`): car 1, and the
largest and smallest of cars 2 … 7, in the paper's 8-car oscillations. Behind the declaring
leader the largest over every follower and seed is {max(declared_gaps):.3f} s (nominal
{TIME_GAP_S:g} s + d₀/v = {TIME_GAP_S + 2.0 / (80 / 3.6):.3f} s at 80 km/h).

{markdown_rows(["run", "leader", "seed", "car 1 [s]", "cars 2–7 max [s]", "cars 2–7 min [s]", "collision"], gap_rows)}

Behind the declaring leader at a constant speed (4 cars, 60 s), every follower:

{markdown_rows(["speed [km/h]", "smallest gap/v [s]", "largest gap/v [s]"], steady_rows)}

## String stability

Largest L2 and L∞ gain of the acceleration over every follower in {paper.GAIN_WINDOW_S[0]:g}–{paper.GAIN_WINDOW_S[1]:g} s,
behind the declaring leader: worst L2 {worst_l2:.3f}, worst L∞ {worst_linf:.3f} over {len(SEEDS)} seeds.

{markdown_rows(["run", "seed", "max L2", "car", "max L∞", "car"], gain_rows)}

### Over {len(STABILITY_SEEDS)} seeds, other periods, 20 cars, a slower plant, a random leader

The same MPC (h = {TIME_GAP_S:g} s, behind the declaring leader) over seeds
{STABILITY_SEEDS[0]}–{STABILITY_SEEDS[-1]} (the channel's latency and loss draws; the random leader's
steps): every follower's gain, the worst over followers and seeds (its car and seed), and the
mean ± 95 % interval (Student t) of each seed's worst follower. The paper's periods are 20 and
40 s; the defaults were chosen on the paper's runs, so the other periods, the 20-car platoon,
the plant at the lag interval's upper end ({SLOW_PLANT_LAG_S:g} s against the model's
{LEADER_LAG_S:g} s) and the random speed steps (every {STEP_PERIOD_S:g} s a speed in 80 ± {STEP_SPREAD_KMH:g} km/h at
{STEP_ACCEL_MPS2:g} m/s², gains over 20–300 s) are held out. Every worst gain ≤ 1:
{"yes" if stability_all_below else "**no**"}.

{markdown_rows(["case", "seeds", "collisions", "seeds with an emergency", "worst L2", "L2 per seed", "worst L∞", "L∞ per seed"], stability_rows)}

None of these runs brakes harder than the leader's {STEP_ACCEL_MPS2:g} m/s², so an emergency in them is a
false one. Where one shows, it comes from the credited gap's thin margin: in steady following
the rows hold the car where the stopping margin is close to zero, the credit shrinks with the
message's age, and a message older than the connected gap allows for
({MPCConfig().connected_age_allowance_s:g} s, while the channel's latency spreads the newest
message's age beyond it) makes the margin now slightly negative; the step raises an emergency
and cuts its command at the emergency jerk, the car ahead's acceleration is followed in jolts,
and the L∞ gain rises above 1 behind the random leader. Not fixed here: a tolerance on that
margin, or an allowance that covers the channel's spread of ages, changes the paper's brakings
too and needs the full validation sweep.

## Standstill stops it was not tuned on

4 cars behind the declaring leader, which brakes to a stop at a fraction of μ g:
{hits} of {len(stop_rows)} collide; the smallest gap of every follower over them is
{worst_gap:.2f} m ({worst_at}; d_min = 2 m).

{markdown_rows(["speed [km/h]", "μ", "fraction of μg", "collision", "smallest gap [m]", "car"], stop_rows)}

## A brief braking ahead

The declaring leader brakes for 1 s from 90 km/h and drives on: car 1's lowest speed against the
leader's, and the time after the pulse until it stays within 0.5 m/s of the leader.

{markdown_rows(["pulse [m/s²]", "leader lowest [m/s]", "car 1 lowest [m/s]", "below the leader [m/s]", "back within 0.5 m/s after [s]"], pulse_rows)}

## A grip estimate that is too low

Every follower's μ̂ reads μ − {GRIP_ERROR:g} (`faults.WrongGripEstimate`), 4 cars, the leader
stops at 0.95 μ g. Full braking commands the MPC's authority `emergency_accel_min_mps2` whatever
μ̂ and the tyres limit it (the lag plant clips the command at −μ g); the predecessor is assumed
to brake at least as hard as it is broadcast or measured doing. {grip_hits} of {len(grip_rows)}
collide. The lowest command and the lowest acceleration of any follower show the authority
commanded and what the tyres gave.

{markdown_rows(["speed [km/h]", "μ", "μ̂", "leader", "collision", "smallest gap [m]", "car", "lowest command [m/s²]", "lowest acceleration [m/s²]"], grip_rows)}

## A message that lies

The leader's messages lie from the start (`faults.LyingMessages`; position and speed stay
true), 3 cars, the leader stops at 0.95 μ g; an ideal radar and an ordinary one (σ_Ṙ =
{ORDINARY_RADAR.range_rate_noise_std_mps:g} m/s, σ_R = {ORDINARY_RADAR.range_noise_std_m:g} m).
The radar checks every message: its filter's bound â + kσ below what the message allows
withdraws the credit ("caught after": from the start of the stop), and its confident braking
spends the credit even before. {lie_hits} of {len(lie_rows)} collide. Below d_min = 2 m: {"; ".join(lie_short) or "none"}
— a lie the radar cannot tell from the truth in time (half the braking shown reads as a
plausible, milder braking), on a road where the follower's tyres give little more than the
leader's braking: that is the exposure a lying message leaves.

{markdown_rows(["lie", "speed [km/h]", "μ", "radar", "collision", "smallest gap [m]", "caught after [s]"], lie_rows)}

## An outage just before the stop

Every V2V link goes down at a phase relative to the start of the leader's stop (0.95 μ g from
90 km/h on μ = {OUTAGE_MU:g}, within both laws' braking authority), 4 cars at h = {TIME_GAP_S:g} s, the
MPC beside the CACC with Add-Ons. The MPC's credit then falls at `credit_release_rate_mps`
and its recorded `exposure_m` is how far its margin fell short of the honest one while it
opened its gap (its largest value from {-OUTAGE_PHASES_S[0]:g} s before the stop on: the first
step of a run also records the credit it assumes before the first message arrives); the
smallest gap is over every follower. Over the phases the MPC's smallest gap is
{min(outage_gaps["mpc"]):.2f}–{max(outage_gaps["mpc"]):.2f} m and the CACC's
{min(outage_gaps["cacc"]):.2f}–{max(outage_gaps["cacc"]):.2f} m (without an outage
{outage_none["mpc"]:.2f} and {outage_none["cacc"]:.2f} m).

{markdown_rows(["outage from [s]", "MPC smallest gap [m]", "MPC collision", "MPC largest exposure [m]", "CACC smallest gap [m]", "CACC collision"], outage_rows)}

## An outage at the grip limit with a poorer radar

The same outage of every link, now where the credit is most exposed: the leader (the
factories' default, a car declaring its lag; the MPC starts at its credited gap) stops at
μ g from {SLIPPERY_SPEED_KMH:g} km/h on μ = {SLIPPERY_MU:g}, where no follower can brake harder than
the leader and a late reaction is never made up, with the radars an outage leaves the cars
with, seeds {", ".join(str(s) for s in SLIPPERY_SEEDS)} (the channel's and the radar's draws). The MPC's credit stands
for the leader's lag only while messages come; after an outage it is exposed until it has
opened its radar-only gap at the comfort rate, and in that time only the radar can reveal the
stop. Collisions over the outage phases: MPC {slippery_collisions["mpc"]} of {slippery_total},
CACC {slippery_collisions["cacc"]} of {slippery_total}; smallest gap over every follower and the seeds.
This is exposure the credit cannot remove: a follower that keeps the credit's gap relies
on hearing of a braking, and on this road a radar that needs a few tenths of a second more
to be sure of it is too late. Without an outage: MPC {slippery_clean["mpc"]} and CACC
{slippery_clean["cacc"]} collisions in {len(POOR_RADARS) * len(SLIPPERY_SEEDS)} runs each.

{markdown_rows(["radar", "outage from [s]", "MPC collisions", "MPC smallest gap [m]", "CACC collisions", "CACC smallest gap [m]"], slippery_rows)}
"""  # noqa: E501
    return write_text(Path(out_dir) / NAME, text)
