"""Scenarios: plain, validated, picklable descriptions of one run.

A :class:`Scenario` is a tree of frozen dataclasses (cheap to create, safe to send to worker
processes): an imposed-motion leader (row 0 of every result), the followers in order with
their plant and controller settings and initial conditions, the road friction, the V2V
channel, the sensors, the duration, the plant step and the random seed. All validation
happens here, when the scenario is built, before any simulation step runs.
"""

from __future__ import annotations

import itertools
import math
import os
from dataclasses import dataclass, field, fields, replace
from typing import Any, ClassVar

import numpy as np

from . import scenario_files
from .channel import ChannelConfig, LinkChannel, links_of
from .constants import GRAVITY_MPS2
from .controllers.base import ControllerConfig
from .errors import (
    ConfigError,
    ConfigTypeError,
    check_finite,
    check_instance,
    check_int,
    check_nonnegative,
    check_positive,
    check_range,
    check_whole_multiple,
    normalise_numbers,
    reject_unknown_keys,
)
from .faults import Fault, check_faults
from .lane import steps_of
from .leader import ACCEL_LAG, SPEED, ConstantSpeed, LeaderProfile, PiecewiseSpeed, SineSpeed, leader_trajectory
from .plants import LagPlantConfig, PlantConfig
from .road import RoadFriction
from .sensors import GripEstimatorConfig, RadarConfig
from .signals import INTEGER_SIGNALS, SIGNALS
from .validation import BOOLEAN, FINITE, NONNEGATIVE, POSITIVE, Constraints, Interval, OrNone, Settings

VEHICLE_LENGTH_M = 4.1
"""Car length [m]: a 2012 VW New Beetle is 4.28 m long; we take 4.1 m, a compact car."""
MAX_POSITION_M = 1.0e7
"""Largest |position| [m] of a vehicle at t = 0 (10 000 km, a quarter of the Earth's
circumference). Positions are float64 (52-bit fraction): below 2²⁴ m ≈ 1.68e7 m one unit
in the last place is at most 2²³⁻⁵² m = 2⁻²⁹ m ≈ 1.9 nm, so gaps computed as differences of
positions keep nanometre resolution even after an hour at 200 km/h (+200 km); at 1e17 m it
is 2⁵⁶⁻⁵² m = 16 m, and a gap of a few metres would be lost to rounding."""


@dataclass(frozen=True)
class LeaderSpec(Settings):
    """The leading vehicle: it follows ``profile`` exactly."""

    profile: LeaderProfile
    initial_position_m: float = 0.0
    """Front-bumper position at t = 0 [m]."""
    length_m: float = VEHICLE_LENGTH_M
    visible_from_s: float = 0.0
    """Before this time the leader is not in the lane (no radar echo, no V2V): a cut-in. The
    leader's entry into the lane (:attr:`Scenario.in_lane_from_s`)."""
    in_lane_until_s: float = math.inf
    """From this time on the leader is in another lane (it changed lanes: a cut-out); ∞: never."""
    connected: bool = True
    """Whether the leader has V2V (a car without it sends nothing)."""
    lag_s: float | None = None
    """None: the profile is followed exactly (a lag-free leader, the paper's runs) and its
    messages declare no lag (a receiver gets no credit for one). A number τ [s]: the profile's
    acceleration passes through a first-order lag of that time constant
    (:func:`~cacc_mpc.leader.lagged_profile`), as a car's lower level does, and the leader's
    messages declare it (``V2VMessage.decel_lag_s``)."""

    constraints: ClassVar[Constraints] = {
        "lag_s": OrNone(ACCEL_LAG),
        "initial_position_m": Interval(-MAX_POSITION_M, MAX_POSITION_M),
        "length_m": POSITIVE,
        "visible_from_s": NONNEGATIVE,
        "connected": BOOLEAN,
    }

    def __post_init__(self) -> None:
        # the profile first, with its own message ("a leader profile", no type name)
        if not isinstance(self.profile, ConstantSpeed | PiecewiseSpeed | SineSpeed):
            raise ConfigTypeError(f"LeaderSpec.profile must be a leader profile, got {self.profile!r}")
        super().__post_init__()
        _check_lane_interval("LeaderSpec", self.visible_from_s, self.in_lane_until_s, "visible_from_s")


