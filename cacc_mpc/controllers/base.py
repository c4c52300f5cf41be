"""The controller protocol: one observation in, one command out.

Every longitudinal controller of cacc_mpc (the paper's ACC and CACC, the literature CACC,
the MPC) is described by a frozen, picklable *config* dataclass and turned into a stateful
controller object by ``config.build(context)`` once per vehicle and run. The simulation
then calls one verb, ``controller.step(observation) -> Command``, every
``config.sample_period_s`` seconds and holds the command (zero-order hold) in between.

The :class:`Observation` is one mutable object per vehicle that the simulation loop
overwrites in place before each call (allocation-free hot loop): a controller must copy
whatever it wants to keep, never keep a reference to the observation itself.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple, Protocol, TypeVar

import numpy as np

from ..errors import ConfigError, did_you_mean
from ..registry import Registry
from ..validation import POSITIVE, Constraints, Settings

if TYPE_CHECKING:
    from ..channel import V2VMessage
    from ..sensors import RadarConfig
    from .prediction import Plan

NAN = math.nan
C = TypeVar("C", bound="ControllerConfig")


class Mode(IntEnum):
    """Operating mode recorded every step (``Result.mode`` holds these integer codes)."""

    IMPOSED = 0
    """Leader on its imposed motion (no controller)."""
    SPEED = 1
    """Speed (cruise) control, eq. FCA_CClaw."""
    LINEAR = 2
    """Linear transitional manoeuvre on the switching line, eq. FCA_line."""
    PARABOLIC = 3
    """Parabolic transitional manoeuvre, eq. FCA_ctrl_parab."""
    SPACING = 4
    """Spacing (gap) control: Winner (eq_winner), CTG (controller_CTH) or Ploeg."""
    SPACING_DEGRADED = 5
    """A law running on degraded inputs: a connected law without fresh V2V data (its
    documented fallback), or any law on held radar data during a dropout
    (:mod:`cacc_mpc.controllers.degraded`)."""
    MPC = 6
    """Model predictive control."""


class SolverStatus(IntEnum):
    """Status of the computation behind a command (``Result.solver_status``)."""

    NONE = 0
    """Closed-form law, nothing solved."""
    OPTIMAL = 1
    FALLBACK = 2
    """The solver failed or was infeasible; the controller's fallback command was used."""


class Command(NamedTuple):
    """What a controller returns: the desired acceleration plus diagnostics."""

    accel_mps2: float
    """Desired acceleration a_des [m/s²] for the lower level (plant)."""
    mode: int = Mode.SPACING
    """Operating mode, a :class:`Mode` code."""
    status: int = SolverStatus.NONE
    """:class:`SolverStatus` code."""
    solve_time_s: float = NAN
    """Wall time of the optimisation [s]; NaN for closed-form laws."""
    iterations: int = 0
    """Solver iterations; 0 for closed-form laws."""
    plan: Plan | None = None
    """The vehicle's planned acceleration trajectory (an MPC's), stamped with the time it was
    computed; broadcast unchanged in every V2V message until the next one. ``None`` for laws
    without a plan."""
    diagnostics: tuple[float, ...] | Mapping[str, float] = ()
    """Values of the config's ``diagnostic_signals`` (recorded in ``Result.diagnostics``): by
    name, a mapping with exactly the declared names (``{"desired_range_m": 31.2, ...}``), or
    a tuple in the declared order (the positional form the package's own laws return: no
    mapping is built at every step of the loop); empty for controllers that
    declare none, or to record NaN at this sample."""

    def diagnostic_values(self, names: tuple[str, ...]) -> tuple[float, ...]:
        """The diagnostics in the order of ``names`` (the declaring config's
        ``diagnostic_signals``), whichever form :attr:`diagnostics` takes; NaN for each when
        empty. A mapping must hold every name (a :class:`KeyError` names the missing one)."""
        values = self.diagnostics
        if not values:
            return (NAN,) * len(names)
        if isinstance(values, Mapping):
            return tuple(values[name] for name in names)
        return tuple(values)


