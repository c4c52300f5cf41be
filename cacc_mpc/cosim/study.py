"""The mixed-traffic study: our connected cars among SUMO's human drivers on a motorway with an
on-ramp, by penetration rate and law, over seeds.

**The road and the traffic.** A three-lane :class:`~cacc_mpc.cosim.network.OnRamp` (lane 0,
the rightmost, is the lane ramp traffic merges into), SUMO's human drivers entering the main
road at :data:`MAIN_FLOW_VEH_H` and the ramp at :data:`RAMP_FLOW_VEH_H` (Poisson flows,
SUMO's Krauss drivers and LC2013 lane changes: :mod:`cacc_mpc.cosim.traffic`). The lane
changes of those drivers — ramp cars merging, main-road cars keeping right — are the
cut-ins into the stream.

**The stream.** In lane 0: a lead car (row 0, its speed imposed: the braking wave's
origin), then :data:`STREAM_CARS` followers, of which exactly round(p · n / 100) are our
equipped cars running the law and the rest SUMO human drivers, spread evenly
(:func:`penetration_split`: follower i is equipped when ⌊i·k/n⌋ > ⌊(i − 1)·k/n⌋). An
equipped car behind a human gets radar only (no V2V from it: a human sends nothing,
:mod:`cacc_mpc.lane`); behind an equipped car or the lead car it gets V2V as in the harness.
p = 0 % is the all-human baseline: every follower is SUMO's. The stream's humans keep
their lane (lane-change mode 0, as ours), so the stream stays one stream; everyone else
changes lanes as SUMO's model says. Behind the stream, :data:`TRAILER_GAP_M` back, one more
car of ours (radar ACC, the trailer: the harness needs a follower of ours even at 0 %) that
no measure counts. Every car starts at :data:`STREAM_SPEED_MPS`, ours at their law's
equilibrium gap, the humans at Krauss's steady gap minGap + τ·v (2.5 m + 1 s · v; Krauß
1998, SUMO's defaults). In the :class:`~cacc_mpc.scenario.Scenario` the humans are
followers of the harness's human-driver stand-in (the IDM,
:data:`cacc_mpc.scenarios.HUMAN_DRIVER`) without V2V; :class:`MixedTrafficRun` hands them
to SUMO.

**The braking wave.** At :data:`BRAKE_AT_S` the lead car brakes at :data:`BRAKE_MPS2` to
:data:`BRAKE_TO_MPS`, holds it :data:`HOLD_S` and accelerates back at :data:`RECOVER_MPS2`.

**Seeds.** The sweep's seed is the scenario's; SUMO's ``--seed`` is drawn from it
(:func:`~cacc_mpc.cosim.loop.draw_sumo_seed`, stream ``SUMO_SEED``): the same seed gives the
same traffic, another seed other flows, speed factors and driver imperfection.

**Measures** of a run (:func:`mixed_traffic_metrics`, from what :class:`MixedTrafficRun`
records every SUMO step through ``cosimulate(step_hook=...)``):

- ``road_throughput_veh_h`` — vehicles (all lanes) crossing the detector line at the end of
  the acceleration lane (first seen on the edge after it) from :data:`THROUGHPUT_FROM_S`
  to the end, per hour: n / (T − t₀) · 3600;
- ``stream_flow_veh_h`` — the platoon lane's flow at that line while the stream passes:
  vehicles entering lane 0 after the lead car up to the last stream car, per hour of that
  interval (cut-in cars included);
- ``collisions_ours`` (1 if a car of ours hit the vehicle ahead: the run stops there) and
  ``collisions_sumo`` (pairs SUMO reported colliding, ``simulation.getCollisions``);
- ``min_ttc_s`` — the smallest time to collision of a stream follower (humans and ours)
  with whatever is ahead of it, :func:`cacc_mpc.safety.ttc_of_s`; ``min_ttc_equipped_s``
  of our cars alone;
- ``min_rss_margin_m`` — the smallest gap − RSS safe distance
  (:func:`cacc_mpc.safety.rss_min_distance_m`, its default parameters);
- ``cut_ins`` — vehicles not of the stream that were ever directly ahead of a stream car;
- the time gap our equipped stream cars kept before the braking (:func:`time_gap_measures`,
  over :data:`GAP_WINDOW_S`; the lead car and the trailer left out): ``effective_time_gap_s``,
  the median over them of each one's median gap/v over its steady-following samples
  (:func:`cacc_mpc.metrics.effective_time_gaps_s`), and ``kept_time_gap_s``, the same of
  (gap − d₀)/v (:func:`cacc_mpc.metrics.kept_time_gap_s`: the h the law kept, comparable with
  the h it was given); NaN at 0 % (no equipped car) or when none follows steadily. A car behind
  a SUMO driver is measured to that driver (the gap SUMO reports, the range rate of the
  steady-following test to that driver's speed, :func:`_with_sumo_range_rate`);
- the wave: ``speed_drop_<i>_mps`` = v₀(t_b) − min v_i over t ≥ t_b of stream car i (0 the
  lead car; v₀(t_b) its speed as it starts braking), and ``wave_amplification`` = drop of
  the last stream car / drop of the lead car (> 1: the wave grows along the stream).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import metrics
from ..constants import kmh_to_mps
from ..errors import ConfigError, check_int, check_nonnegative, check_positive, check_range
from ..leader import PiecewiseSpeed, SpeedChange
from ..plants import LagPlantConfig
from ..result import Result
from ..safety import rss_min_distance_m, ttc_of_s
from ..scenario import LeaderSpec, Scenario, initial_positions_m
from ..scenarios import HUMAN_DRIVER, TRAFFIC_SPEED_MPS, mixed_platoon
from .loop import cosimulate, placed_id, sumo_id
from .network import OnRamp
from .traffic import HumanTraffic

LAWS = ("mpc", "cacc", "ploeg", "acc")
"""The laws of the study: the MPC, the paper's CACC with Add-Ons, Ploeg's CACC, the
commercial ACC (:func:`cacc_mpc.controllers.controller_config` names)."""
RATES_PCT = (0.0, 25.0, 50.0, 75.0, 100.0)
"""Penetration rates [%] of the study."""
STREAM_CARS = 8
"""Followers of the stream (the lead car not counted)."""
STREAM_SPEED_MPS = TRAFFIC_SPEED_MPS
"""The stream's speed [m/s] (90 km/h, the paper's leader speed)."""
BRAKE_AT_S = 32.0
"""When the lead car brakes [s]: after the whole stream has passed the detector line."""
BRAKE_MPS2 = 3.0
"""Its deceleration [m/s²] (the traffic scenarios' braking, :func:`cacc_mpc.scenarios.mixed_platoon`)."""
BRAKE_TO_MPS = kmh_to_mps(36.0)
"""The speed it brakes to [m/s]."""
HOLD_S = 4.0
"""How long it holds that speed [s]."""
RECOVER_MPS2 = 1.0
"""Its acceleration back to :data:`STREAM_SPEED_MPS` [m/s²]."""
DURATION_S = 60.0
"""A run's length [s]: the wave has passed the stream's last car by then."""
TRAILER_GAP_M = 150.0
"""The trailer's gap behind the stream's last car at t = 0 [m]."""
TRAILER_LAW = "acc"
STUDY_LEADER_LAG_S = LagPlantConfig().lag_s
"""The lead car's lag [s]: the stream's lag plant's. A lag-free lead car declares none, so the
first MPC behind it gets no credit and needs its radar-only gap (27.5 m at 90 km/h, not the
17 m it starts at): it braked from 25 to 12 m/s within 4 s of the start and fell 90 m back
(measured), splitting the stream before the braking the study is about."""
GAP_WINDOW_S = (10.0, BRAKE_AT_S)
"""Where the kept time gap is measured [s] (:func:`time_gap_measures`): from 10 s, the stream
settled after its start, to the lead car's braking; cut at the run's end."""
MAIN_FLOW_VEH_H = 3600.0
"""Human drivers entering the main road [veh/h] (1200 a lane, about half of a motorway
lane's capacity of ~2200 pc/h, Highway Capacity Manual 2010, exh. 11-17)."""
RAMP_FLOW_VEH_H = 600.0
"""Human drivers entering from the ramp [veh/h]."""
THROUGHPUT_FROM_S = 30.0
"""Start of the road-throughput window [s]: the main road's flow (entering at x = 0 at up to
36 m/s) has reached the detector line by then."""
STUDY_ROAD = OnRamp(n_lanes=3, length_m=3000.0, merge_at_m=900.0, merge_length_m=250.0, ramp_length_m=300.0)
"""The study's road: three lanes, the ramp joining at 900 m, the acceleration lane to 1150 m."""
STUDY_TRAFFIC = HumanTraffic({"main": MAIN_FLOW_VEH_H, "ramp": RAMP_FLOW_VEH_H})
SPACE_TIME_PERIOD_S = 0.5
"""How often [s] a traced run samples every vehicle of the platoon's lane (the space–time figure)."""
STREAM_LANE_CHANGE_MODE = 0
"""SUMO lane-change mode of the stream's human drivers: no lane change of their own."""


def penetration_split(rate_pct: float, n_cars: int = STREAM_CARS) -> tuple[bool, ...]:
    """Which of ``n_cars`` followers are equipped at penetration ``rate_pct`` [%]: exactly
    k = round(p·n/100) of them (halves up), spread evenly (module docstring)."""
    p = check_range("rate_pct", rate_pct, 0.0, 100.0)
    n = check_int("n_cars", n_cars, 1)
    k = math.floor(p * n / 100.0 + 0.5)
    return tuple((i * k) // n > ((i - 1) * k) // n for i in range(1, n + 1))


def _law(law: str) -> str:
    if law not in LAWS:
        raise ConfigError(f"law must be one of {list(LAWS)}, got {law!r}")
    return law


def study_leader(speed_mps: float = STREAM_SPEED_MPS, lag_s: float | None = STUDY_LEADER_LAG_S) -> LeaderSpec:
    """The lead car: :data:`STREAM_SPEED_MPS`, the braking wave of the module docstring, a car
    whose profile passes through its lower level's lag ``lag_s`` and declares it over V2V (as
    every scenario factory's leader but the paper's two; None: the lag-free imposed motion,
    behind which the first follower gets no connected credit)."""
    back_at_s = BRAKE_AT_S + (speed_mps - BRAKE_TO_MPS) / BRAKE_MPS2 + HOLD_S
    return LeaderSpec(
        PiecewiseSpeed(
            speed_mps,
            (SpeedChange(BRAKE_AT_S, BRAKE_TO_MPS, BRAKE_MPS2), SpeedChange(back_at_s, speed_mps, RECOVER_MPS2)),
        ),
        lag_s=lag_s,
    )


def mixed_stream(
    rate_pct: float = 50.0, law: str = "cacc", n_cars: int = STREAM_CARS, duration_s: float = DURATION_S
) -> Scenario:
    """The stream at penetration ``rate_pct`` [%] with ``law`` (module docstring): the lead
    car, ``n_cars`` followers (humans as the IDM stand-in without V2V) and the trailer.
    At 0 % the scenario names no law (so a sweep runs it once for every law)."""
    split = penetration_split(rate_pct, n_cars)
    law = _law(law)
    check_positive("duration_s", duration_s)  # shorter than BRAKE_AT_S: no wave (its measures NaN)
    controllers = (*(law if on else HUMAN_DRIVER for on in split), TRAILER_LAW)
    label = f"{rate_pct:g} % {law}" if any(split) else "0 % (all human)"
    base = mixed_platoon(
        controllers=controllers,
        connected=(*split, False),
        speed_mps=STREAM_SPEED_MPS,
        duration_s=float(duration_s),
        name="mixed_traffic",
    )
    human_gap_m = STUDY_TRAFFIC.min_gap_m + STUDY_TRAFFIC.tau_s * STREAM_SPEED_MPS
    followers = [
        dataclasses.replace(f, initial_gap_m=human_gap_m, length_m=STUDY_TRAFFIC.length_m) if not on else f
        for f, on in zip(base.followers[:-1], split, strict=True)
    ]
    followers.append(dataclasses.replace(base.followers[-1], initial_gap_m=TRAILER_GAP_M))
    return dataclasses.replace(
        base,
        leader=study_leader(lag_s=base.leader.lag_s),  # the factory's car leader: the stream's plant lag
        followers=tuple(followers),
        description=f"mixed traffic {label}: {n_cars} followers behind a braking lead car, SUMO traffic around",
    )


def is_human(follower: Any) -> bool:
    """Whether a follower of :func:`mixed_stream` stands for a SUMO human driver."""
    return getattr(follower.controller, "name", None) == HUMAN_DRIVER and not follower.connected


@dataclass
class _Monitor:
    """Records the stream every SUMO step (a ``cosimulate`` step hook; module docstring)."""

    stream: list[str]
    humans: list[str]
    ours: set[str]
    """SUMO ids of every car of ours (the stream's equipped cars, the lead car, the trailer)."""
    detector_edge: str
    detector_lane: str
    platoon_lanes: set[str]
    step_s: float
    traces: bool
    lookahead_m: float = 250.0
    space_time_period_s: float = SPACE_TIME_PERIOD_S
    started: bool = False
    time_s: list[float] = field(default_factory=list)
    speed: list[list[float]] = field(default_factory=list)
    gap: list[list[float]] = field(default_factory=list)
    front_speed: list[list[float]] = field(default_factory=list)
    crossed: dict[str, tuple[float, str]] = field(default_factory=dict)
    collisions: set[tuple[str, str]] = field(default_factory=set)
    intruders: set[str] = field(default_factory=set)
    space_time: list[tuple[float, float, float]] = field(default_factory=list)
    _next_sample_s: float = 0.0

    def __call__(self, ls: Any) -> None:
        vehicle = ls.vehicle
        if not self.started:
            for sid in self.humans:
                vehicle.setLaneChangeMode(sid, STREAM_LANE_CHANGE_MODE)
            self.started = True
        t = float(ls.simulation.getTime()) - self.step_s  # SUMO's clock is one step ahead of ours
        members = set(self.stream)
        speeds, gaps, fronts = [], [], []
        for sid in self.stream:
            speeds.append(float(vehicle.getSpeed(sid)))
            found = vehicle.getLeader(sid, self.lookahead_m)
            if not found or not found[0]:
                gaps.append(math.inf)
                fronts.append(math.nan)
                continue
            who, gap = found
            gaps.append(float(gap) + float(vehicle.getMinGap(sid)))
            fronts.append(float(vehicle.getSpeed(who)))
            if who not in members and who not in self.ours:
                self.intruders.add(who)
        self.time_s.append(t)
        self.speed.append(speeds)
        self.gap.append(gaps)
        self.front_speed.append(fronts)
        for vid in ls.edge.getLastStepVehicleIDs(self.detector_edge):
            if vid not in self.crossed:
                self.crossed[vid] = (t, vehicle.getLaneID(vid))
        for c in ls.simulation.getCollisions():
            self.collisions.add((c.collider, c.victim))
        if self.traces and t >= self._next_sample_s:
            self._next_sample_s += self.space_time_period_s
            for vid in vehicle.getIDList():
                if vehicle.getLaneID(vid) in self.platoon_lanes:
                    self.space_time.append((t, float(vehicle.getPosition(vid)[0]), float(vehicle.getSpeed(vid))))

    def summary(self, duration_s: float, throughput_from_s: float) -> dict[str, Any]:
        """The run's measures (module docstring)."""
        t = np.array(self.time_s)
        v = np.array(self.speed).reshape(t.size, len(self.stream)).T
        gap = np.array(self.gap).reshape(t.size, len(self.stream)).T
        front = np.array(self.front_speed).reshape(t.size, len(self.stream)).T
        out: dict[str, Any] = {}
        window = max(duration_s - throughput_from_s, 0.0)
        late = [c for c in self.crossed.values() if c[0] >= throughput_from_s]
        out["road_throughput_veh_h"] = len(late) / window * 3600.0 if window > 0 else math.nan
        out["stream_flow_veh_h"] = self._stream_flow_veh_h()
        out["collisions_sumo"] = float(len(self.collisions))
        ttc = ttc_of_s(gap[1:], v[1:] - front[1:])
        ttc = np.where(np.isfinite(gap[1:]), ttc, np.inf)
        ours = np.array([sid in self.ours for sid in self.stream[1:]])
        out["min_ttc_s"] = _min(ttc)
        out["min_ttc_equipped_s"] = _min(ttc[ours]) if ours.any() else math.nan
        out["min_ttc_human_s"] = _min(ttc[~ours]) if (~ours).any() else math.nan
        margin = gap[1:] - rss_min_distance_m(v[1:], np.where(np.isnan(front[1:]), 0.0, front[1:]))
        out["min_rss_margin_m"] = _min(np.where(np.isfinite(gap[1:]), margin, np.inf))
        out["cut_ins"] = float(len(self.intruders))
        after = t >= BRAKE_AT_S
        v_b = float(v[0, np.argmax(after)]) if after.any() else math.nan  # the lead car's, as it brakes
        drops = [v_b - float(np.nanmin(v[i, after])) if after.any() else math.nan for i in range(len(self.stream))]
        for i, d in enumerate(drops):
            out[f"speed_drop_{i}_mps"] = d
        out["wave_amplification"] = drops[-1] / drops[0] if drops[0] and drops[0] > 0 else math.nan
        out["equipped_cars"] = float(ours.sum())
        if self.traces:
            out["space_time"] = np.array(self.space_time).reshape(-1, 3)
            out["stream_speed_mps"] = v
            out["stream_time_s"] = t
            out["stream_ids"] = list(self.stream)
        return out

    def _stream_flow_veh_h(self) -> float:
        first, last = self.stream[0], self.stream[-1]
        if first not in self.crossed or last not in self.crossed:
            return math.nan
        t0, t1 = self.crossed[first][0], self.crossed[last][0]
        if t1 <= t0:
            return math.nan
        n = sum(1 for tc, lane in self.crossed.values() if t0 < tc <= t1 and lane == self.detector_lane)
        return n / (t1 - t0) * 3600.0


def _min(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=float)
    x = x[~np.isnan(x)]
    return float(x.min()) if x.size else math.nan


@dataclass(frozen=True)
class MixedTrafficRun:
    """Runs a :func:`mixed_stream` scenario in SUMO (a :data:`~cacc_mpc.studies.runner.Runner`
    for ``sweep(run=...)``): its human followers become SUMO drivers of ``traffic``'s type
    placed where the scenario has them, the rest are ours; returns our
    :class:`~cacc_mpc.result.Result` with the run's measures in
    ``metadata["mixed_traffic"]`` (module docstring). ``traces``: also the space–time samples
    of the platoon's lane and the stream's speeds (for the figures)."""

    network: OnRamp = STUDY_ROAD
    traffic: HumanTraffic = STUDY_TRAFFIC
    throughput_from_s: float = THROUGHPUT_FROM_S
    traces: bool = False

    def __call__(self, scenario: Scenario) -> Result:
        if not isinstance(scenario, Scenario):
            raise ConfigError(f"MixedTrafficRun needs a Scenario, got {type(scenario).__name__}")
        followers = scenario.followers
        if is_human(followers[-1]):
            raise ConfigError(f"MixedTrafficRun: the last follower of {scenario.name!r} (the trailer) must be ours")
        check_nonnegative("MixedTrafficRun.throughput_from_s", self.throughput_from_s)  # ≥ the run: NaN
        x0 = initial_positions_m(scenario)
        stream: list[str] = [sumo_id(0)]
        placed: list[tuple[float, float]] = []
        row = 0
        for k, f in enumerate(followers[:-1]):
            if is_human(f):
                stream.append(placed_id(len(placed)))
                placed.append((x0[k + 1], float(f.initial_speed_mps)))
            else:
                row += 1
                stream.append(sumo_id(row))
        path = self.network.platoon_path()
        monitor = _Monitor(
            stream=stream,
            humans=[placed_id(j) for j in range(len(placed))],
            ours={sumo_id(i) for i in range(row + 2)},  # the lead car, the equipped, the trailer
            detector_edge=path.edges[-1],
            detector_lane=f"{path.edges[-1]}_{path.lane_index[-1]}",
            platoon_lanes={f"{e}_{j}" for e, j in zip(path.edges, path.lane_index, strict=True)},
            step_s=scenario.step_s,
            traces=self.traces,
        )
        reduced = dataclasses.replace(scenario, followers=_ours_only(scenario, x0))
        co = cosimulate(reduced, self.network, traffic=self.traffic, placed_humans=placed, fcd=False, step_hook=monitor)
        measures = monitor.summary(scenario.duration_s, self.throughput_from_s)
        measures["collisions_ours"] = float(co.result.collided)
        measures.update(time_gap_measures(_with_sumo_range_rate(co.result, monitor)))
        return dataclasses.replace(co.result, metadata={**co.result.metadata, "mixed_traffic": measures})


def _ours_only(scenario: Scenario, x0: list[float]) -> tuple[Any, ...]:
    """The followers of ours, each with its gap to the car of ours ahead of it (the humans
    between them taken out: SUMO drives those), so that everyone stays where ``x0`` has it."""
    kept = []
    front_x, front_length = x0[0], scenario.leader.length_m
    for k, f in enumerate(scenario.followers):
        if is_human(f):
            continue
        kept.append(dataclasses.replace(f, initial_gap_m=front_x - front_length - x0[k + 1]))
        front_x, front_length = x0[k + 1], f.length_m
    return tuple(kept)


def time_gap_measures(result: Result, window_s: tuple[float, float] = GAP_WINDOW_S) -> dict[str, float]:
    """The time gaps the equipped cars of a :class:`MixedTrafficRun` kept in ``window_s``
    (module docstring), rows 1 … n − 2 of ``result`` (row 0 the lead car, the last row the
    trailer, which no measure counts); the window is cut at the run's end:

    - ``effective_time_gap_s`` = median over those cars of
      :func:`cacc_mpc.metrics.effective_time_gaps_s` (each the median of gap/v over its
      steady-following samples: h + d₀/v for a constant-time-gap law at steady state);
    - ``kept_time_gap_s`` = :func:`cacc_mpc.metrics.kept_time_gap_s` over them (the median of
      (gap − d₀)/v: h at steady state).

    Both NaN when there is no such car (0 %: only the trailer) or none follows steadily, or
    when the window is empty."""
    nan = {"effective_time_gap_s": math.nan, "kept_time_gap_s": math.nan}
    start, end = float(window_s[0]), min(float(window_s[1]), float(result.time_s[-1]))
    if result.n_vehicles < 3 or not start < end:
        return nan
    gap = result.gap_m.copy()
    gap[-1] = math.nan  # the trailer: never following steadily, so counted by neither metric
    equipped = dataclasses.replace(result, gap_m=gap)
    return {
        "effective_time_gap_s": metrics.effective_time_gap_s(equipped, (start, end)),
        "kept_time_gap_s": metrics.kept_time_gap_s(equipped, (start, end)),
    }


def _with_sumo_range_rate(result: Result, monitor: _Monitor) -> Result:
    """``result`` with each stream car's range rate to the vehicle SUMO says is ahead of it
    (the monitor's front speed − its speed), where the monitor sampled it. The co-simulation's
    result has the gap SUMO reported but the range rate to the row ahead (our car beyond a
    SUMO driver: :func:`cacc_mpc.cosim.loop._with_sumo_gaps`), which would make the
    steady-following test of :func:`time_gap_measures` look past the driver."""
    if not monitor.time_s:
        return result
    rate = result.range_rate_mps.copy()
    steps = np.rint(np.array(monitor.time_s) / result.step_s).astype(int)
    ok = (steps >= 0) & (steps < rate.shape[1])
    speed, front = np.array(monitor.speed), np.array(monitor.front_speed)
    rows = {sumo_id(i): i for i in range(1, result.n_vehicles)}
    for j, sid in enumerate(monitor.stream):
        if sid in rows:
            rate[rows[sid], steps[ok]] = front[ok, j] - speed[ok, j]
    return dataclasses.replace(result, range_rate_mps=rate)


def mixed_traffic_metrics(result: Result) -> dict[str, float]:
    """The scalar measures :class:`MixedTrafficRun` recorded (a sweep metric)."""
    measures = result.metadata.get("mixed_traffic")
    if measures is None:
        raise ConfigError("mixed_traffic_metrics needs a result of MixedTrafficRun (metadata['mixed_traffic'])")
    return {k: float(v) for k, v in measures.items() if isinstance(v, float | int)}


def run_study(
    rates_pct: Iterable[float] = RATES_PCT,
    laws: Iterable[str] = LAWS,
    seeds: int | Iterable[int] = 5,
    *,
    duration_s: float = DURATION_S,
    executor: str = "processes",
    workers: int | None = None,
    cache_dir: Any = None,
    progress: bool = True,
) -> Any:
    """The study through :func:`cacc_mpc.studies.sweep`: one row per rate × law × seed
    (``seeds``: a count, seeds 0 … n − 1, or the seeds). Rates and laws are checked before
    any run starts; the 0 % runs, the same scenario for every law, run once per seed."""
    from ..studies import sweep

    rates = [float(check_range("rates_pct", r, 0.0, 100.0)) for r in rates_pct]
    law_list = [_law(law) for law in laws]
    if not rates or not law_list:
        raise ConfigError(f"the study needs rates and laws, got rates {rates} and laws {law_list}")
    seed_list = list(range(check_int("seeds", seeds, 1))) if isinstance(seeds, int) else list(seeds)
    factory = functools.partial(mixed_stream, duration_s=duration_s)
    table = sweep(
        factory,
        {"rate_pct": rates, "law": law_list},
        metrics=[mixed_traffic_metrics],
        seeds=seed_list,
        executor=executor,
        workers=workers,
        cache_dir=cache_dir,
        progress=progress,
        run=MixedTrafficRun(),
    )
    return table


def summarize(table: Any) -> Any:
    """Per rate and law: runs, mean and 95 % interval over seeds of the throughput, stream
    flow, wave amplification, cut-ins and the time gaps kept (effective and kept h; the
    seeds where it is NaN left out); the smallest TTC and RSS margin over seeds; runs with a
    collision (ours or SUMO's) and its Clopper–Pearson interval. The 0 % rows of every law,
    one scenario, are one row ``law = "human"``."""
    import pandas as pd

    from ..plotting import mean_interval
    from ..studies.ensemble import clopper_pearson

    frame = table.copy()
    frame.loc[frame["rate_pct"] == 0.0, "law"] = "human"
    frame = frame.drop_duplicates(subset=["rate_pct", "law", "seed"])
    rows = []
    for (rate, law), group in frame.groupby(["rate_pct", "law"], sort=False):
        ok = group[group["status"] != "error"]
        row: dict[str, Any] = {"rate_pct": rate, "law": law, "runs": len(group), "errors": len(group) - len(ok)}
        for column in (
            "road_throughput_veh_h", "stream_flow_veh_h", "wave_amplification", "cut_ins",
            "effective_time_gap_s", "kept_time_gap_s",
        ):  # fmt: skip
            mean, half = mean_interval(ok[column].to_numpy()) if column in ok else (math.nan, math.nan)
            row[column], row[f"{column}_ci"] = mean, half
        for column in ("min_ttc_s", "min_rss_margin_m"):
            row[column] = float(ok[column].min()) if column in ok and len(ok) else math.nan
        hit = ((ok.get("collisions_ours", 0) > 0) | (ok.get("collisions_sumo", 0) > 0)).sum() if len(ok) else 0
        row["runs_with_collision"] = int(hit)
        low, high = clopper_pearson(int(hit), len(ok)) if len(ok) else (math.nan, math.nan)
        row["collision_p_low"], row["collision_p_high"] = low, high
        rows.append(row)
    return pd.DataFrame(rows)


def figure_run(rate_pct: float = 50.0, law: str = "cacc", seed: int = 0, duration_s: float = DURATION_S) -> Result:
    """One run with its traces (:attr:`MixedTrafficRun.traces`), for the space–time figure."""
    scenario = dataclasses.replace(mixed_stream(rate_pct, law, duration_s=duration_s), seed=seed)
    return MixedTrafficRun(traces=True)(scenario)


__all__ = [
    "GAP_WINDOW_S",
    "LAWS",
    "RATES_PCT",
    "MixedTrafficRun",
    "figure_run",
    "is_human",
    "mixed_stream",
    "mixed_traffic_metrics",
    "penetration_split",
    "run_study",
    "summarize",
    "time_gap_measures",
]