@dataclass(frozen=True)
class VehicleSpec(Settings):
    """A controlled follower."""

    controller: ControllerConfig
    initial_gap_m: float
    """Bumper-to-bumper gap to the vehicle of the row before it at t = 0 [m], > 0; a vehicle
    that is in another lane at t = 0 (``in_lane_from_s > 0``) may be beside or behind it too
    (≤ 0). The vehicles in the lane at t = 0 must not overlap (checked by the scenario)."""
    initial_speed_mps: float
    """Speed at t = 0 [m/s], in [0, :data:`~cacc_mpc.constants.MAX_SPEED_MPS`] (beyond it
    float64 positions lose the resolution of the gaps computed from them)."""
    set_speed_mps: float
    """Driver set speed v_user [m/s]; like ``initial_speed_mps`` finite and within
    [0, :data:`~cacc_mpc.constants.MAX_SPEED_MPS`], so positions keep their gap resolution."""
    plant: PlantConfig = field(default_factory=LagPlantConfig)
    length_m: float = VEHICLE_LENGTH_M
    initial_accel_mps2: float = 0.0
    """Acceleration at t = 0 [m/s²]: within the plant's actuator limits (``accel_min_mps2``,
    ``accel_max_mps2`` when the plant has them) and, checked by the :class:`Scenario`, within
    the tyre limit μ·g of the road under the vehicle at t = 0: a state no car can be in would
    make the first steps of a run (speed changing faster than the tyres allow) unphysical."""
    in_lane_from_s: float = 0.0
    """When the vehicle enters the lane [s] (0: in it from the start; later: it merges in from
    an on-ramp or another lane). Before it, the vehicle drives in another lane: its radar
    sees no car of this lane, no car of this lane sees it, and it cannot hit or be hit
    (:mod:`cacc_mpc.lane`)."""
    in_lane_until_s: float = math.inf
    """When the vehicle leaves the lane [s] (it changes lanes; ∞: never). It stays in the
    radio network: it keeps broadcasting, but no car of this lane takes it for the car ahead."""
    connected: bool = True
    """Whether the vehicle has V2V: it broadcasts and receives. A car without it (a human
    driver, an unequipped car) sends nothing, so the car behind it gets no message from the
    car it follows."""

    constraints: ClassVar[Constraints] = {
        "initial_speed_mps": SPEED,  # ≤ MAX_SPEED_MPS: gap resolution
        "set_speed_mps": SPEED,  # NaN and inf refused by name too
        "length_m": POSITIVE,
        "initial_accel_mps2": FINITE,
        "connected": BOOLEAN,
    }

    def __post_init__(self) -> None:
        # controller and plant first, with their own messages (no type name, a hint for the plant)
        if not isinstance(self.controller, ControllerConfig):
            raise ConfigTypeError(f"VehicleSpec.controller must be a ControllerConfig, got {self.controller!r}")
        if not isinstance(self.plant, PlantConfig):
            raise ConfigTypeError(f"VehicleSpec.plant must be a PlantConfig, e.g. LagPlantConfig(), got {self.plant!r}")
        super().__post_init__()
        _check_lane_interval("VehicleSpec", self.in_lane_from_s, self.in_lane_until_s)
        # the gap's bounds depend on in_lane_from_s (not a bound of the table)
        if self.in_lane_from_s > 0.0:  # in another lane at t = 0: beside or behind the row before it too
            check_range("VehicleSpec.initial_gap_m", self.initial_gap_m, -MAX_POSITION_M, MAX_POSITION_M)
        else:
            check_range("VehicleSpec.initial_gap_m", self.initial_gap_m, 0.0, MAX_POSITION_M, low_open=True)
        accel = self.initial_accel_mps2
        low = getattr(self.plant, "accel_min_mps2", -math.inf)
        high = getattr(self.plant, "accel_max_mps2", math.inf)
        if not low <= accel <= high:
            raise ConfigError(
                f"VehicleSpec.initial_accel_mps2 must lie within the plant's actuator limits "
                f"[{low}, {high}] m/s² ({type(self.plant).__name__}), got {self.initial_accel_mps2!r}"
            )


