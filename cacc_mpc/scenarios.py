"""Scenario factories: the paper's runs and a few more.

- :func:`paper_braking` — "Vehicle approaching and sudden braking" (3 vehicles, 140 m
  spacing, leader 90 km/h, v_user 100 km/h, leader brakes 90 → 30 km/h at −4.5 m/s² at
  t = 150 s; μ = 0.8 dry or 0.5 wet).
- :func:`paper_oscillation` — "Oscillatory movement of the leading vehicle" (8 vehicles,
  leader 80 ± 4 km/h sine, T = 40 s or 20 s, μ = 0.8; RMS window [130, 210] s).
- :func:`cut_in`, :func:`stop_and_go`, :func:`wet_patch` — further standard tests.
- :func:`braking_to_standstill` — the leader brakes from cruising speed to a standstill at a
  fraction of the road's grip limit μg (8 vehicles; the MPC's out-of-sample braking).
- Traffic, where cars come and go (:mod:`cacc_mpc.lane`): :func:`cut_out` (the car ahead
  changes lanes and reveals a stopped or slower car), :func:`merge` (a car enters between
  two members), :func:`join_tail` (a connected car joins at the tail), :func:`leave_middle`
  (a member leaves and its follower closes up) and :func:`mixed_platoon` (per-car
  controller, plant, lag and V2V, human drivers included).

Every factory takes ``controller`` (a registered name or a config object), ``time_gap_s``
(None: that controller's default), ``plant`` (``"lag"``, ``"detailed"`` or a plant config,
see :mod:`cacc_mpc.plants`) and any :class:`Scenario` field as a keyword (``seed=3``,
``channel=ChannelConfig(...)``, ``duration_s=...``), and ``leader_lag_s``: how the imposed
leader drives. In the paper's two runs it follows its profile exactly and declares no lag
(the paper's "leading vehicle with imposed motion"; ``leader_lag_s=None``, their default); in
every other factory it is a car: its profile passes through the followers' plant lag
(0.5 s on the lag plant) and its V2V messages declare that lag, so that a follower's credit
for it is honest (:data:`PLANT_LAG`, their default). ``leader_lag_s=None`` gives any of them
the lag-free leader, a number any lag.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from dataclasses import fields
from typing import Any

from . import paper
from .constants import GRAVITY_MPS2, kmh_to_mps
from .controllers.base import ControllerConfig, controller_config, spacing_policy
from .controllers.cruise import CruiseConfig
from .errors import (
    ConfigError,
    check_bool,
    check_finite,
    check_int,
    check_mu,
    check_positive,
    check_range,
    did_you_mean,
    reject_unknown_keys,
)
from .leader import ConstantSpeed, PiecewiseSpeed, SineSpeed, SpeedChange
from .plants import LagPlantConfig, PlantConfig, plant_config
from .road import MU_DRY, FrictionPatch, RoadFriction
from .scenario import VEHICLE_LENGTH_M, LeaderSpec, Scenario, VehicleSpec

PAPER_SET_SPEED_MPS = kmh_to_mps(100.0)
"""v_user = 100 km/h (paper, braking scenario; also used for the oscillation runs)."""
OSCILLATION_WINDOW_S = (130.0, 210.0)
"""The paper's plot and RMS window of the oscillatory runs [s]."""
BRAKING_START_S = paper.BRAKING_START_S
"""The leader's braking instant in :func:`paper_braking` [s] (a fact of the paper: :mod:`cacc_mpc.paper`)."""

_SCENARIO_FIELDS = {f.name for f in fields(Scenario)}


def _plant(plant: str | PlantConfig) -> PlantConfig:
    return plant_config(plant)


def _n_vehicles(n_vehicles: int, minimum: int = 2) -> int:
    """Cars in all, leader included."""
    return check_int("n_vehicles (cars in all, leader included)", n_vehicles, minimum)


def _scenario(
    name: str, leader: LeaderSpec, followers: list[VehicleSpec], defaults: dict[str, Any], overrides: dict[str, Any]
) -> Scenario:
    reject_unknown_keys(f"{name}()", overrides, (_SCENARIO_FIELDS - {"leader", "followers"}) | {"mu"})
    kwargs = {**defaults, **overrides}
    mu = kwargs.pop("mu", None)
    if mu is not None:  # a uniform road of this μ (the CLI's --mu)
        kwargs["road"] = RoadFriction(mu=check_mu("mu", mu))
    placed = _honest_gaps(leader, followers, _linked(kwargs))
    return Scenario(name=kwargs.pop("name", name), leader=leader, followers=placed, **kwargs)


def _linked(fields: dict[str, Any]) -> bool:
    """Whether the scenario fields leave V2V on (a wrong type: :class:`Scenario` names it)."""
    return bool(getattr(fields.get("channel"), "enabled", True))


