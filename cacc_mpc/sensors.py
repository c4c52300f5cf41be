"""Sensors: the front radar, the ego INS/GPS and the tyre grip estimate μ̂.

- Radar: sees only the vehicle directly ahead in the lane (:class:`~cacc_mpc.lane.Lane`), up
  to ``range_m`` (R_s = 150 m, a long-range 77 GHz ACC radar; ours, the paper leaves it
  open); measures the bumper gap R and the range rate Ṙ, optionally
  with Gaussian noise and random dropouts (a dropout reads as "no target").
- Ego INS/GPS: exact position, speed and acceleration (the paper's sensors are ideal).
- Grip (Pirelli Cyber Tyre): ``"known"`` — μ̂ equals the road's μ under the vehicle, the
  paper's assumption ("already estimated in a preceding braking manoeuvre"); or
  ``"reference_until_braking"`` — μ̂ starts at ``reference_mu`` and is replaced by the
  road's μ whenever the vehicle brakes harder than ``decel_threshold_mps2`` (the paper's
  description of how a commercial system updates it).

Random draws (common random numbers, :mod:`cacc_mpc.streams`): the radar of each vehicle
has three streams of its own, keyed by the seed and the vehicle (leader = 0),
``(Stream.RADAR_RANGE_NOISE, i)``, ``(Stream.RADAR_RANGE_RATE_NOISE, i)`` and
``(Stream.RADAR_DROPOUT, i)``, each drawn once before the run, one value per plant step from
t = 0. Another platoon size, a longer run or another noise setting of one quantity changes
no draw of another vehicle or quantity, so runs that differ in a setting see the same noise.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .faults import Fault, RadarDropout, RadarReadingNaN, WrongGripEstimate
from .lane import NONE, Lane, steps_of
from .road import RoadFriction
from .streams import RandomStreams, Stream
from .validation import MU, NONNEGATIVE, POSITIVE, Constraints, Interval, Options, Settings

GRIP_MODES = ("known", "reference_until_braking")


@dataclass(frozen=True)
class RadarConfig(Settings):
    """Front radar settings."""

    range_m: float = 150.0
    """Maximum detection range R_s [m]."""
    range_noise_std_m: float = 0.0
    range_rate_noise_std_mps: float = 0.0
    dropout_probability: float = 0.0
    """Probability that a sample has no detection."""

    constraints: ClassVar[Constraints] = {
        "range_m": POSITIVE,
        "range_noise_std_m": NONNEGATIVE,
        "range_rate_noise_std_mps": NONNEGATIVE,
        "dropout_probability": Interval(0.0, 1.0, high_open=True),
    }

    @property
    def is_ideal(self) -> bool:
        return (
            self.range_noise_std_m == 0.0 and self.range_rate_noise_std_mps == 0.0 and self.dropout_probability == 0.0
        )


@dataclass(frozen=True)
class GripEstimatorConfig(Settings):
    """Tyre grip estimate μ̂ settings."""

    mode: str = "known"
    reference_mu: float = 0.8
    """μ̂ before the first estimate [-]: the paper's dry-asphalt value."""
    decel_threshold_mps2: float = 2.0
    """Braking deceleration [m/s²] above which the tyre sensor yields an estimate (assumed:
    slip-based estimators need a clearly excited tyre; the paper gives no number)."""

    constraints: ClassVar[Constraints] = {
        "mode": Options(GRIP_MODES),
        "reference_mu": MU,
        "decel_threshold_mps2": POSITIVE,
    }