@dataclass(frozen=True)
class Scenario:
    """One run: leader, followers, road, channel, sensors, timing and seed."""

    name: str
    leader: LeaderSpec
    followers: tuple[VehicleSpec, ...]
    duration_s: float
    step_s: float = 0.01
    """Plant integration step [s] (ours: 100 Hz, the reference controllers' rate)."""
    road: RoadFriction = field(default_factory=RoadFriction)
    channel: ChannelConfig = field(default_factory=ChannelConfig)
    link_channels: tuple[LinkChannel, ...] = ()
    """Per-link overrides of ``channel``'s latency and loss (e.g. a worse link to the vehicle
    two ahead); links not named use ``channel``. An override with ``enabled=False`` switches
    its link off; overrides under a disabled ``channel`` (no V2V at all) are rejected rather
    than silently ignored (:class:`~cacc_mpc.channel.LinkChannel`)."""
    radar: RadarConfig = field(default_factory=RadarConfig)
    grip: GripEstimatorConfig = field(default_factory=GripEstimatorConfig)
    seed: int = 0
    """Seed of every random draw of the run (channel, radar): same seed, same run."""
    description: str = ""
    faults: tuple[Fault, ...] = ()
    """Deterministic faults injected in the run (:mod:`cacc_mpc.faults`)."""

    def __post_init__(self) -> None:
        normalise_numbers(self)
        check_instance("Scenario.name", self.name, str)
        check_instance("Scenario.description", self.description, str)
        if not isinstance(self.followers, tuple | list):
            raise ConfigTypeError(f"Scenario.followers must be a tuple of VehicleSpec, got {self.followers!r}")
        object.__setattr__(self, "followers", tuple(self.followers))
        if not self.followers:
            raise ConfigError("Scenario.followers must hold at least one vehicle, got none")
        for k, f in enumerate(self.followers):
            if not isinstance(f, VehicleSpec):
                raise ConfigTypeError(f"Scenario.followers[{k}] must be a VehicleSpec, got {f!r}")
        check_instance("Scenario.leader", self.leader, LeaderSpec)
        check_instance("Scenario.road", self.road, RoadFriction)
        check_instance("Scenario.channel", self.channel, ChannelConfig)
        check_instance("Scenario.radar", self.radar, RadarConfig)
        check_instance("Scenario.grip", self.grip, GripEstimatorConfig)
        dt = check_positive("Scenario.step_s", self.step_s)
        duration = check_positive("Scenario.duration_s", self.duration_s)
        if duration < dt:
            raise ConfigError(f"Scenario.duration_s={duration} is shorter than step_s={dt}")
        object.__setattr__(self, "seed", check_int("Scenario.seed", self.seed, 0))
        _check_memory(self)
        for k, f in enumerate(self.followers):
            check_whole_multiple(
                f"Scenario.followers[{k}].controller.sample_period_s", f.controller.sample_period_s, dt
            )
        if self.channel.enabled:
            check_whole_multiple("Scenario.channel.broadcast_period_s", self.channel.broadcast_period_s, dt)
        if not isinstance(self.link_channels, tuple | list):
            raise ConfigTypeError(f"Scenario.link_channels must be a tuple of LinkChannel, got {self.link_channels!r}")
        object.__setattr__(self, "link_channels", tuple(self.link_channels))
        if self.link_channels and not self.channel.enabled:
            raise ConfigError(
                f"Scenario.link_channels must be empty when Scenario.channel.enabled is False (no V2V at all), got "
                f"{len(self.link_channels)} override(s); to switch off single links keep the channel enabled and "
                "give those links LinkChannel(sender, receiver, ChannelConfig(enabled=False))"
            )
        seen: set[tuple[int, int]] = set()
        for k, lc in enumerate(self.link_channels):
            if not isinstance(lc, LinkChannel):
                raise ConfigTypeError(f"Scenario.link_channels[{k}] must be a LinkChannel, got {lc!r}")
            if lc.receiver >= self.n_vehicles:
                raise ConfigError(
                    f"Scenario.link_channels[{k}].receiver={lc.receiver} is beyond the last vehicle "
                    f"{self.n_vehicles - 1}"
                )
            if (lc.sender, lc.receiver) in seen:
                raise ConfigError(f"Scenario.link_channels names the link {lc.sender} → {lc.receiver} twice")
            seen.add((lc.sender, lc.receiver))
            if lc.channel.broadcast_period_s != self.channel.broadcast_period_s:
                raise ConfigError(
                    f"Scenario.link_channels[{k}].channel.broadcast_period_s={lc.channel.broadcast_period_s} "
                    f"must equal the sender's Scenario.channel.broadcast_period_s={self.channel.broadcast_period_s}"
                )
        _check_lane_events(self)
        if self.link_channels:
            links = set(self.v2v_links)
            for k, lc in enumerate(self.link_channels):
                if (lc.sender, lc.receiver) not in links:
                    raise ConfigError(
                        f"Scenario.link_channels[{k}] overrides the link {lc.sender} → {lc.receiver}, which this "
                        f"scenario does not have (topology {self.channel.topology!r}, connected {self.connected})"
                    )
        if not isinstance(self.faults, tuple | list):
            raise ConfigTypeError(f"Scenario.faults must be a tuple of faults, got {self.faults!r}")
        object.__setattr__(self, "faults", tuple(self.faults))
        check_faults("Scenario.faults", self.faults, self.n_vehicles, self.v2v_links if self.channel.enabled else None)
        _check_initial_states(self)
        _check_leader_grip(self)

    @property
    def n_vehicles(self) -> int:
        """Leader plus followers."""
        return 1 + len(self.followers)

    @property
    def n_steps(self) -> int:
        """Number of recorded samples, t = 0 included."""
        return round(self.duration_s / self.step_s) + 1

    @property
    def in_lane_from_s(self) -> tuple[float, ...]:
        """When each vehicle enters the lane [s], row 0 the leader (``LeaderSpec.visible_from_s``,
        a cut-in), then each follower's ``in_lane_from_s``. Before it a vehicle gives no radar
        echo, is taken for the car ahead by no one and cannot be hit (:mod:`cacc_mpc.lane`)."""
        return (self.leader.visible_from_s, *(f.in_lane_from_s for f in self.followers))

    @property
    def in_lane_until_s(self) -> tuple[float, ...]:
        """When each vehicle leaves the lane [s] (∞: never), row 0 the leader."""
        return (self.leader.in_lane_until_s, *(f.in_lane_until_s for f in self.followers))

    @property
    def connected(self) -> tuple[bool, ...]:
        """Whether each vehicle has V2V, row 0 the leader."""
        return (self.leader.connected, *(f.connected for f in self.followers))

    @property
    def lane_is_static(self) -> bool:
        """Whether every vehicle is in the lane from the first step to the last (nobody enters
        or leaves): the lane then keeps the rows' order all run."""
        n = self.n_steps
        return all(k == 0 for k in steps_of(self.in_lane_from_s, self.step_s, n)) and all(
            k >= n for k in steps_of(self.in_lane_until_s, self.step_s, n)
        )

    @property
    def v2v_links(self) -> list[tuple[int, int]]:
        """The V2V links (sender, receiver) of this run (:func:`cacc_mpc.channel.links_of`;
        none without V2V)."""
        if not self.channel.enabled:
            return []
        return links_of(self.channel.topology, self.connected, self.lane_is_static)

    @property
    def estimated_result_bytes(self) -> int:
        """Memory of this run's result [bytes]: every float signal, the integer ones, and the
        declared diagnostics and plant signals, vehicle × step, plus the step-major buffers
        the loop records into (:data:`RECORDING_BUFFER_BYTES` per sample; the run allocates
        all of it up front, so its memory does not grow while it runs)."""
        extra = {d for f in self.followers for d in type(f.controller).diagnostic_signals}
        extra |= {s for f in self.followers for s in type(f.plant).recorded_signals}
        per_sample = 8 * (N_FLOAT_SIGNALS + len(extra)) + N_INTEGER_SIGNAL_BYTES + RECORDING_BUFFER_BYTES
        return self.n_vehicles * self.n_steps * per_sample

    def replace(self, **changes: Any) -> Scenario:
        """A copy with ``changes`` applied (unknown field names are rejected)."""
        reject_unknown_keys("Scenario", changes, {f.name for f in fields(self)})
        return replace(self, **changes)

    def to_toml(self) -> str:
        """This scenario as the text of a scenario file: every field of every table, so
        :meth:`from_toml` gives back an equal scenario (:mod:`cacc_mpc.scenario_files`)."""
        return scenario_files.to_toml(self)

    @classmethod
    def from_toml(cls, source: str | os.PathLike[str]) -> Scenario:
        """The scenario of a scenario file: ``source`` is its path (a ``str`` without a line
        break, or a :class:`pathlib.Path`) or its TOML text. The file is checked as the
        Python API checks a scenario, plus its size, format version, keys and value types
        (:mod:`cacc_mpc.scenario_files`)."""
        return scenario_files.from_toml(cls, source)


