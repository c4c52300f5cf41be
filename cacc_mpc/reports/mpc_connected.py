"""``docs/mpc_connected.md``: what the MPC's connected credit buys, measured.

The MPC credits what the predecessor's V2V message declares (its braking limit and its lag,
:mod:`cacc_mpc.controllers.mpc.connected`), so behind a predecessor that declares its lag it
plans on d_min + h·v instead of the gap a stop against a lag-free predecessor needs. This page
measures, on the lag plant with the default 5G channel and h = 0.6 s:

- the gap each follower keeps (:func:`cacc_mpc.metrics.effective_time_gaps_s`, gap/v in
  steady following) in the paper's oscillations, behind a leader that passes its profile
  through a 0.5 s lag and declares it (``LeaderSpec.lag_s``) and behind the paper's lag-free
  leader, which declares none (car 1 then gets no credit);
- the L2 and L∞ string gains of every follower over seeds;
- standstill stops the defaults were not tuned on (other speeds, μ and fractions of μ g),
  behind the declared-lag leader: collisions and the smallest gap of every follower;
- a 1-s braking pulse of the leader from 90 km/h: car 1's lowest speed against the leader's.

Usage::

    cacc-mpc docs mpc_connected --out docs
"""

from __future__ import annotations

import dataclasses
import itertools
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .. import metrics, paper, scenarios
from ..leader import ConstantSpeed, PiecewiseSpeed, SpeedChange
from ..result import Result
from ..scenario import Scenario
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
                "mpc", TIME_GAP_S, n_vehicles=4, mu=mu, decel_fraction=f, initial_speed_kmh=v
            )
        )
        for v, mu, f in itertools.product(STOP_SPEEDS_KMH, STOP_MUS, STOP_FRACTIONS)
    }


def pulse_runs() -> dict[float, Scenario]:
    """Deceleration → the leader (declaring its lag) brakes for 1 s from 90 km/h and drives on."""
    out = {}
    for decel in PULSES_MPS2:
        sc = scenarios.braking_to_standstill("mpc", TIME_GAP_S, n_vehicles=2, initial_speed_kmh=90.0)
        v0 = 90.0 / 3.6
        profile = PiecewiseSpeed(v0, (SpeedChange(PULSE_START_S, v0 - decel, decel),))
        leader = dataclasses.replace(sc.leader, profile=profile, lag_s=LEADER_LAG_S)
        out[decel] = dataclasses.replace(sc, leader=leader, duration_s=PULSE_START_S + 15.0)
    return out


def steady_run(speed_kmh: float) -> Scenario:
    """4 cars behind the declared-lag leader at a constant ``speed_kmh`` for 60 s."""
    sc = scenarios.braking_to_standstill("mpc", TIME_GAP_S, n_vehicles=4, initial_speed_kmh=speed_kmh)
    leader = dataclasses.replace(sc.leader, profile=ConstantSpeed(speed_kmh / 3.6), lag_s=LEADER_LAG_S)
    return dataclasses.replace(sc, leader=leader, duration_s=60.0)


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
    named = [*osc.values(), *stops.values(), *pulses.values(), *steady.values()]
    say(f"{len(named)} runs")
    results = simulate_all(named, executor="processes" if workers > 1 else "serial", workers=workers)
    it = iter(results)
    osc_r = {k: next(it) for k in osc}
    stop_r = {k: next(it) for k in stops}
    pulse_r = {k: next(it) for k in pulses}
    steady_r = {k: next(it) for k in steady}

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

## Standstill stops it was not tuned on

4 cars behind the declaring leader, which brakes to a stop at a fraction of μ g:
{hits} of {len(stop_rows)} collide; the smallest gap of every follower over them is
{worst_gap:.2f} m ({worst_at}; d_min = 2 m).

{markdown_rows(["speed [km/h]", "μ", "fraction of μg", "collision", "smallest gap [m]", "car"], stop_rows)}

## A brief braking ahead

The declaring leader brakes for 1 s from 90 km/h and drives on: car 1's lowest speed against the
leader's, and the time after the pulse until it stays within 0.5 m/s of the leader.

{markdown_rows(["pulse [m/s²]", "leader lowest [m/s]", "car 1 lowest [m/s]", "below the leader [m/s]", "back within 0.5 m/s after [s]"], pulse_rows)}
"""  # noqa: E501
    return write_text(Path(out_dir) / NAME, text)
