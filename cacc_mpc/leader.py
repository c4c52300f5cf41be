"""Imposed motion of the leading vehicle.

A leader follows its profile exactly (no plant, no controller). Each profile gives speed and
acceleration as functions of time; the simulation integrates the position once before the
run (trapezoidal rule on the plant grid, exact for piecewise-linear speed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .constants import MAX_ACCEL_MPS2, MAX_SPEED_MPS
from .errors import ConfigError, ConfigTypeError, check_finite
from .validation import NONNEGATIVE, POSITIVE, Constraints, Interval, Settings

SPEED = Interval(0.0, MAX_SPEED_MPS, reason="3600 km/h; faster, float64 positions lose the gaps' resolution")
"""A speed [m/s] in [0, :data:`~cacc_mpc.constants.MAX_SPEED_MPS`] (finite: NaN and inf are
refused); the bound keeps positions, and the gaps computed from them, at nanometre
resolution over an hour (see its docstring)."""
ACCEL_LAG = Interval(0.0, 10.0, low_open=True, reason="a lower-level lag of a car, at most seconds")
"""A leader's lower-level lag τ [s] (:func:`lagged_profile`)."""
ACCEL = Interval(0.0, MAX_ACCEL_MPS2, low_open=True, reason="mu·g of the grippiest road, mu = 1.5")
"""An acceleration magnitude [m/s²] in (0, :data:`~cacc_mpc.constants.MAX_ACCEL_MPS2`]: beyond
μ·g of the grippiest road no tyre carries it."""


def check_speed(field: str, value: object) -> float:
    """A speed [m/s] allowed by :data:`SPEED`, else a :class:`~cacc_mpc.errors.ConfigError`
    naming ``field``."""
    return float(SPEED.check(None, field, value))


def check_accel(field: str, value: object) -> float:
    """An acceleration magnitude [m/s²] allowed by :data:`ACCEL`."""
    return float(ACCEL.check(None, field, value))