N_FLOAT_SIGNALS = len(SIGNALS) - len(INTEGER_SIGNALS)
N_INTEGER_SIGNAL_BYTES = 1 + 1 + 4
"""Bytes per sample of ``mode`` (int8), ``solver_status`` (int8), ``iterations`` (int32)."""
RECORDING_BUFFER_BYTES = 8 * 7 + 2
"""Bytes per sample of the loop's recording buffers (:class:`~cacc_mpc.result.Recorder`):
position, speed, acceleration, command, μ, μ̂ and message send time as floats, mode and
status as int8, turned into the result's arrays after the run."""
MEMORY_FRACTION = 0.5
"""Largest share of the machine's physical memory one run's result may take."""


def _physical_memory_bytes() -> int | None:
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):  # not POSIX: no estimate, no limit
        return None


def _check_memory(scenario: Scenario) -> None:
    """Reject a run whose result cannot fit in memory, before anything is allocated (and a
    step count beyond 2⁵³, where float64 no longer counts steps exactly, on any machine)."""
    ratio = scenario.duration_s / scenario.step_s
    if not ratio < 2.0**53:  # also inf (e.g. 1e308 s at 1 ms): no run has that many steps
        raise ConfigError(
            f"Scenario.duration_s={scenario.duration_s} at step_s={scenario.step_s} is {ratio:.3g} steps, "
            "more than 2**53; shorten the run or lengthen step_s"
        )
    total = _physical_memory_bytes()
    need = scenario.estimated_result_bytes
    if total is not None and need > MEMORY_FRACTION * total:
        raise ConfigError(
            f"Scenario.duration_s={scenario.duration_s} at step_s={scenario.step_s} with {scenario.n_vehicles} "
            f"vehicles needs about {need / 2**30:.1f} GiB for its result, more than {MEMORY_FRACTION:.0%} of this "
            f"machine's {total / 2**30:.1f} GiB; shorten the run, lengthen step_s or split it"
        )