@dataclass(slots=True)
class Observation:
    """What a controller sees at one sample instant (overwritten in place by the loop).

    Positions are of the front bumper along the road [m]; ``range_m`` is the bumper-to-bumper
    gap R = x_prec − L_prec − x_ego measured by the radar, ``range_rate_mps`` is
    Ṙ = v_prec − v_ego. Both are NaN when the radar has no target (none ahead, beyond range,
    or a dropout).
    """

    time_s: float = 0.0
    position_m: float = 0.0
    speed_mps: float = 0.0
    accel_mps2: float = 0.0
    range_m: float = NAN
    range_rate_mps: float = NAN
    target_id: int = -1
    """Index of the radar target vehicle, −1 when there is none."""
    preceding_msg: V2VMessage | None = None
    """Newest V2V message received from the vehicle directly ahead (None before the first)."""
    leading_msg: V2VMessage | None = None
    """Newest V2V message received from the vehicle two ahead (two-predecessor topology)."""
    platoon_leader_msg: V2VMessage | None = None
    """Newest V2V message received from the platoon's leader, vehicle 0 (predecessor–leader
    topology, ``ChannelConfig(topology="predecessor_leader")``)."""
    mu_estimate: float = 0.8
    """Grip estimate μ̂ from the tyre sensor (Cyber Tyre)."""
    set_speed_mps: float = 0.0
    """Driver set speed v_user [m/s]."""

    def message_age_s(self, msg: V2VMessage | None) -> float:
        """Age of ``msg`` at this instant [s] (inf when there is no message)."""
        return math.inf if msg is None else self.time_s - msg.send_time_s


class SolverFaultTarget(Protocol):
    """A controller with a solver that can be told to fail (:class:`cacc_mpc.faults.SolverFault`).

    The loop calls ``inject_solver_fault(True)`` before the first sample a fault covers and
    ``inject_solver_fault(False)`` before the first one after it; while active, the controller
    treats every solve as failed and applies its fallback. Controllers without a solver do
    not have the method and never hear of the fault."""

    def inject_solver_fault(self, active: bool) -> None: ...


class BatchInputs(NamedTuple):
    """What a :class:`BatchLaw` sees at one sample instant: one entry per member of its group,
    in the order the group was built (the fields of :class:`Observation` of the same names)."""

    time_s: float
    speed_mps: np.ndarray
    range_m: np.ndarray
    """Radar range R [m] (NaN: no target)."""
    range_rate_mps: np.ndarray
    target_id: np.ndarray
    """Vehicle index of each member's radar target (meaningful where R is not NaN)."""


class BatchLaw(Protocol):
    """Optional: the members of a group stepped at once, for a law that is a few array
    operations over vehicles (a closed-form law: status :attr:`SolverStatus.NONE`, no solve
    time, no iterations, no plan, no diagnostics).

    A controller class offers it by a classmethod ``batch(controllers, observations) ->
    BatchLaw | None``: its objects of one run with the same sample period, and their
    observations (for fields that stay the same all run, such as ``set_speed_mps``); None
    when they cannot be batched. The per-car :meth:`Controller.step` stays the contract: the
    batch gives, to the last bit, the commands the members' ``step`` would give.
    """

    def step(self, inputs: BatchInputs) -> tuple[np.ndarray, np.ndarray] | None:
        """(a_des [m/s²], :class:`Mode` codes) of every member at this instant; or None when
        this instant needs each member's own ``step`` (e.g. a radar without a target), in
        which case the members' own state has been brought up to date first."""
        ...


class ControllerContext(NamedTuple):
    """Facts about the vehicle a controller is built for."""

    vehicle_index: int
    length_m: float
    lag_s: float
    """Nominal lower-level lag τ of the vehicle [s] (what a model-based law may assume)."""
    plant_step_s: float
    radar: RadarConfig | None = None
    """The vehicle's radar settings, its data sheet (the noise a filter of its readings
    assumes); None: an ideal radar."""
    hears_predecessor: bool = True
    """Whether a V2V link from the vehicle ahead of it at the start reaches this vehicle (the
    scenario's channel enabled, both cars connected, the link not switched off): a car with
    no such link cannot take its start for connected following."""