def _honest_gaps(leader: LeaderSpec, followers: list[VehicleSpec], linked: bool) -> tuple[VehicleSpec, ...]:
    """``followers`` with each car that a builder placed at its law's connected equilibrium
    (:func:`equilibrium_gap_m`) moved to the equilibrium without credit where its predecessor
    declares no lag: the leader without ``LeaderSpec.lag_s``, a car on a plant other than the
    lag plant (:func:`cacc_mpc.scenario.declarations`), a car off the V2V link. A car placed
    closer than its law holds behind such a predecessor would start with a credit nothing
    earns (only the MPC's equilibrium depends on it; other laws are left as they are)."""
    out = []
    for i, f in enumerate(followers):
        if i == 0:
            declares = leader.connected and (leader.lag_s or 0.0) > 0.0
        else:
            ahead = followers[i - 1]
            declares = ahead.connected and isinstance(ahead.plant, LagPlantConfig)
        own = getattr(f.controller, "equilibrium_gap_m", None)
        takes = callable(own) and "predecessor_declares_lag" in inspect.signature(own).parameters
        if takes and not (declares and linked and f.connected):
            credited = equilibrium_gap_m(f.controller, f.initial_speed_mps, f.set_speed_mps)
            if f.initial_gap_m == credited:
                honest = equilibrium_gap_m(
                    f.controller,
                    f.initial_speed_mps,
                    f.set_speed_mps,
                    predecessor_declares_lag=False,
                    lag_s=f.plant.lag_s,
                )
                f = f.replace(initial_gap_m=honest)
        out.append(f)
    return tuple(out)


PLANT_LAG = "plant"
"""``leader_lag_s`` default of the factories whose leader is a car: its imposed profile passes
through the first-order lag of the followers' plant (:attr:`PlantConfig.lag_s`, 0.5 s on the
lag plant) and its messages declare that lag (:attr:`LeaderSpec.lag_s`)."""


def _leader_as_car(leader: LeaderSpec, plant: PlantConfig, leader_lag_s: Any) -> LeaderSpec:
    """``leader`` with the lag a factory's ``leader_lag_s`` asks for.

    A real leader is a car: its acceleration cannot step, its lower level follows a demand
    through a lag τ (Rajamani, *Vehicle Dynamics and Control*, 2nd ed., 2012, §5.3), and what
    it declares over V2V is that τ, which lets a follower credit the time its braking takes to
    build up. :data:`PLANT_LAG` (the default of every factory but the paper's two): the
    followers' plant lag. None (the paper's own runs: the paper imposes the leader's motion
    exactly): a lag-free leader that declares no lag (then no follower gets a credit behind
    it). A number: that lag [s].
    """
    if isinstance(leader_lag_s, str) and leader_lag_s == PLANT_LAG:
        return leader.replace(lag_s=plant.lag_s)
    if leader_lag_s is not None and (isinstance(leader_lag_s, bool) or not isinstance(leader_lag_s, int | float)):
        raise ConfigError(f"leader_lag_s must be None, {PLANT_LAG!r} or a lag in seconds, got {leader_lag_s!r}")
    try:
        return leader.replace(lag_s=leader_lag_s)
    except ConfigError as err:
        raise ConfigError(f"leader_lag_s={leader_lag_s!r}: {err}") from None


def _controller(controller: str | ControllerConfig, time_gap_s: float | None) -> ControllerConfig:
    if time_gap_s is not None:
        check_positive("time_gap_s", time_gap_s)
    return controller_config(controller, time_gap_s=time_gap_s)


PLACEMENT_STANDSTILL_GAP_M = 2.0
"""Standstill gap [m] the factories place the cars with when a controller config has none
(a user's law): the built-in laws' d_min, so that such a law starts from the same platoon.
It is a starting position only: the run records NaN for that setting
(:attr:`~cacc_mpc.result.Result.standstill_gap_m`), not this value."""


def equilibrium_gap_m(
    config: ControllerConfig,
    speed_mps: float,
    set_speed_mps: float | None = None,
    *,
    predecessor_declares_lag: bool = True,
    lag_s: float | None = None,
) -> float:
    """Steady-following bumper gap of a constant-time-gap law: d_min + h·v [m] (d_min =
    :data:`PLACEMENT_STANDSTILL_GAP_M` for a config without one), or the config's own
    ``equilibrium_gap_m(speed_mps)`` where it has one; one whose equilibrium depends on the
    driver's set speed (the IDM's: its method takes ``desired_speed_mps``) is given
    ``set_speed_mps``, one whose equilibrium depends on what the predecessor's V2V
    messages declare (the MPC's connected credit) is given ``predecessor_declares_lag``
    (False behind an imposed leader without ``LeaderSpec.lag_s``), and one whose equilibrium
    depends on its plant's lag (the MPC's, through its model) is given ``lag_s`` (None: its
    own default)."""
    own = getattr(config, "equilibrium_gap_m", None)
    if callable(own):  # a law that settles elsewhere than its policy says (the MPC's planning gap)
        parameters = inspect.signature(own).parameters
        keywords: dict[str, Any] = {}
        if set_speed_mps is not None and "desired_speed_mps" in parameters:
            keywords["desired_speed_mps"] = set_speed_mps
        if "predecessor_declares_lag" in parameters:
            keywords["predecessor_declares_lag"] = predecessor_declares_lag
        if lag_s is not None and "lag_s" in parameters:
            keywords["lag_s"] = lag_s
        return float(own(speed_mps, **keywords))
    h, standstill = spacing_policy(config)
    if math.isnan(standstill):
        standstill = PLACEMENT_STANDSTILL_GAP_M
    return float(standstill + h * speed_mps)