def _check_lane_interval(owner: str, from_s: float, until_s: float, from_name: str = "in_lane_from_s") -> None:
    """A lane interval [from, until): from ≥ 0 and finite, until later than from (∞: never leaves)."""
    check_nonnegative(f"{owner}.{from_name}", from_s)
    if until_s != math.inf:
        check_finite(f"{owner}.in_lane_until_s", until_s)
    if not until_s > from_s:
        raise ConfigError(
            f"{owner}.in_lane_until_s={until_s!r} must be later than {owner}.{from_name}={from_s!r}: a vehicle "
            "cannot leave a lane before it is in it"
        )


def _check_lane_events(scenario: Scenario) -> None:
    """Every lane event lies within the run: an entry at or before ``duration_s``, an exit
    within (0, ``duration_s``] or never; and some vehicle is in the lane at t = 0."""
    duration = scenario.duration_s
    for row, (entry, leave) in enumerate(zip(scenario.in_lane_from_s, scenario.in_lane_until_s, strict=True)):
        owner = "Scenario.leader" if row == 0 else f"Scenario.followers[{row - 1}]"
        entry_name = "visible_from_s" if row == 0 else "in_lane_from_s"
        if entry > duration:
            raise ConfigError(
                f"{owner}.{entry_name}={entry!r} is after the run ends (duration_s={duration!r}): the vehicle would "
                "never be in the lane"
            )
        if math.isfinite(leave) and leave > duration:
            raise ConfigError(
                f"{owner}.in_lane_until_s={leave!r} is after the run ends (duration_s={duration!r}); use inf for a "
                "vehicle that stays in the lane"
            )
        first, end = steps_of((entry, leave), scenario.step_s, scenario.n_steps)
        if first >= end:
            raise ConfigError(
                f"{owner}.{entry_name}={entry!r} to in_lane_until_s={leave!r} holds no plant step of "
                f"step_s={scenario.step_s!r}: the vehicle would never be in the lane"
            )