@dataclass(frozen=True)
class ConstantSpeed(Settings):
    """v(t) = ``speed_mps``."""

    speed_mps: float

    constraints: ClassVar[Constraints] = {"speed_mps": SPEED}

    @property
    def initial_speed_mps(self) -> float:
        return self.speed_mps

    def speed_accel(self, time_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Speed [m/s] and acceleration [m/s²] at ``time_s``."""
        return np.full(np.shape(time_s), float(self.speed_mps)), np.zeros(np.shape(time_s))


@dataclass(frozen=True)
class SpeedChange(Settings):
    """From ``start_time_s`` on, change speed to ``target_speed_mps`` at ``accel_mps2``
    (a magnitude; the sign follows from the direction), then hold it."""

    start_time_s: float
    target_speed_mps: float
    accel_mps2: float

    constraints: ClassVar[Constraints] = {
        "start_time_s": NONNEGATIVE,
        "target_speed_mps": SPEED,
        "accel_mps2": ACCEL,
    }


@dataclass(frozen=True)
class PiecewiseSpeed(Settings):
    """Constant speed with ramps: ``initial_speed_mps``, then each :class:`SpeedChange` in turn.

    A change must start after the previous ramp has ended. The paper's hard braking is
    ``PiecewiseSpeed(25.0, (SpeedChange(150.0, 30/3.6, 4.5),))``.
    """

    initial_speed_mps: float
    changes: tuple[SpeedChange, ...] = ()

    constraints: ClassVar[Constraints] = {"initial_speed_mps": SPEED}

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.changes, tuple | list):
            raise ConfigTypeError(
                f"PiecewiseSpeed.changes must be a tuple of SpeedChange, got {self.changes!r} "
                f"({type(self.changes).__name__}); one change is written changes=(SpeedChange(...),)"
            )
        object.__setattr__(self, "changes", tuple(self.changes))
        self._breakpoints()  # validates the order of the changes

    def _breakpoints(self) -> tuple[list[float], list[float]]:
        times = [0.0]
        speeds = [float(self.initial_speed_mps)]
        for k, ch in enumerate(self.changes):
            if not isinstance(ch, SpeedChange):
                raise ConfigError(f"PiecewiseSpeed.changes[{k}] must be a SpeedChange, got {ch!r}")
            if ch.start_time_s < times[-1]:
                raise ConfigError(
                    f"PiecewiseSpeed.changes[{k}].start_time_s={ch.start_time_s} starts before the "
                    f"previous ramp ends at {times[-1]:.3f} s"
                )
            duration = abs(ch.target_speed_mps - speeds[-1]) / ch.accel_mps2
            times += [float(ch.start_time_s), float(ch.start_time_s) + duration]
            speeds += [speeds[-1], float(ch.target_speed_mps)]
        return times, speeds

    def speed_accel(self, time_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Speed [m/s] and acceleration [m/s²] at ``time_s``."""
        times, speeds = self._breakpoints()
        t = np.asarray(time_s, dtype=float)
        speed = np.interp(t, times, speeds)
        accel = np.zeros_like(t)
        for k in range(1, len(times) - 1, 2):
            t0, t1 = times[k], times[k + 1]
            if t1 > t0:
                accel[(t >= t0) & (t < t1)] = (speeds[k + 1] - speeds[k]) / (t1 - t0)
        return speed, accel


@dataclass(frozen=True)
class SineSpeed(Settings):
    """v = mean + A·sin(2π(t − t₀)/T) for t ≥ t₀, v = mean before (continuous speed).

    The paper's oscillatory scenarios: mean 80 km/h, A = 4 km/h, T = 40 s or 20 s.
    """

    mean_speed_mps: float
    amplitude_mps: float
    period_s: float
    start_time_s: float = 0.0

    constraints: ClassVar[Constraints] = {
        "mean_speed_mps": SPEED,
        "amplitude_mps": NONNEGATIVE,
        "period_s": POSITIVE,
        "start_time_s": NONNEGATIVE,
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        check_speed("SineSpeed.mean_speed_mps + amplitude_mps", self.mean_speed_mps + self.amplitude_mps)
        peak = self.amplitude_mps * 2.0 * math.pi / self.period_s  # max |dv/dt| = A·2π/T
        if peak > MAX_ACCEL_MPS2:
            raise ConfigError(
                f"SineSpeed: amplitude_mps={self.amplitude_mps} over period_s={self.period_s} needs a peak "
                f"acceleration A·2π/T = {peak:.4g} m/s², beyond {MAX_ACCEL_MPS2:.4g} m/s² (mu·g of the grippiest "
                "road, mu = 1.5)"
            )
        if self.amplitude_mps > self.mean_speed_mps:
            raise ConfigError(
                f"SineSpeed.amplitude_mps={self.amplitude_mps} exceeds mean_speed_mps="
                f"{self.mean_speed_mps}: the leader would have to reverse"
            )

    @property
    def initial_speed_mps(self) -> float:
        return self.mean_speed_mps

    def speed_accel(self, time_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Speed [m/s] and acceleration [m/s²] at ``time_s``."""
        t = np.asarray(time_s, dtype=float)
        omega = 2.0 * math.pi / self.period_s
        phase = omega * (t - self.start_time_s)
        on = t >= self.start_time_s
        speed = self.mean_speed_mps + np.where(on, self.amplitude_mps * np.sin(phase), 0.0)
        accel = np.where(on, self.amplitude_mps * omega * np.cos(phase), 0.0)
        return speed, accel


LeaderProfile = ConstantSpeed | PiecewiseSpeed | SineSpeed


def leader_trajectory(
    profile: LeaderProfile, initial_position_m: float, time_s: np.ndarray, lag_s: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position [m], speed [m/s] and acceleration [m/s²] of the leader on the grid ``time_s``.

    ``lag_s`` None: the profile exactly (its acceleration may step, a lag-free leader). A
    number τ: the profile's acceleration is the command of a first-order lag, as the
    followers' lower level (:func:`lagged_profile`), so that the leader's deceleration builds
    up as a car's does and it may declare that lag honestly."""
    check_finite("initial_position_m", initial_position_m)
    speed, accel = profile.speed_accel(time_s)
    if lag_s is not None:
        speed, accel = lagged_profile(speed, accel, time_s, lag_s)
    position = np.empty_like(speed)
    position[0] = initial_position_m
    np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(time_s), out=position[1:])
    position[1:] += initial_position_m
    return position, speed, accel


def leader_command_mps2(profile: LeaderProfile, time_s: np.ndarray, lag_s: float | None = None) -> np.ndarray:
    """The leader's acceleration command [m/s²] on the grid ``time_s``: what its lower level
    follows, and what its V2V messages carry as ``accel_cmd_mps2`` (the desired acceleration a
    CACC such as Ploeg et al.'s feeds forward). ``lag_s`` None: a lag-free leader, its
    acceleration itself. A car (lag τ): the profile's mean acceleration over each step,
    (v_ref,k+1 − v_ref,k)/Δt_k, which is the a_ref,k :func:`lagged_profile` passes through
    the lag; the last sample the profile's acceleration there."""
    speed, accel = profile.speed_accel(time_s)
    if lag_s is None:
        return accel
    return np.append(np.diff(speed) / np.diff(time_s), accel[-1])


def lagged_profile(
    speed_mps: np.ndarray, accel_mps2: np.ndarray, time_s: np.ndarray, lag_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """(speed, acceleration) of a car whose acceleration follows the profile's through a
    first-order lag τ = ``lag_s``: ȧ = (a_ref − a)/τ with a_ref,k = (v_ref,k+1 − v_ref,k)/Δt_k
    held over each grid step (the profile's mean acceleration there: a ramp that ends inside a
    step counts for the part of the step it covers), integrated exactly over the step:
    a_{k+1} = a_ref,k + (a_k − a_ref,k) e^{−Δt/τ} and
    v_{k+1} = v_k + a_ref,k Δt + (a_k − a_ref,k) τ (1 − e^{−Δt/τ}), from the profile's first
    speed, never below 0 (a car stops, it does not reverse: its acceleration is 0 at
    standstill). The first-order lag is the usual model of a car's lower-level acceleration
    loop (R. Rajamani, *Vehicle Dynamics and Control*, 2nd ed., 2012, sec. 5.3). Summed over
    the steps, v_n − v_0 = (v_ref,n − v_ref,0) + τ (a_0 − a_n): once the acceleration has died
    out the car is at the profile's speed exactly (to rounding), and after a ramp of length T it
    has followed it to within |Δv_ref|·τ·(1 − e^{−T/τ})/T."""
    tau = float(ACCEL_LAG.check(None, "lag_s", lag_s))
    n = len(time_s)
    accel = np.empty(n)
    speed = np.empty(n)
    a, v = float(accel_mps2[0]), float(speed_mps[0])
    dt = np.diff(time_s).tolist()
    ref = (np.diff(speed_mps) / np.diff(time_s)).tolist()
    for k in range(n):
        accel[k], speed[k] = a, v
        if k == n - 1:
            break
        decay = math.exp(-dt[k] / tau)
        a_next = ref[k] + (a - ref[k]) * decay
        v_next = v + ref[k] * dt[k] + (a - ref[k]) * tau * (1.0 - decay)
        if v_next <= 0.0:
            v_next, a_next = 0.0, max(a_next, 0.0)
        a, v = a_next, v_next
    return speed, accel