def paper_braking(
    mu: float = MU_DRY,
    controller: str | ControllerConfig = "acc",
    time_gap_s: float | None = None,
    *,
    plant: str | PlantConfig = "lag",
    leader_decel_mps2: float = 4.5,
    leader_lag_s: float | str | None = None,
    **scenario_fields: Any,
) -> Scenario:
    """The paper's approach and hard-braking run (section "Vehicle Approaching and Sudden
    Braking Manoeuvre").

    Leader at 90 km/h, Preceding and Ego (same controller) start 140 m behind each other at
    v_user = 100 km/h and approach; at t = 150 s the leader brakes to 30 km/h at
    ``leader_decel_mps2`` (the paper's 4.5 m/s²) and holds 30 km/h. Runs 200 s. Road μ =
    ``mu`` everywhere (0.8 dry, 0.5 wet). A leader deceleration beyond μg is rejected
    (the road cannot carry it); ``leader_decel_mps2=mu * GRAVITY_MPS2`` is full braking.
    """
    check_mu("mu", mu)
    check_positive("leader_decel_mps2", leader_decel_mps2)
    config = _controller(controller, time_gap_s)
    leader = LeaderSpec(
        PiecewiseSpeed(kmh_to_mps(90.0), (SpeedChange(BRAKING_START_S, kmh_to_mps(30.0), leader_decel_mps2),)),
        initial_position_m=2 * 140.0 + 2 * 4.1,
    )
    leader = _leader_as_car(leader, _plant(plant), leader_lag_s)
    followers = [
        VehicleSpec(config, 140.0, PAPER_SET_SPEED_MPS, PAPER_SET_SPEED_MPS, plant=_plant(plant)) for _ in range(2)
    ]
    return _scenario(
        "paper_braking",
        leader,
        followers,
        {"duration_s": 200.0, "road": RoadFriction(mu=mu), "description": f"approach and hard braking, mu={mu}"},
        scenario_fields,
    )


def paper_oscillation(
    period_s: float = 40.0,
    controller: str | ControllerConfig = "acc",
    time_gap_s: float | None = None,
    n_vehicles: int = 8,
    *,
    plant: str | PlantConfig = "lag",
    amplitude_mps: float = kmh_to_mps(4.0),
    last_plant: str | PlantConfig | None = None,
    leader_lag_s: float | str | None = None,
    **scenario_fields: Any,
) -> Scenario:
    """The paper's oscillatory runs ("Oscillatory 1": T = 40 s, "Oscillatory 2": T = 20 s).

    ``n_vehicles`` cars in all (the paper: 8), leader included. The followers start in
    steady following at their controller's equilibrium gap at 80 km/h; the leader holds
    80 km/h until t = 130 s, then drives v = 80 + 4·sin(2π(t − 130 s)/T) km/h, so that the
    paper's window [130, 210] s starts with the oscillation. Runs 300 s; μ = 0.8.
    ``last_plant``: the last car on this plant, the others on ``plant`` (the paper's pedal
    figures: the 8th car on the detailed plant with pedals, the rest on the lag plant).
    """
    check_positive("period_s", period_s)
    n_vehicles = _n_vehicles(n_vehicles)
    config = _controller(controller, time_gap_s)
    speed = kmh_to_mps(80.0)
    leader = LeaderSpec(SineSpeed(speed, amplitude_mps, period_s, OSCILLATION_WINDOW_S[0]))
    leader = _leader_as_car(leader, _plant(plant), leader_lag_s)
    gap = equilibrium_gap_m(config, speed, PAPER_SET_SPEED_MPS)
    plants = [_plant(plant)] * (n_vehicles - 2) + [_plant(plant if last_plant is None else last_plant)]
    followers = [VehicleSpec(config, gap, speed, PAPER_SET_SPEED_MPS, plant=p) for p in plants]
    return _scenario(
        "paper_oscillation",
        leader,
        followers,
        {"duration_s": 300.0, "road": RoadFriction(mu=MU_DRY), "description": f"oscillation T={period_s} s"},
        scenario_fields,
    )


def cut_in(
    controller: str | ControllerConfig = "acc",
    time_gap_s: float | None = None,
    *,
    cut_in_gap_m: float = 15.0,
    cut_in_speed_mps: float = kmh_to_mps(80.0),
    cut_in_time_s: float = 10.0,
    n_vehicles: int = 3,
    plant: str | PlantConfig = "lag",
    leader_lag_s: float | str | None = PLANT_LAG,
    **scenario_fields: Any,
) -> Scenario:
    """A slower car cuts in ``cut_in_gap_m`` ahead of the first follower.

    The followers drive at v_user = 100 km/h, the first in speed control with nothing ahead,
    the others in steady following. At ``cut_in_time_s`` the leader (the cutting-in car)
    appears in the lane at the bumper gap ``cut_in_gap_m`` driving ``cut_in_speed_mps``
    (80 km/h: closing at 20 km/h). The gap is absolute, so that every controller meets the
    same physical situation whatever its time gap (15 m is 17.6 m inside an h = 1.1 s ACC's
    desired distance at 100 km/h and 3.7 m inside an h = 0.6 s CACC's). Runs 90 s.
    """
    check_positive("cut_in_gap_m", cut_in_gap_m)
    check_positive("cut_in_time_s", cut_in_time_s)
    check_positive("cut_in_speed_mps", cut_in_speed_mps)
    n_vehicles = _n_vehicles(n_vehicles)
    config = _controller(controller, time_gap_s)
    v0 = PAPER_SET_SPEED_MPS
    # leader position at t = 0 such that its gap to follower 1 at the cut-in is cut_in_gap_m
    initial_gap = cut_in_gap_m + (v0 - cut_in_speed_mps) * cut_in_time_s
    leader = LeaderSpec(ConstantSpeed(cut_in_speed_mps), visible_from_s=cut_in_time_s)
    leader = _leader_as_car(leader, _plant(plant), leader_lag_s)
    followers = [VehicleSpec(config, initial_gap, v0, v0, plant=_plant(plant))]
    followers += [
        VehicleSpec(config, equilibrium_gap_m(config, v0, v0), v0, v0, plant=_plant(plant))
        for _ in range(n_vehicles - 2)
    ]
    return _scenario(
        "cut_in", leader, followers, {"duration_s": 90.0, "description": f"cut-in at {cut_in_gap_m} m"}, scenario_fields
    )