def _check_leader_grip(scenario: Scenario) -> None:
    """Reject an imposed leader motion the road cannot carry: |a_lead(t)| ≤ μ(x_lead(t), t)·g.

    Beyond the tyre limit no follower could stop behind such a leader (every follower would
    collide); the leader is a physical car too. Checked at every sample and, as the mean
    (v_{k+1} − v_k)/Δt over every step against the larger limit of its two ends, between
    samples: a ramp shorter than one step has no sample inside it.
    """
    lead = scenario.leader
    time_s = np.arange(scenario.n_steps) * scenario.step_s
    position_m, speed_mps, accel_mps2 = leader_trajectory(lead.profile, lead.initial_position_m, time_s)
    limit = scenario.road.mu_along(position_m, time_s) * GRAVITY_MPS2
    # the mean acceleration over each step too: a ramp shorter than a step has no sample inside
    # (a = 0 at every sample) but moves the speed between two samples
    mean = np.append(np.abs(np.diff(speed_mps)) / scenario.step_s, 0.0)
    mean_over = mean > np.maximum(limit, np.append(limit[1:], limit[-1])) * (1.0 + 1e-9)
    over = np.flatnonzero((np.abs(accel_mps2) > limit * (1.0 + 1e-9)) | mean_over)
    accel_mps2 = np.maximum(np.abs(accel_mps2), mean)
    if over.size:
        k = int(over[0])
        raise ConfigError(
            f"Scenario.leader: the imposed motion needs |a| = {abs(accel_mps2[k]):.3g} m/s² at t = {time_s[k]:.2f} s, "
            f"beyond the tyre limit mu·g = {limit[k]:.3g} m/s² of the road under the leader "
            f"(mu = {limit[k] / GRAVITY_MPS2:.3g}): lower the leader's acceleration or raise mu"
        )


def initial_positions_m(scenario: Scenario) -> list[float]:
    """Front-bumper positions at t = 0 [m], leader first: each follower ``initial_gap_m``
    behind the rear bumper of the vehicle ahead."""
    x = [float(scenario.leader.initial_position_m)]
    length = scenario.leader.length_m
    for f in scenario.followers:
        x.append(x[-1] - length - f.initial_gap_m)
        length = f.length_m
    return x