class Controller(Protocol):
    """A stateful controller for one vehicle."""

    sample_period_s: float

    def reset(self) -> None:
        """Forget all internal state (integrators, modes, warm starts)."""

    def step(self, observation: Observation) -> Command:
        """Compute the command for this sample instant."""
        ...


@dataclass(frozen=True, kw_only=True)
class ControllerConfig(Settings, abc.ABC):
    """Base of the frozen controller settings; subclasses add their own fields.

    Every config has ``time_gap_s`` and ``sample_period_s``; what several laws share beyond
    that is declared once in :mod:`cacc_mpc.controllers.settings`. Fields are keyword-only.
    Each class lists what its fields may hold in its ``constraints`` table, merged with its
    bases' and checked when it is built (:mod:`cacc_mpc.validation`); NumPy scalars are
    stored as Python numbers. ``diagnostic_signals`` names the extra per-step values the
    controller reports in ``Command.diagnostics`` (names carry their unit, e.g.
    ``"braking_distance_m"``); the simulation records them without knowing the controller.
    """

    name: ClassVar[str] = ""
    diagnostic_signals: ClassVar[tuple[str, ...]] = ()
    time_gap_s: float = 1.1
    """h [s], the time gap of the spacing policy d_min + h·v (the reason for each law's
    default is in its config's docstring)."""
    sample_period_s: float = 0.01
    """T_s [s], the period at which the simulation calls ``step`` and holds its command."""

    constraints: ClassVar[Constraints] = {"time_gap_s": POSITIVE, "sample_period_s": POSITIVE}

    @abc.abstractmethod
    def build(self, context: ControllerContext) -> Controller:
        """Create the controller object for one vehicle."""

    def string_transfer_function(self, lag_s: float, delay_s: float) -> Any:
        """Γ(jω) of this law linearised about steady following (lag τ = ``lag_s``, V2V delay
        θ = ``delay_s``), for :mod:`cacc_mpc.stability`; laws without one raise ConfigError."""
        raise ConfigError(f"controller {self.name!r} has no linear string transfer function")


CONTROLLERS: Registry[ControllerConfig] = Registry("controller")
"""The registered controller configs by name."""


def register(config_cls: type[C]) -> type[C]:
    """Class decorator: make ``config_cls`` available under ``config_cls.name`` (a name taken
    by another class is a :class:`ConfigError`)."""
    CONTROLLERS.register(config_cls)
    return config_cls


def available_controllers() -> list[str]:
    """Names accepted by :func:`controller_config` and the scenario factories."""
    return CONTROLLERS.names()


def controller_config(name: str | ControllerConfig, **overrides: Any) -> ControllerConfig:
    """The config of the controller registered as ``name`` with ``overrides`` applied.

    ``name`` may also be a config object, which is returned with the overrides applied.
    ``time_gap_s=None`` in the overrides means "that controller's default".
    """
    overrides = {k: v for k, v in overrides.items() if not (k == "time_gap_s" and v is None)}
    if isinstance(name, ControllerConfig):
        return name.replace(**overrides) if overrides else name
    if name not in CONTROLLERS:
        raise ConfigError(
            f"controller must be one of {available_controllers()} or a ControllerConfig, got {name!r}"
            + did_you_mean(name, available_controllers())
        )
    return CONTROLLERS.create(name, **overrides)


def clip(value: float, low: float, high: float) -> float:
    """``value`` limited to [low, high] (plain floats, faster than numpy for scalars)."""
    return low if value < low else high if value > high else value


def spacing_policy(config: object) -> tuple[float, float]:
    """(h [s], d₀ [m]) of a controller config's spacing policy d = d₀ + h·v, NaN for a
    setting the config does not have (a user's law without a standstill gap, say): what a
    :class:`~cacc_mpc.result.Result` records for it, rather than a guess that looks like a
    setting."""
    return float(getattr(config, "time_gap_s", NAN)), float(getattr(config, "standstill_gap_m", NAN))