def stop_and_go(
    controller: str | ControllerConfig = "acc",
    time_gap_s: float | None = None,
    *,
    n_vehicles: int = 5,
    plant: str | PlantConfig = "lag",
    cycles: int = 1,
    leader_lag_s: float | str | None = PLANT_LAG,
    **scenario_fields: Any,
) -> Scenario:
    """Urban stop and go: the leader drives 50 km/h, brakes at 2 m/s² to a stop at t = 20 s,
    stands still, pulls away at 1.5 m/s² at t = 50 s back to 50 km/h. Followers start in
    steady following; v_user = 60 km/h. Runs 120 s per cycle; ``cycles`` repeats the cycle
    (30 cycles: an hour of stop and go)."""
    n_vehicles = _n_vehicles(n_vehicles)
    cycles = check_int("cycles", cycles, 1)
    config = _controller(controller, time_gap_s)
    v0 = kmh_to_mps(50.0)
    changes = []
    for k in range(cycles):
        changes += [SpeedChange(20.0 + 120.0 * k, 0.0, 2.0), SpeedChange(50.0 + 120.0 * k, v0, 1.5)]
    leader = _leader_as_car(LeaderSpec(PiecewiseSpeed(v0, tuple(changes))), _plant(plant), leader_lag_s)
    gap = equilibrium_gap_m(config, v0, kmh_to_mps(60.0))
    followers = [VehicleSpec(config, gap, v0, kmh_to_mps(60.0), plant=_plant(plant)) for _ in range(n_vehicles - 1)]
    return _scenario(
        "stop_and_go",
        leader,
        followers,
        {"duration_s": 120.0 * cycles, "description": f"stop and go, {cycles} cycle(s)"},
        scenario_fields,
    )


def wet_patch(
    controller: str | ControllerConfig = "acc",
    time_gap_s: float | None = None,
    *,
    patch_mu: float = 0.3,
    patch_start_m: float = 1500.0,
    patch_length_m: float = 600.0,
    n_vehicles: int = 3,
    plant: str | PlantConfig = "lag",
    leader_lag_s: float | str | None = PLANT_LAG,
    **scenario_fields: Any,
) -> Scenario:
    """μ drops to ``patch_mu`` on a road section while the leader brakes.

    Steady following at 90 km/h on dry road (μ = 0.8); the leader reaches the patch at
    t = 60 s and brakes there from 90 to 40 km/h at 0.9·μ_patch·g (what its tyres allow).
    Runs 120 s.
    """
    check_mu("patch_mu", patch_mu)
    if "mu" in scenario_fields:
        raise ConfigError(
            f"wet_patch() takes patch_mu (the patch) and road=RoadFriction(...) (the whole road), not mu="
            f"{scenario_fields['mu']!r}, which would replace the road and drop the patch"
        )
    check_finite("patch_start_m", patch_start_m)
    check_positive("patch_length_m", patch_length_m)
    n_vehicles = _n_vehicles(n_vehicles)
    config = _controller(controller, time_gap_s)
    v0 = kmh_to_mps(90.0)
    brake_time_s = 60.0
    leader = LeaderSpec(
        PiecewiseSpeed(v0, (SpeedChange(brake_time_s, kmh_to_mps(40.0), 0.9 * patch_mu * 9.81),)),
        initial_position_m=patch_start_m - v0 * brake_time_s,
    )
    leader = _leader_as_car(leader, _plant(plant), leader_lag_s)
    gap = equilibrium_gap_m(config, v0, PAPER_SET_SPEED_MPS)
    followers = [VehicleSpec(config, gap, v0, PAPER_SET_SPEED_MPS, plant=_plant(plant)) for _ in range(n_vehicles - 1)]
    road = RoadFriction(mu=MU_DRY, patches=(FrictionPatch(patch_start_m, patch_start_m + patch_length_m, patch_mu),))
    return _scenario(
        "wet_patch",
        leader,
        followers,
        {"duration_s": 120.0, "road": road, "description": f"wet patch mu={patch_mu}"},
        scenario_fields,
    )


STANDSTILL_BRAKING_START_S = 60.0
"""The leader's braking instant in :func:`braking_to_standstill` [s]."""
STANDSTILL_SETTLE_S = 30.0
"""Time :func:`braking_to_standstill` runs on after the leader has stopped [s]."""


