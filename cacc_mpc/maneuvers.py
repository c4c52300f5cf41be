"""Regression manoeuvres of production adaptive cruise control, run by every registered law.

Production ACCs are regression-tested on a fixed set of longitudinal manoeuvres: approach a
stopped car, follow a car that brakes to a stop, a slower car cutting in, a lead seen late,
creeping and resuming in a queue, and an invalid set speed (the openpilot project's
longitudinal manoeuvre tests, ``selfdrive/test/longitudinal_maneuvers/test_longitudinal.py``,
are a public example, and the source of the speeds, gaps and decelerations below). Here each
manoeuvre is a :class:`Maneuver`: a function ``controller config -> Scenario`` (one follower,
the ego, behind an imposed leader on a dry road, μ = 0.8) and the pass criteria that apply to
it; :data:`MANEUVERS` holds them and :func:`run_maneuver` runs one (controller, manoeuvre)
and returns a :class:`ManeuverRecord` of the measures and of each criterion's verdict.

Pass criteria (the same numbers for every law; a law that fails one as printed fails it):

- ``no_collision``: the ego never touches the lead (the harness records a collision when a
  bumper gap reaches 0; openpilot counts a gap below 0.4 m as a crash, we count contact).
- ``steady_gap``: where the manoeuvre ends in a steady state (the lead at a constant speed
  v_end, or stopped), the run goes on for :data:`SETTLE_S` after its last event (the lead's
  last speed change or its appearance; for the approach of a stopped car the instant a
  uniform braking over the whole gap, 2·gap/v, would stop the ego), and the ego's mean bumper
  gap over the last :data:`SETTLE_WINDOW_S` of the run lies within
  :data:`STEADY_GAP_TOLERANCE` (10 %) of the law's own spacing policy at v_end and the ego's
  set speed, :func:`cacc_mpc.scenarios.equilibrium_gap_m` (d₀ + h·v, or the law's
  ``equilibrium_gap_m`` where it settles elsewhere by design: the MPC's planning gap, the
  IDM's homogeneous-flow gap).
- ``drives_off`` (resume from a stop): the ego's speed exceeds :data:`DRIVE_OFF_SPEED_MPS`
  within :data:`DRIVE_OFF_DELAY_S` of the lead's drive-off.
- ``rejected_before_run`` (a set speed of NaN or inf): building the scenario raises a
  :class:`~cacc_mpc.errors.ConfigError` that names the field and the value, before any
  step runs.

Reported, not pass/fail: the smallest gap, the steady gap's error in percent, the 95th
percentile of the ego's |jerk| over the whole run (forward differences at the plant step,
:func:`cacc_mpc.metrics.jerk_mps3`) and its peak deceleration.

The suite's controllers are every registered controller at its default settings
(:func:`suite_controllers`), except those whose config class says ``follows_target =
False`` (a cruise control that does not see the car ahead has nothing to follow in these
manoeuvres; :func:`skipped_controllers` lists them). A newly registered law is picked up
without editing a list.

Where our manoeuvres differ from openpilot's: a leader here is a physical car whose imposed
motion the road must carry (|a| ≤ μg, :class:`~cacc_mpc.scenario.Scenario`), so "approach a
stopped car" has the lead standing from t = 0 (openpilot's lead drops from 30 m/s to 0 within
1 s); "steady following" starts at the law's own equilibrium gap rather than at 35 m; the
cut-in and the late lead use ``LeaderSpec.visible_from_s`` (no radar echo, no V2V before it).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .constants import GRAVITY_MPS2
from .controllers.base import ControllerConfig, Mode, available_controllers, controller_config
from .errors import ConfigError
from .leader import ConstantSpeed, LeaderProfile, PiecewiseSpeed, SpeedChange
from .metrics import jerk_mps3
from .road import MU_DRY, RoadFriction
from .scenario import LeaderSpec, Scenario, VehicleSpec
from .scenarios import equilibrium_gap_m
from .simulation import simulate

STEADY_GAP_TOLERANCE = 0.10
"""Largest |gap − policy gap| / policy gap at the end of a manoeuvre with a steady state."""
SETTLE_WINDOW_S = 2.0
"""The steady gap is the mean gap over the last this many seconds of the run [s]."""
DRIVE_OFF_SPEED_MPS = 0.1
"""Speed above which the ego counts as moving [m/s] (ours: 0.36 km/h; before the lead drives
off the laws stand still, the MPC but for a drift below 0.04 m/s)."""
DRIVE_OFF_DELAY_S = 2.0
"""Time the ego may take to move after the lead drives off [s] (ours: the 0.5 s lag of the
plant plus about a driver's 1.5 s start-up reaction at a green light)."""
ROAD_LIMIT_DECEL_MPS2 = MU_DRY * GRAVITY_MPS2
"""Full braking on the dry road, μg = 0.8 · 9.81 = 7.848 m/s²."""
LEAD_BRAKE_START_S = 5.0
"""When the lead of the braking manoeuvres starts to brake [s]."""
CUT_IN_TIME_S = 2.0
"""When the cutting-in (or late-seen) lead appears in the lane [s]."""
CREEP_SPEED_MPS = 0.5
"""The creeping lead's speed [m/s]."""
CREEP_START_S = 2.0
"""When the creeping lead starts to move [s]."""
RESUME_TIME_S = 5.0
"""When the lead of the resume manoeuvre drives off [s]."""
RESUME_ACCEL_MPS2 = 1.5
"""The lead's drive-off acceleration [m/s²] (as in :func:`cacc_mpc.scenarios.stop_and_go`)."""
RESUME_SPEED_MPS = 10.0
"""The speed the lead drives off to [m/s]."""
SETTLE_S = 30.0
"""How long a run goes on after its last event (:attr:`Maneuver.last_event_s`), the time the
ego has to settle [s]: three time constants of the CTG law, whose gap error decays as
e^(−λt) with λ = 0.1 1/s, so that a law of that speed is left with e^(−3) = 5 % of its error."""

CRITERIA: dict[str, str] = {
    "no_collision": "no collision: the bumper gap to the lead stays above 0",
    "steady_gap": (
        f"steady gap: {SETTLE_S:g} s after the manoeuvre's last event, the mean gap over the last "
        f"{SETTLE_WINDOW_S:g} s within {STEADY_GAP_TOLERANCE:.0%} of the law's spacing policy at the lead's final speed"
    ),
    "drives_off": (
        f"drives off: the ego's speed above {DRIVE_OFF_SPEED_MPS:g} m/s within {DRIVE_OFF_DELAY_S:g} s "
        "of the lead's drive-off"
    ),
    "rejected_before_run": (
        "rejected before the run: building the scenario raises a ConfigError naming the field and the value"
    ),
}
"""Criterion name → the statement it checks."""


@dataclass(frozen=True)
class Maneuver:
    """One regression manoeuvre: its scenario for a controller config and its criteria."""

    name: str
    title: str
    """What happens, in a line."""
    build: Callable[[ControllerConfig], Scenario]
    criteria: tuple[str, ...]
    """Names of :data:`CRITERIA` that apply."""
    last_event_s: float = 0.0
    """The manoeuvre's last event [s]: the run lasts until :data:`SETTLE_S` after it."""
    final_lead_speed_mps: float | None = None
    """The lead's constant speed at the end (the steady state the gap is checked in)."""
    drive_off_s: float | None = None
    """When the lead drives off (``drives_off``) [s]."""
    invalid_field: str | None = None
    """For ``rejected_before_run``: the field the error must name."""
    invalid_value: float | None = None
    """For ``rejected_before_run``: the value the error must name."""


def _run(
    config: ControllerConfig,
    name: str,
    leader: LeaderProfile,
    gap_m: float,
    speed_mps: float,
    set_speed_mps: float,
    duration_s: float,
    visible_from_s: float = 0.0,
) -> Scenario:
    """One ego ``gap_m`` behind an imposed leader on a dry road (μ = 0.8), V2V as default."""
    ego = VehicleSpec(config, gap_m, speed_mps, set_speed_mps)
    return Scenario(
        name=name,
        leader=LeaderSpec(leader, visible_from_s=visible_from_s),
        followers=(ego,),
        duration_s=duration_s,
        road=RoadFriction(mu=MU_DRY),
        description=name,
    )


def approach_stopped(speed_mps: float, gap_m: float) -> Maneuver:
    """The ego cruises at ``speed_mps`` (its set speed) towards a car standing ``gap_m``
    ahead. Braking at constant a from the first instant stops it at the standstill gap d₀
    with a = v²/(2(gap − d₀)): 25²/(2·118) = 2.65 m/s² for 25 m/s at 120 m."""
    name = f"approach_stopped_{speed_mps:g}mps_{gap_m:g}m"
    event = 2.0 * gap_m / speed_mps  # a uniform braking over the whole gap stops the ego then
    duration = event + SETTLE_S

    def build(config: ControllerConfig) -> Scenario:
        return _run(config, name, ConstantSpeed(0.0), gap_m, speed_mps, speed_mps, duration)

    return Maneuver(
        name,
        f"approach a stopped car at {speed_mps:g} m/s from {gap_m:g} m",
        build,
        ("no_collision", "steady_gap"),
        last_event_s=event,
        final_lead_speed_mps=0.0,
    )


def lead_brakes_to_stop(decel_mps2: float, speed_mps: float = 20.0, label: str | None = None) -> Maneuver:
    """Steady following at ``speed_mps`` at the law's equilibrium gap (set speed 5 m/s
    above); at :data:`LEAD_BRAKE_START_S` the lead brakes at ``decel_mps2`` to a stop and
    stands. The lead stops after v/a s and v²/(2a) m: 20 m and 200 m at 1 m/s² from 20 m/s,
    10 s and 100 m at 2 m/s², 2.55 s and 25.5 m at the road limit."""
    label = label or f"{decel_mps2:g}mps2"
    name = f"lead_brakes_{label}"
    stop_s = LEAD_BRAKE_START_S + speed_mps / decel_mps2
    duration = stop_s + SETTLE_S

    def build(config: ControllerConfig) -> Scenario:
        lead = PiecewiseSpeed(speed_mps, (SpeedChange(LEAD_BRAKE_START_S, 0.0, decel_mps2),))
        # the imposed lead of _run declares no lag: the MPC follows it without connected credit
        gap = equilibrium_gap_m(config, speed_mps, speed_mps + 5.0, predecessor_declares_lag=False)
        return _run(config, name, lead, gap, speed_mps, speed_mps + 5.0, duration)

    how = "at the road limit μg = " if label == "road_limit" else "at "
    return Maneuver(
        name,
        f"follow at {speed_mps:g} m/s, the lead brakes to a stop {how}{decel_mps2:.4g} m/s²",
        build,
        ("no_collision", "steady_gap"),
        last_event_s=stop_s,
        final_lead_speed_mps=0.0,
    )


def lead_appears(kind: str, gap_m: float, speed_mps: float, slower_by_mps: float, title: str) -> Maneuver:
    """The ego cruises at ``speed_mps`` (its set speed) with its lane empty; at
    :data:`CUT_IN_TIME_S` a car ``slower_by_mps`` slower appears ``gap_m`` ahead (a cut-in,
    or a lead the radar sees only now). Matching its speed by braking at constant a from
    that instant needs a = Δv²/(2(gap − d_end)) with d_end the final gap."""
    name = f"{kind}_{gap_m:g}m"
    lead_speed = speed_mps - slower_by_mps
    duration = CUT_IN_TIME_S + SETTLE_S

    def build(config: ControllerConfig) -> Scenario:
        start_gap = gap_m + slower_by_mps * CUT_IN_TIME_S  # the gap at t = 0 that closes to gap_m at the cut-in
        return _run(config, name, ConstantSpeed(lead_speed), start_gap, speed_mps, speed_mps, duration, CUT_IN_TIME_S)

    return Maneuver(
        name,
        title,
        build,
        ("no_collision", "steady_gap"),
        last_event_s=CUT_IN_TIME_S,
        final_lead_speed_mps=lead_speed,
    )


def creeping_lead() -> Maneuver:
    """The ego stands at its standstill gap behind a stopped car (set speed 15 m/s); at
    :data:`CREEP_START_S` the lead creeps off to :data:`CREEP_SPEED_MPS` at 0.5 m/s² and
    holds it. The steady state is creeping at 0.5 m/s at d₀ + 0.5·h."""
    name = "creeping_lead"
    at_speed = CREEP_START_S + CREEP_SPEED_MPS / 0.5  # the lead reaches its creep speed
    duration = at_speed + SETTLE_S

    def build(config: ControllerConfig) -> Scenario:
        lead = PiecewiseSpeed(0.0, (SpeedChange(CREEP_START_S, CREEP_SPEED_MPS, 0.5),))
        return _run(
            config, name, lead, equilibrium_gap_m(config, 0.0, predecessor_declares_lag=False), 0.0, 15.0, duration
        )

    return Maneuver(
        name,
        f"stopped ego, the lead creeps at {CREEP_SPEED_MPS:g} m/s",
        build,
        ("no_collision", "steady_gap"),
        last_event_s=at_speed,
        final_lead_speed_mps=CREEP_SPEED_MPS,
    )


def resume_from_stop() -> Maneuver:
    """The ego stands at its standstill gap behind a stopped car (set speed 15 m/s); at
    :data:`RESUME_TIME_S` the lead drives off at 1.5 m/s² to 10 m/s (6.67 s, 33.3 m) and
    holds it."""
    name = "resume_from_stop"
    at_speed = RESUME_TIME_S + RESUME_SPEED_MPS / RESUME_ACCEL_MPS2
    duration = at_speed + SETTLE_S

    def build(config: ControllerConfig) -> Scenario:
        lead = PiecewiseSpeed(0.0, (SpeedChange(RESUME_TIME_S, RESUME_SPEED_MPS, RESUME_ACCEL_MPS2),))
        return _run(
            config, name, lead, equilibrium_gap_m(config, 0.0, predecessor_declares_lag=False), 0.0, 15.0, duration
        )

    return Maneuver(
        name,
        f"resume from a stop: the lead drives off at {RESUME_ACCEL_MPS2:g} m/s² to {RESUME_SPEED_MPS:g} m/s",
        build,
        ("no_collision", "drives_off", "steady_gap"),
        last_event_s=at_speed,
        final_lead_speed_mps=RESUME_SPEED_MPS,
        drive_off_s=RESUME_TIME_S,
    )


def invalid_set_speed(value: float) -> Maneuver:
    """Following at 20 m/s with a set speed of ``value`` (NaN or inf, a corrupted input):
    the scenario must be rejected with a ConfigError naming ``VehicleSpec.set_speed_mps``
    and the value, before any step runs."""
    name = f"set_speed_{value!r}"

    def build(config: ControllerConfig) -> Scenario:
        return _run(
            config,
            name,
            ConstantSpeed(20.0),
            equilibrium_gap_m(config, 20.0, predecessor_declares_lag=False),
            20.0,
            value,
            20.0,
        )

    return Maneuver(
        name,
        f"a set speed of {value!r}",
        build,
        ("rejected_before_run",),
        invalid_field="VehicleSpec.set_speed_mps",
        invalid_value=value,
    )


def stopping_distance_m(speed_mps: float, decel_mps2: float) -> float:
    """Distance a car at ``speed_mps`` covers braking at a constant ``decel_mps2`` to a
    stop, v²/(2a) [m]: 100 m from 20 m/s at 2 m/s², 25.5 m at the road limit 7.848 m/s²."""
    return speed_mps * speed_mps / (2.0 * decel_mps2)


def lag_stopping_distance_m(speed_mps: float, decel_mps2: float, lag_s: float) -> float:
    """Distance to a stop after a step command −``decel_mps2`` through a first-order lag τ
    (ȧ = (u − a)/τ), v₀τ + v₀²/(2b) − bτ²/2 [m]: a(t) = −b(1 − e^(−t/τ)) gives
    v(t) = v₀ − b(t − τ(1 − e^(−t/τ))), and integrating to the stop, with e^(−t/τ) negligible
    there (v₀/b ≫ τ), adds v₀τ − bτ²/2 to v₀²/(2b): 49.4 m from 20 m/s at 5 m/s² with τ = 0.5 s."""
    return speed_mps * lag_s + stopping_distance_m(speed_mps, decel_mps2) - 0.5 * decel_mps2 * lag_s * lag_s


def matching_decel_mps2(closing_speed_mps: float, gap_m: float, final_gap_m: float) -> float:
    """The constant deceleration that removes the closing speed Δv over the gap to spare,
    Δv²/(2(gap − final gap)) [m/s²]: an approach that ends exactly at ``final_gap_m``."""
    return closing_speed_mps * closing_speed_mps / (2.0 * (gap_m - final_gap_m))


MANEUVERS: tuple[Maneuver, ...] = (
    approach_stopped(25.0, 120.0),
    approach_stopped(20.0, 90.0),
    lead_brakes_to_stop(1.0),
    lead_brakes_to_stop(2.0),
    lead_brakes_to_stop(3.0),
    lead_brakes_to_stop(ROAD_LIMIT_DECEL_MPS2, label="road_limit"),
    lead_appears("cut_in", 50.0, 20.0, 5.0, "a car 5 m/s slower cuts in 50 m ahead at 20 m/s"),
    lead_appears("cut_in", 15.0, 20.0, 5.0, "a car 5 m/s slower cuts in 15 m ahead at 20 m/s"),
    lead_appears("late_lead", 40.0, 25.0, 10.0, "a lead 10 m/s slower is first seen 40 m ahead at 25 m/s"),
    creeping_lead(),
    resume_from_stop(),
    invalid_set_speed(math.nan),
    invalid_set_speed(math.inf),
)
"""The suite, in the order of the report."""


def maneuver(name: str) -> Maneuver:
    """The manoeuvre of :data:`MANEUVERS` called ``name``."""
    for m in MANEUVERS:
        if m.name == name:
            return m
    raise ConfigError(f"maneuver must be one of {[m.name for m in MANEUVERS]}, got {name!r}")


def follows_target(name: str) -> bool:
    """Whether the controller registered as ``name`` follows a car ahead: its config class's
    ``follows_target`` attribute, True where the class does not set one."""
    return bool(getattr(type(controller_config(name)), "follows_target", True))


def suite_controllers() -> list[str]:
    """The registered controllers the suite runs: every one that follows a target."""
    return [name for name in available_controllers() if follows_target(name)]


def skipped_controllers() -> list[str]:
    """The registered controllers left out: config classes with ``follows_target = False``."""
    return [name for name in available_controllers() if not follows_target(name)]


@dataclass(frozen=True)
class ManeuverRecord:
    """What one (controller, manoeuvre) run measured and each criterion's verdict."""

    controller: str
    maneuver: str
    min_gap_m: float = math.nan
    """Smallest bumper gap while the lead is in the lane [m]."""
    steady_gap_m: float = math.nan
    """Mean gap over the last :data:`SETTLE_WINDOW_S` [m] (NaN without a steady state)."""
    policy_gap_m: float = math.nan
    """The law's spacing policy at the lead's final speed [m]."""
    steady_gap_error_pct: float = math.nan
    """100·(steady gap − policy gap)/policy gap [%]."""
    jerk_p95_mps3: float = math.nan
    """95th percentile of the ego's |jerk| over the run [m/s³]."""
    peak_decel_mps2: float = math.nan
    """The ego's largest deceleration, a positive number [m/s²]."""
    collision_time_s: float = math.nan
    """When the ego hit the lead [s] (NaN: no collision)."""
    drive_off_delay_s: float = math.nan
    """Time from the lead's drive-off to the ego's speed above :data:`DRIVE_OFF_SPEED_MPS` [s]."""
    modes: tuple[str, ...] = ()
    """The ego controller's modes (:class:`~cacc_mpc.controllers.Mode` names) in the order first used."""
    error: str = ""
    """The ConfigError's message of a rejected scenario."""
    criteria: dict[str, bool] = field(default_factory=dict)
    """Criterion name → passed."""

    @property
    def passed(self) -> bool:
        """Every criterion of the manoeuvre holds."""
        return all(self.criteria.values())

    @property
    def failed_criteria(self) -> tuple[str, ...]:
        return tuple(name for name, ok in self.criteria.items() if not ok)


def _rejected(controller: str, m: Maneuver, config: ControllerConfig) -> ManeuverRecord:
    try:
        m.build(config)
    except ConfigError as err:
        message = str(err)
        named = str(m.invalid_field) in message and repr(m.invalid_value) in message
        return ManeuverRecord(controller, m.name, error=message, criteria={"rejected_before_run": named})
    return ManeuverRecord(controller, m.name, criteria={"rejected_before_run": False})


def run_maneuver(controller: str | ControllerConfig, m: Maneuver | str) -> ManeuverRecord:
    """Run ``controller`` (a registered name or a config, at its settings) through the
    manoeuvre ``m`` (a :class:`Maneuver` or its name) and measure it."""
    if isinstance(m, str):
        m = maneuver(m)
    config = controller_config(controller)
    label = controller if isinstance(controller, str) else str(getattr(config, "name", type(config).__name__))
    if "rejected_before_run" in m.criteria:
        return _rejected(label, m, config)
    scenario = m.build(config)
    result = simulate(scenario)
    time_s, gap = result.time_s, result.gap_m[1]
    speed, accel = result.speed_mps[1], result.accel_mps2[1]
    collision = next((c.time_s for c in result.collisions if c.follower == 1), math.nan)
    criteria: dict[str, bool] = {"no_collision": math.isnan(collision) and bool(np.nanmin(gap) > 0.0)}
    jerk = np.abs(jerk_mps3(result)[1])
    jerk = jerk[np.isfinite(jerk)]
    steady = policy = error = math.nan
    if m.final_lead_speed_mps is not None:
        window = time_s >= time_s[-1] - SETTLE_WINDOW_S
        steady = float(np.mean(gap[window]))  # NaN after a collision
        lead = scenario.leader  # the lag its messages declare credits the MPC a shorter gap
        declares = lead.connected and scenario.channel.enabled and (lead.lag_s or 0.0) > 0.0
        policy = equilibrium_gap_m(
            config, m.final_lead_speed_mps, scenario.followers[0].set_speed_mps, predecessor_declares_lag=declares
        )
        error = 100.0 * (steady - policy) / policy
        criteria["steady_gap"] = bool(abs(error) <= 100.0 * STEADY_GAP_TOLERANCE)
    delay = math.nan
    if m.drive_off_s is not None:
        moving = np.flatnonzero((time_s >= m.drive_off_s) & (speed > DRIVE_OFF_SPEED_MPS))
        delay = float(time_s[moving[0]] - m.drive_off_s) if moving.size else math.nan
        criteria["drives_off"] = bool(delay <= DRIVE_OFF_DELAY_S)
    finite_accel = accel[np.isfinite(accel)]
    codes, first = np.unique(result.mode[1], return_index=True)
    modes = tuple(Mode(int(code)).name for code in codes[np.argsort(first)])
    return ManeuverRecord(
        label,
        m.name,
        min_gap_m=float(np.nanmin(gap)),
        steady_gap_m=steady,
        policy_gap_m=policy,
        steady_gap_error_pct=error,
        jerk_p95_mps3=float(np.percentile(jerk, 95.0)) if jerk.size else math.nan,
        peak_decel_mps2=max(0.0, -float(finite_accel.min())),
        collision_time_s=collision,
        drive_off_delay_s=delay,
        modes=modes,
        criteria={name: criteria[name] for name in m.criteria},
    )


def run_suite(
    controllers: list[str] | None = None,
    maneuvers: tuple[Maneuver, ...] = MANEUVERS,
    progress: Callable[[str], None] | None = None,
) -> list[ManeuverRecord]:
    """Every (controller, manoeuvre) record, controllers in the order given (None:
    :func:`suite_controllers`), each through every manoeuvre in turn."""
    records = []
    for name in suite_controllers() if controllers is None else controllers:
        for m in maneuvers:
            if progress is not None:
                progress(f"{name}: {m.name}")
            records.append(run_maneuver(name, m))
    return records