def _check_initial_states(scenario: Scenario) -> None:
    """Every follower starts within :data:`MAX_POSITION_M` of the origin and with an
    acceleration the road under it can carry, |a(0)| ≤ μ(x(0), 0)·g; the vehicles in the lane
    at t = 0 do not overlap (a car in another lane then may be beside or behind any other)."""
    x = initial_positions_m(scenario)
    lengths = [scenario.leader.length_m, *(f.length_m for f in scenario.followers)]
    entries = steps_of(scenario.in_lane_from_s, scenario.step_s, scenario.n_steps)
    present = sorted((i for i, k in enumerate(entries) if k == 0), key=lambda i: -x[i])
    for front, back in itertools.pairwise(present):
        if x[front] - lengths[front] - x[back] <= 0.0:
            raise ConfigError(
                f"vehicles {front} and {back} overlap in the lane at t = 0 (bumper gap "
                f"{x[front] - lengths[front] - x[back]:.6g} m): two vehicles cannot be at the same position"
            )
    mu = scenario.road.mu_at(np.array(x), 0.0)
    for k, f in enumerate(scenario.followers):
        if abs(x[k + 1]) > MAX_POSITION_M:
            raise ConfigError(
                f"Scenario.followers[{k}] starts at x = {x[k + 1]:.9g} m (the leader's position minus the lengths "
                f"and initial gaps ahead), beyond ±{MAX_POSITION_M:g} m where float64 positions keep nanometre "
                "resolution: shorten the gaps or move the leader"
            )
        limit = float(mu[k + 1]) * GRAVITY_MPS2
        if abs(f.initial_accel_mps2) > limit:
            raise ConfigError(
                f"Scenario.followers[{k}].initial_accel_mps2={f.initial_accel_mps2!r} is beyond the tyre limit "
                f"mu·g = {limit:.3g} m/s² of the road under the vehicle at t = 0 (mu = {float(mu[k + 1]):.3g})"
            )


def declarations(scenario: Scenario) -> list[tuple[float, float, bool]]:
    """(braking limit [m/s²], lag [s], limit within −μ̂ g) each vehicle of ``scenario``
    declares in its V2V messages (:class:`~cacc_mpc.channel.V2VMessage`; the leader first),
    NaN where it cannot honestly declare one.

    - The **braking limit** of a follower is the lowest command its controller may give
      (``emergency_accel_min_mps2`` where the law has an emergency stage, else
      ``accel_min_mps2``), within its plant's brake limit where the plant has one. A law with
      an emergency stage (the MPC) commands that authority in full braking and lets the tyres
      limit it, so what it may do on this road is max(limit, −μ g); it declares its estimate
      max(limit, −μ̂ g) at the time of each message (the third entry True). A μ̂ below the true
      μ makes that understate: its braking then exceeds the declared limit, which the
      receiver's trust check reads as a contradiction and answers by withdrawing the credit.
      An imposed leader declares none.
    - The **lag** is the plant's first-order lag for a lag plant (its lower level is exactly
      that, :class:`~cacc_mpc.plants.LagPlantConfig`); another plant's equivalent lag is only
      identified, not a bound, and is not declared. The leader declares ``LeaderSpec.lag_s``.
    """
    lead = scenario.leader
    out = [(math.nan, math.nan if lead.lag_s is None else float(lead.lag_s), False)]
    for f in scenario.followers:
        controller = f.controller
        emergency_floor = getattr(controller, "emergency_accel_min_mps2", None)
        floor = getattr(controller, "accel_min_mps2", math.nan) if emergency_floor is None else emergency_floor
        plant_floor = getattr(f.plant, "accel_min_mps2", None)
        if plant_floor is not None and math.isfinite(floor):
            floor = max(floor, plant_floor)
        lag = float(f.plant.lag_s) if isinstance(f.plant, LagPlantConfig) else math.nan
        out.append((float(floor), lag, emergency_floor is not None))
    return out