def braking_to_standstill(
    controller: str | ControllerConfig = "acc",
    time_gap_s: float | None = None,
    n_vehicles: int = 8,
    *,
    mu: float = MU_DRY,
    decel_fraction: float = 1.0,
    initial_speed_kmh: float = 90.0,
    plant: str | PlantConfig = "lag",
    leader_lag_s: float | str | None = PLANT_LAG,
    **scenario_fields: Any,
) -> Scenario:
    """The leader brakes from ``initial_speed_kmh`` to a standstill at ``decel_fraction``·μ·g
    and stays stopped: the emergency stop the paper's braking (which ends at 30 km/h) does not
    test, and the case a controller that is "safe" must survive for every follower.

    ``n_vehicles`` cars in all, leader included, on a uniform road of friction ``mu``. The
    followers start in steady following at their controller's equilibrium gap at the initial
    speed, with v_user 10 km/h above it (the paper's 90 → 100 km/h). The leader holds its
    speed until :data:`STANDSTILL_BRAKING_START_S` (60 s: any start-up transient of the
    controllers and the channel has died out), then brakes at a = ``decel_fraction``·μ·g
    (``decel_fraction`` in (0, 1]: a tyre cannot carry more than μg) for v₀/a seconds, a
    stopping distance of v₀²/(2a), and stands still. As a car (the default ``leader_lag_s``)
    its deceleration builds up through τ: it stops v₀·τ further (12.5 m from 90 km/h at
    τ = 0.5 s) and creeps the last centimetres per second to a standstill over a few τ. The
    run ends :data:`STANDSTILL_SETTLE_S` after the profile's stop, so every follower has
    settled at its standstill gap (or collided).
    """
    check_mu("mu", mu)
    fraction = check_range(
        "decel_fraction (of the grip limit mu*g)", decel_fraction, 0.0, 1.0, low_open=True,
        reason="a tyre cannot brake harder than mu*g",
    )  # fmt: skip
    v0 = kmh_to_mps(check_positive("initial_speed_kmh", initial_speed_kmh))
    n_vehicles = _n_vehicles(n_vehicles)
    config = _controller(controller, time_gap_s)
    decel = fraction * mu * GRAVITY_MPS2
    stop_s = STANDSTILL_BRAKING_START_S + v0 / decel
    leader = LeaderSpec(PiecewiseSpeed(v0, (SpeedChange(STANDSTILL_BRAKING_START_S, 0.0, decel),)))
    leader = _leader_as_car(leader, _plant(plant), leader_lag_s)
    set_speed = v0 + kmh_to_mps(10.0)
    gap = equilibrium_gap_m(config, v0, set_speed)
    followers = [VehicleSpec(config, gap, v0, set_speed, plant=_plant(plant)) for _ in range(n_vehicles - 1)]
    return _scenario(
        "braking_to_standstill",
        leader,
        followers,
        {
            "duration_s": float(math.ceil(stop_s + STANDSTILL_SETTLE_S)),
            "road": RoadFriction(mu=mu),
            "description": f"braking to a standstill from {initial_speed_kmh:g} km/h at {fraction:g}*mu*g, mu={mu}",
        },
        scenario_fields,
    )


TRAFFIC_SPEED_MPS = kmh_to_mps(90.0)
"""Speed of the platoon in the traffic scenarios [m/s] (the paper's leader speed)."""


def cut_out(
    controller: str | ControllerConfig = "acc",
    time_gap_s: float | None = None,
    *,
    revealed_gap_m: float = 80.0,
    revealed_speed_mps: float = 0.0,
    revealed_connected: bool = False,
    cut_out_time_s: float = 10.0,
    speed_mps: float = TRAFFIC_SPEED_MPS,
    n_vehicles: int = 4,
    plant: str | PlantConfig = "lag",
    leader_lag_s: float | str | None = PLANT_LAG,
    **scenario_fields: Any,
) -> Scenario:
    """The car ahead changes lanes and reveals a stopped (or slower) car.

    Vehicle 1 is a car without ACC or V2V driving at ``speed_mps`` on cruise control
    (:class:`~cacc_mpc.controllers.cruise.CruiseConfig`, exactly constant speed); the
    followers (vehicles 2 …, ``controller``) drive behind it in steady following at the same
    speed (v_user 100 km/h). At ``cut_out_time_s`` vehicle 1 leaves the lane, and the first
    follower's radar target becomes the leader, a car at ``revealed_speed_mps`` (0: stopped)
    at the bumper gap ``revealed_gap_m`` — placed at t = 0 so that, the first follower
    keeping its law's gap behind vehicle 1 until then (d₀ + h·v; the MPC's without a connected
    credit, vehicle 1 has no V2V), the gap at that instant is
    exactly this (the test protocol of Euro NCAP's AEB car-to-car "cut-out"; the transitional
    logic and the Fancher parabola of the paper's ACC are made for such a target). A
    connected law that opens its gap behind a car without V2V (the CACC's and Ploeg's
    radar-only gap) meets the revealed car that much farther away. The revealed car has no
    V2V (``revealed_connected``: a parked or unequipped car, as Euro NCAP's target), so no
    follower hears of it before its radar sees it. Runs 30 s after the cut-out.
    """
    check_range("revealed_speed_mps", revealed_speed_mps, 0.0, None)
    check_positive("speed_mps", speed_mps)
    check_positive("cut_out_time_s", cut_out_time_s)
    check_positive("revealed_gap_m", revealed_gap_m)
    if revealed_speed_mps >= speed_mps:
        raise ConfigError(f"revealed_speed_mps must be below speed_mps={speed_mps!r}, got {revealed_speed_mps!r}")
    n_vehicles = _n_vehicles(n_vehicles, 3)
    config = _controller(controller, time_gap_s)
    v, lead_len = speed_mps, VEHICLE_LENGTH_M
    follow_gap = equilibrium_gap_m(config, v, PAPER_SET_SPEED_MPS)
    # the first follower follows a car without V2V: the gap it keeps without a connected credit
    first_gap = equilibrium_gap_m(
        config, v, PAPER_SET_SPEED_MPS, predecessor_declares_lag=False, lag_s=_plant(plant).lag_s
    )
    free = revealed_gap_m - first_gap - lead_len  # the cut-out car's own gap to the revealed car then
    if free <= 0.0:
        raise ConfigError(
            f"revealed_gap_m={revealed_gap_m!r} must exceed the gap the first follower keeps to the car that leaves "
            f"plus that car's length ({first_gap:.2f} + {lead_len} m), or the leaving car would hit the revealed one"
        )
    leader = LeaderSpec(
        ConstantSpeed(revealed_speed_mps), connected=check_bool("revealed_connected", revealed_connected)
    )
    leader = _leader_as_car(leader, _plant(plant), leader_lag_s)
    leaving = VehicleSpec(
        CruiseConfig(), free + (v - revealed_speed_mps) * cut_out_time_s, v, v, plant=_plant(plant),
        in_lane_until_s=cut_out_time_s, connected=False,
    )  # fmt: skip
    followers = [leaving] + [
        VehicleSpec(config, gap, v, PAPER_SET_SPEED_MPS, plant=_plant(plant))
        for gap in [first_gap] + [follow_gap] * (n_vehicles - 3)
    ]
    return _scenario(
        "cut_out",
        leader,
        followers,
        {
            "duration_s": cut_out_time_s + 30.0,
            "description": f"cut-out revealing a car at {revealed_speed_mps:g} m/s {revealed_gap_m:g} m ahead",
        },
        scenario_fields,
    )