class SensorSuite:
    """The radar and grip sensing of one run (the ego INS is exact and needs no model).

    Every random draw (radar noise, dropouts) is made once, before the run, from the
    vehicle's own streams of ``rng`` (the run's :class:`~cacc_mpc.streams.RandomStreams`,
    or a generator that stands for them through its one draw).
    """

    def __init__(
        self,
        radar: RadarConfig,
        grip: GripEstimatorConfig,
        road: RoadFriction,
        n_vehicles: int,
        n_steps: int,
        step_s: float,
        rng: np.random.Generator | RandomStreams,
        faults: tuple[Fault, ...] = (),
        in_lane_from_s: tuple[float, ...] = (),
        lane: Lane | None = None,
    ) -> None:
        nf = n_vehicles - 1
        self._rows = lane is None
        """Whether the target of each follower is the row ahead (a suite built without a lane)."""
        if lane is None:  # every vehicle in the lane from its entry on, in the rows' order
            entries = steps_of(in_lane_from_s or (0.0,) * n_vehicles, step_s, n_steps)
            lane = Lane(entries, [n_steps] * n_vehicles, n_steps, [-float(i) for i in range(n_vehicles)])
        self.lane = lane
        """Who is in the lane and ahead of whom (the radar's target is :attr:`Lane.ahead`)."""
        self.in_lane_from_step = lane.entry_step
        """First step each vehicle is in the lane (``Scenario.in_lane_from_s``)."""
        shape = (n_steps, nf)
        self.range_m = radar.range_m
        streams = RandomStreams.of(rng)

        def per_vehicle(stream: Stream, draw: Callable[[np.random.Generator], np.ndarray]) -> np.ndarray:
            """(step, follower) array: column j − 1 is ``draw`` from vehicle j's own stream."""
            columns = [draw(streams.generator(stream, j)) for j in range(1, n_vehicles)]
            return np.stack(columns, axis=1) if columns else np.empty(shape)

        std, rate_std, p_drop = radar.range_noise_std_m, radar.range_rate_noise_std_mps, radar.dropout_probability
        self._range_noise = (
            per_vehicle(Stream.RADAR_RANGE_NOISE, lambda g: g.normal(0.0, std, n_steps)) if std > 0 else None
        )
        self._rate_noise = (
            per_vehicle(Stream.RADAR_RANGE_RATE_NOISE, lambda g: g.normal(0.0, rate_std, n_steps))
            if rate_std > 0
            else None
        )
        self._dropout = per_vehicle(Stream.RADAR_DROPOUT, lambda g: g.random(n_steps) < p_drop) if p_drop > 0 else None
        time_s = np.arange(n_steps) * step_s
        self._corrupt: dict[str, np.ndarray] = {}
        for fault in faults:
            if isinstance(fault, RadarDropout | RadarReadingNaN):
                window = (time_s >= fault.start_s) & (time_s < fault.end_s)
                if isinstance(fault, RadarDropout):
                    if self._dropout is None:
                        self._dropout = np.zeros(shape, dtype=bool)
                    self._dropout[window, fault.vehicle - 1] = True
                else:
                    corrupt = self._corrupt.setdefault(fault.signal, np.zeros(shape, dtype=bool))
                    corrupt[window, fault.vehicle - 1] = True
        self._wrong_grip = [f for f in faults if isinstance(f, WrongGripEstimate)]
        self._road = road
        self._grip = grip
        self.mu = np.full(n_vehicles, road.mu)
        """Road friction μ under each vehicle now (a new array when it changes; a uniform
        road's is read-only, so that a plant may keep what it worked out of it)."""
        if road.is_uniform:
            self.mu.flags.writeable = False
        self._estimator = np.full(n_vehicles, grip.reference_mu)
        self.mu_estimate = self._estimator
        """Grip estimate μ̂ of each vehicle now (as reported, faults included)."""
        # one uniform road, known to every car, no wrong readings: μ and μ̂ never change
        self._static = road.is_uniform and grip.mode == "known" and not self._wrong_grip
        if self._static:
            self._estimator[:] = self.mu
        self._estimate_list = self._estimator.tolist()
        self._simple = self._dropout is None and self._range_noise is None and self._rate_noise is None
        self._simple = self._simple and not self._corrupt
        self._all_in_lane_step = max(self.in_lane_from_step)

    @property
    def constant(self) -> bool:
        """Whether :attr:`mu` and :attr:`mu_estimate` stay as they are all run (one uniform
        road, a known grip, no wrong readings)."""
        return self._static

    def mu_estimate_list(self) -> list[float]:
        """:attr:`mu_estimate` as Python floats."""
        return self._estimate_list if self._static else self.mu_estimate.tolist()

    def sense_grip(self, position_m: np.ndarray, accel_mps2: np.ndarray, time_s: float) -> None:
        """Update :attr:`mu` (the road under each vehicle) and :attr:`mu_estimate` (μ̂)."""
        if self._static:
            return
        if not self._road.is_uniform:
            self.mu = self._road.mu_at(position_m, time_s)
        if self._grip.mode == "known":
            self._estimator[:] = self.mu
        else:
            braking = accel_mps2 < -self._grip.decel_threshold_mps2
            self._estimator[braking] = self.mu[braking]
        if not self._wrong_grip:
            self.mu_estimate = self._estimator
            return
        # a wrong reading replaces what the sensor reports, not what the estimator has learnt
        self.mu_estimate = self._estimator.copy()
        for fault in self._wrong_grip:
            if fault.start_s <= time_s < fault.end_s:
                if fault.vehicle is None:
                    self.mu_estimate[1:] = fault.mu_estimate
                else:
                    self.mu_estimate[fault.vehicle] = fault.mu_estimate

    def radar_all(self, step: int, gaps_m: list[float], speeds_mps: list[float]) -> tuple[list[float], list[float]]:
        """(ranges, range rates) every follower measures at ``step`` from the true gaps to the
        vehicles ahead of them in the lane (``inf`` for none) and the speeds (leader first),
        as :meth:`radar` gives them one by one; an ideal radar with the lane in the rows'
        order takes a short path with the same result."""
        nan, lane = math.nan, self.lane
        if lane.chain or self._rows:
            behind = speeds_mps[1:]
            if self._simple and (lane.chain or step >= self._all_in_lane_step):
                limit = self.range_m
                if min(gaps_m) > 0.0 and max(gaps_m) <= limit and not math.isnan(sum(gaps_m)):  # every car in range
                    return gaps_m, [a - b for a, b in zip(speeds_mps, behind, strict=False)]
                ranges = [g if 0.0 < g <= limit else nan for g in gaps_m]
                rates = [
                    a - b if 0.0 < g <= limit else nan for g, a, b in zip(gaps_m, speeds_mps, behind, strict=False)
                ]
                return ranges, rates
            readings = [
                self.radar(step, j, g, a - b)
                for j, (g, a, b) in enumerate(zip(gaps_m, speeds_mps, behind, strict=False))
            ]
        else:
            ahead = lane.ahead
            readings = [
                self.radar(step, j, g, nan if a == NONE else speeds_mps[a] - speeds_mps[j + 1], a)
                for j, (g, a) in enumerate(zip(gaps_m, ahead[1:], strict=True))
            ]
        return [r for r, _ in readings], [rate for _, rate in readings]

    def radar_arrays(
        self, step: int, gaps_m: np.ndarray | list[float], speeds_mps: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`radar_all` as arrays over the followers (the same values, to the last bit),
        for a loop that steps laws in batches: an ideal radar with the lane in the rows'
        order measures R = the true gap and Ṙ = v_{i−1} − v_i wherever 0 < R ≤ R_s, by a few
        array operations on the gaps (an array) and the speeds (leader first)."""
        lane = self.lane
        rows_ok = lane.chain or (self._rows and step >= self._all_in_lane_step)
        if isinstance(gaps_m, np.ndarray) and self._simple and rows_ok:
            rates = speeds_mps[:-1] - speeds_mps[1:]
            limit = self.range_m
            if (
                np.minimum.reduce(gaps_m) > 0.0 and np.maximum.reduce(gaps_m) <= limit
            ):  # every car in range (a NaN fails the test)
                return gaps_m, rates
            seen = (gaps_m > 0.0) & (gaps_m <= limit)
            return np.where(seen, gaps_m, math.nan), np.where(seen, rates, math.nan)
        gaps = gaps_m.tolist() if isinstance(gaps_m, np.ndarray) else gaps_m
        ranges, range_rates = self.radar_all(step, gaps, speeds_mps.tolist())
        return np.array(ranges), np.array(range_rates)

    def in_lane(self, vehicle: int, step: int) -> bool:
        """Whether ``vehicle`` is in the lane at ``step`` (seen, heard and hittable)."""
        return self.lane.in_lane(vehicle, step)

    def radar(
        self, step: int, follower: int, gap_m: float, range_rate_mps: float, target: int | None = None
    ) -> tuple[float, float]:
        """(range R [m], range rate Ṙ [m/s]) that follower ``follower`` (0-based, vehicle
        ``follower + 1``) measures of ``target`` (default: the row ahead, vehicle
        ``follower``), or (NaN, NaN) for no target: beyond the range, no vehicle ahead (gap ≤ 0
        is not a target; the target not in the lane, e.g. before it cuts in), a dropout, or
        a reading that fails the plausibility check (non-finite)."""
        target = follower if target is None else target
        if (
            not (0.0 < gap_m <= self.range_m)
            or target == NONE
            or not self.lane.in_lane(target, step)
            or (self._dropout is not None and self._dropout[step, follower])
        ):
            return math.nan, math.nan
        if self._range_noise is not None:
            gap_m += float(self._range_noise[step, follower])
        if self._rate_noise is not None:
            range_rate_mps += float(self._rate_noise[step, follower])
        if self._corrupt:
            if "range_m" in self._corrupt and self._corrupt["range_m"][step, follower]:
                gap_m = math.nan
            if "range_rate_mps" in self._corrupt and self._corrupt["range_rate_mps"][step, follower]:
                range_rate_mps = math.nan
            if not (math.isfinite(gap_m) and math.isfinite(range_rate_mps)):  # plausibility check
                return math.nan, math.nan
        return gap_m, range_rate_mps