def merge(
    controller: str | ControllerConfig = "acc",
    time_gap_s: float | None = None,
    *,
    n_vehicles: int = 5,
    merge_ahead_of: int = 2,
    merge_time_s: float = 10.0,
    merge_gap_m: float | None = None,
    merge_speed_mps: float | None = None,
    merger: str | ControllerConfig | None = None,
    speed_mps: float = TRAFFIC_SPEED_MPS,
    plant: str | PlantConfig = "lag",
    leader_lag_s: float | str | None = PLANT_LAG,
    **scenario_fields: Any,
) -> Scenario:
    """A car from an on-ramp enters the lane between two members of the platoon.

    The platoon (leader at ``speed_mps``, followers ``controller`` in steady following,
    v_user 100 km/h) drives at a constant speed. The merging car is the last vehicle: it
    drives in the ramp lane at ``merge_speed_mps`` (default the platoon's speed; faster or
    slower, it starts where that brings it to its place) with nothing ahead and enters the
    lane at ``merge_time_s`` in front of member ``merge_ahead_of``, with the bumper gap
    ``merge_gap_m`` to the member ahead of that one (default: in the middle of the gap,
    (d − L)/2 with d the gap member ``merge_ahead_of`` keeps: the MPC's
    first member keeps its uncredited gap behind the lag-free leader). Member ``merge_ahead_of`` then has d − L −
    ``merge_gap_m`` and opens its gap. The merger is by
    default a car on cruise control without V2V (``merger``: any controller, connected if
    it is not the cruise control); its set speed is the ramp speed, which it holds with
    nothing ahead and does not exceed after it has merged. ``n_vehicles`` counts every car,
    the leader and the merger included.
    """
    n_vehicles = _n_vehicles(n_vehicles, 3)
    config = _controller(controller, time_gap_s)
    m = check_int("merge_ahead_of (the vehicle the merger enters in front of)", merge_ahead_of, 1)
    if m > n_vehicles - 2:
        raise ConfigError(
            f"merge_ahead_of must be a member with a member behind it, 1 … {n_vehicles - 2} of {n_vehicles} cars "
            f"(the merger included), got {merge_ahead_of!r}"
        )
    v = check_positive("speed_mps", speed_mps)
    t_merge = check_positive("merge_time_s", merge_time_s)
    v_ramp = v if merge_speed_mps is None else check_positive("merge_speed_mps", merge_speed_mps)
    merger_config = CruiseConfig() if merger is None else controller_config(merger)
    is_cruise = isinstance(merger_config, CruiseConfig)
    if is_cruise and v_ramp > v:
        raise ConfigError(
            f"merge_speed_mps={merge_speed_mps!r} above the platoon's {v:g} m/s with a merger on cruise control (it "
            "sees nothing ahead) would drive into the car it merges behind; give merger= a following law"
        )
    leader = _leader_as_car(LeaderSpec(ConstantSpeed(v)), _plant(plant), leader_lag_s)
    policy_gap = equilibrium_gap_m(config, v, PAPER_SET_SPEED_MPS)
    members = [
        VehicleSpec(config, policy_gap, v, PAPER_SET_SPEED_MPS, plant=_plant(plant)) for _ in range(n_vehicles - 2)
    ]
    members = list(_honest_gaps(leader, members, _linked(scenario_fields)))  # where each member really settles
    gaps = [f.initial_gap_m for f in members]
    gap = gaps[m - 1]  # the gap the merger enters: member m's, behind member m - 1
    length = VEHICLE_LENGTH_M
    if gap <= length:
        raise ConfigError(
            f"the platoon's gap {gap:.2f} m at {v:g} m/s is shorter than a car ({length} m): no car can merge into it"
        )
    front_gap = (gap - length) / 2.0 if merge_gap_m is None else check_positive("merge_gap_m", merge_gap_m)
    rear_gap = gap - length - front_gap
    if rear_gap <= 0.0:
        raise ConfigError(
            f"merge_gap_m={merge_gap_m!r} leaves no room behind the merging car in the platoon's gap of {gap:.2f} m "
            f"(a car is {length} m): it must be below {gap - length:.2f} m"
        )
    # the merger is the last row, in the ramp lane until it merges: its gap to the last member at
    # t = 0 is what puts it front_gap behind member m - 1 at the merge, the platoon at v, it at v_ramp
    # (row k >= 1 at x_0 - Σ_{j ≤ k} (L + d_j)); ahead of, beside or behind the last member then
    front_of_it = sum(length + d for d in gaps[: m - 1])  # member m - 1's distance behind the leader
    last = sum(length + d for d in gaps)
    start_gap = front_of_it - last + front_gap - (v - v_ramp) * t_merge  # x_last - L - x_merger at t = 0
    # the merger holds the ramp speed with nothing ahead: its set speed is that speed
    merging = VehicleSpec(
        merger_config, start_gap, v_ramp, v_ramp, plant=_plant(plant), in_lane_from_s=t_merge,
        connected=not is_cruise,
    )  # fmt: skip
    followers = [*members, merging]
    return _scenario(
        "merge",
        leader,
        followers,
        {"duration_s": t_merge + 60.0, "description": f"merge ahead of vehicle {m} at {front_gap:.1f} m"},
        scenario_fields,
    )


def join_tail(
    controller: str | ControllerConfig = "acc",
    time_gap_s: float | None = None,
    *,
    n_vehicles: int = 4,
    join_time_s: float = 10.0,
    join_gap_m: float = 60.0,
    join_speed_mps: float = PAPER_SET_SPEED_MPS,
    speed_mps: float = TRAFFIC_SPEED_MPS,
    plant: str | PlantConfig = "lag",
    leader_lag_s: float | str | None = PLANT_LAG,
    **scenario_fields: Any,
) -> Scenario:
    """A connected car changes into the lane behind the platoon's last car and closes up.

    The platoon (leader at ``speed_mps``, followers ``controller`` in steady following)
    drives at a constant speed; the joining car (the last vehicle, ``controller`` too,
    connected) drives in the next lane at ``join_speed_mps`` (its set speed, 100 km/h) and
    enters the lane at ``join_time_s`` at the bumper gap ``join_gap_m`` behind the last
    car; it then closes to its spacing policy, never below its standstill gap.
    """
    n_vehicles = _n_vehicles(n_vehicles, 3)
    config = _controller(controller, time_gap_s)
    v = check_positive("speed_mps", speed_mps)
    v_join = check_positive("join_speed_mps", join_speed_mps)
    t_join = check_positive("join_time_s", join_time_s)
    check_positive("join_gap_m", join_gap_m)
    gap = equilibrium_gap_m(config, v, PAPER_SET_SPEED_MPS)
    start = join_gap_m + (v_join - v) * t_join
    if start <= 0.0:
        raise ConfigError(
            f"join_speed_mps={join_speed_mps!r} below the platoon's {v:g} m/s over join_time_s={join_time_s!r} puts "
            "the joining car ahead of the last car at t = 0; join earlier or faster"
        )
    members = [VehicleSpec(config, gap, v, PAPER_SET_SPEED_MPS, plant=_plant(plant)) for _ in range(n_vehicles - 2)]
    joining = VehicleSpec(config, start, v_join, v_join, plant=_plant(plant), in_lane_from_s=t_join)
    return _scenario(
        "join_tail",
        _leader_as_car(LeaderSpec(ConstantSpeed(v)), _plant(plant), leader_lag_s),
        [*members, joining],
        {"duration_s": t_join + 60.0, "description": f"a car joins {join_gap_m:g} m behind the tail"},
        scenario_fields,
    )


def leave_middle(
    controller: str | ControllerConfig = "acc",
    time_gap_s: float | None = None,
    *,
    n_vehicles: int = 5,
    leaving_vehicle: int = 2,
    leave_time_s: float = 10.0,
    speed_mps: float = TRAFFIC_SPEED_MPS,
    plant: str | PlantConfig = "lag",
    leader_lag_s: float | str | None = PLANT_LAG,
    **scenario_fields: Any,
) -> Scenario:
    """A member of the platoon changes lanes; its follower closes up.

    The platoon (leader at ``speed_mps``, followers ``controller`` in steady following at
    gap d, v_user 100 km/h) drives at a constant speed. At ``leave_time_s`` vehicle
    ``leaving_vehicle`` leaves the lane (it stays in the radio network and drives on in the
    next lane); the vehicle behind it then has the car two ahead as its target, at the gap
    2d + L, and its V2V partner changes with its radar target.
    """
    n_vehicles = _n_vehicles(n_vehicles, 3)
    config = _controller(controller, time_gap_s)
    m = check_int("leaving_vehicle", leaving_vehicle, 1)
    if m > n_vehicles - 2:
        raise ConfigError(
            f"leaving_vehicle must be a follower with a car behind it, 1 … {n_vehicles - 2}, got {leaving_vehicle!r}"
        )
    v = check_positive("speed_mps", speed_mps)
    t_leave = check_positive("leave_time_s", leave_time_s)
    gap = equilibrium_gap_m(config, v, PAPER_SET_SPEED_MPS)
    followers = [VehicleSpec(config, gap, v, PAPER_SET_SPEED_MPS, plant=_plant(plant)) for _ in range(n_vehicles - 1)]
    followers[m - 1] = VehicleSpec(config, gap, v, PAPER_SET_SPEED_MPS, plant=_plant(plant), in_lane_until_s=t_leave)
    return _scenario(
        "leave_middle",
        _leader_as_car(LeaderSpec(ConstantSpeed(v)), _plant(plant), leader_lag_s),
        followers,
        {"duration_s": t_leave + 60.0, "description": f"vehicle {m} leaves the lane at {t_leave:g} s"},
        scenario_fields,
    )


HUMAN_DRIVER = "idm"
"""The registered human-driver model :func:`mixed_platoon` puts in by default."""


def mixed_platoon(
    controller: str | ControllerConfig = "cacc",
    time_gap_s: float | None = None,
    *,
    controllers: tuple[str | ControllerConfig, ...] | None = None,
    connected: tuple[bool, ...] | None = None,
    lags_s: tuple[float, ...] | None = None,
    plants: tuple[str | PlantConfig, ...] | None = None,
    plant: str | PlantConfig = "lag",
    speed_mps: float = TRAFFIC_SPEED_MPS,
    braking_mps2: float = 3.0,
    braking_to_mps: float = kmh_to_mps(50.0),
    leader_lag_s: float | str | None = PLANT_LAG,
    **scenario_fields: Any,
) -> Scenario:
    """A platoon of different cars: per-car controller, plant, lag and V2V.

    ``controllers`` (one per follower; default ``controller``, a human driver
    (:data:`HUMAN_DRIVER`), ``controller``, ``controller``), ``connected`` (default: every car
    but the human drivers, which have no V2V), ``lags_s`` (a lag plant per car with this lag)
    or ``plants`` (a plant per car; default ``plant`` for every car). The leader drives
    ``speed_mps`` (90 km/h), brakes at ``braking_mps2`` to ``braking_to_mps`` at t = 20 s and
    drives on; every car starts in steady following at its own law's gap (v_user 100 km/h). Runs 80 s. A connected car
    behind one without V2V gets no message from the car it follows (:mod:`cacc_mpc.lane`):
    a connected law then runs on its radar-only fallback.
    """
    base = _controller(controller, time_gap_s)
    names: list[str | ControllerConfig] = [base, HUMAN_DRIVER, base, base] if controllers is None else list(controllers)
    if not names:
        raise ConfigError("controllers must name at least one follower, got none")
    configs = [controller_config(c) for c in names]
    n = len(configs)
    for name, value in (("connected", connected), ("lags_s", lags_s), ("plants", plants)):
        if value is not None and len(value) != n:
            raise ConfigError(f"{name} must give one value per follower ({n}), got {len(value)}: {value!r}")
    if lags_s is not None and plants is not None:
        raise ConfigError("give lags_s or plants, not both")
    if connected is None:
        connected = tuple(c.name != HUMAN_DRIVER for c in configs)
    plant_list: list[PlantConfig]
    if lags_s is not None:
        plant_list = [LagPlantConfig(lag_s=check_positive(f"lags_s[{k}]", lag)) for k, lag in enumerate(lags_s)]
    else:
        plant_list = [_plant(p) for p in (plants or (plant,) * n)]
    v = check_positive("speed_mps", speed_mps)
    check_positive("braking_mps2", braking_mps2)
    check_range("braking_to_mps", braking_to_mps, 0.0, v, high_open=True)
    followers = [
        VehicleSpec(
            c, equilibrium_gap_m(c, v, PAPER_SET_SPEED_MPS), v, PAPER_SET_SPEED_MPS, plant=p, connected=bool(on)
        )
        for c, p, on in zip(configs, plant_list, connected, strict=True)
    ]
    leader = LeaderSpec(PiecewiseSpeed(v, (SpeedChange(20.0, braking_to_mps, braking_mps2),)))
    leader = _leader_as_car(leader, plant_list[0], leader_lag_s)
    return _scenario(
        "mixed_platoon",
        leader,
        followers,
        {"duration_s": 80.0, "description": "mixed platoon: " + ", ".join(c.name for c in configs)},
        scenario_fields,
    )


SCENARIOS: dict[str, Callable[..., Scenario]] = {
    "paper_braking": paper_braking,
    "paper_oscillation": paper_oscillation,
    "cut_in": cut_in,
    "stop_and_go": stop_and_go,
    "wet_patch": wet_patch,
    "braking_to_standstill": braking_to_standstill,
    "cut_out": cut_out,
    "merge": merge,
    "join_tail": join_tail,
    "leave_middle": leave_middle,
    "mixed_platoon": mixed_platoon,
}
"""Factories by name (the CLI's SCENARIO argument)."""


def make_scenario(name: str, **kwargs: Any) -> Scenario:
    """The scenario of factory ``name`` with ``kwargs`` passed on."""
    if name not in SCENARIOS:
        raise ConfigError(f"scenario must be one of {sorted(SCENARIOS)}, got {name!r}" + did_you_mean(name, SCENARIOS))
    return SCENARIOS[name](**kwargs)
