"""Fault injection: deterministic sensor, channel and solver faults, as scenario options.

Random faults (radar noise and dropouts at a rate, bursty V2V loss) are settings of
:class:`~cacc_mpc.sensors.RadarConfig` and :class:`~cacc_mpc.channel.ChannelConfig`. The
faults here happen at a known time to a known vehicle, so that a test can ask what a
controller does in exactly that situation. Each acts over ``[start_s, end_s)``:

- :class:`V2VOutage` — every message on the link ``sender → receiver`` (every link of the
  sender when ``receiver`` is None) sent in the window is lost;
- :class:`RadarDropout` — the follower's radar reports no target;
- :class:`RadarReadingNaN` — the radar reports a target with a NaN range or range rate
  (a corrupt frame). The radar's plausibility check turns a non-finite reading into "no
  target", as a production sensor interface flags an invalid measurement;
- :class:`WrongGripEstimate` — the tyre sensor's μ̂ reads ``mu_estimate`` whatever the road
  (e.g. 0.8 on a 0.5 road);
- :class:`SolverFault` — the controller is told that this sample's optimisation failed; a
  controller that solves one (the MPC) must apply its fallback and record
  ``SolverStatus.FALLBACK``; closed-form laws ignore it;
- :class:`LyingMessages` — a sender's messages understate its braking, overstate its lag or
  declare a braking limit it then exceeds (a faulty or forged status, the case a receiver's
  plausibility check against its own radar is for).

Vehicles are indexed as in a result: the leader is 0, followers 1, 2, …
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .errors import ConfigError, ConfigTypeError, check_instance
from .validation import MU, NONNEGATIVE, POSITIVE, Constraints, Integer, Interval, Options, OrNone, Settings

RADAR_SIGNALS = ("range_m", "range_rate_mps")


VEHICLE = Integer(1)
"""A follower's index (the leader is 0)."""


def _check_end(owner: object, start_s: float, end_s: float) -> None:
    """``end_s`` of a fault window: a number > ``start_s`` (checked >= 0 by the table before),
    inf allowed (so not an :class:`~cacc_mpc.validation.Interval`, which asks for finite)."""
    name = type(owner).__name__
    if isinstance(end_s, bool | np.bool_) or not isinstance(end_s, int | float | np.integer | np.floating):
        raise ConfigTypeError(f"{name}.end_s must be a number, got {end_s!r} ({type(end_s).__name__})")
    if math.isnan(end_s) or end_s <= start_s:
        raise ConfigError(f"{name}.end_s must be a number > start_s={float(start_s)} (inf allowed), got {end_s!r}")


@dataclass(frozen=True)
class V2VOutage(Settings):
    """No message on ``sender → receiver`` (all of the sender's links if None) in the window."""

    sender: int
    start_s: float
    end_s: float
    receiver: int | None = None

    constraints: ClassVar[Constraints] = {
        "sender": Integer(0),
        "start_s": NONNEGATIVE,
        "receiver": OrNone(VEHICLE),
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_end(self, self.start_s, self.end_s)

    def covers(self, sender: int, receiver: int, time_s: float) -> bool:
        """True when a message on ``sender → receiver`` sent at ``time_s`` is lost."""
        return (
            sender == self.sender
            and (self.receiver is None or receiver == self.receiver)
            and self.start_s <= time_s < self.end_s
        )


@dataclass(frozen=True)
class RadarDropout(Settings):
    """Follower ``vehicle``'s radar sees no target in the window."""

    vehicle: int
    start_s: float
    end_s: float

    constraints: ClassVar[Constraints] = {
        "vehicle": VEHICLE,
        "start_s": NONNEGATIVE,
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_end(self, self.start_s, self.end_s)


@dataclass(frozen=True)
class RadarReadingNaN(Settings):
    """Follower ``vehicle``'s radar reports NaN for ``signal`` (``"range_m"`` or
    ``"range_rate_mps"``) in the window."""

    vehicle: int
    start_s: float
    end_s: float
    signal: str = "range_m"

    constraints: ClassVar[Constraints] = {
        "vehicle": VEHICLE,
        "start_s": NONNEGATIVE,
        "signal": Options(RADAR_SIGNALS),
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_end(self, self.start_s, self.end_s)


@dataclass(frozen=True)
class WrongGripEstimate(Settings):
    """Follower ``vehicle``'s μ̂ (every follower's if None) reads ``mu_estimate`` in the window."""

    mu_estimate: float
    start_s: float = 0.0
    end_s: float = math.inf
    vehicle: int | None = None

    constraints: ClassVar[Constraints] = {
        "mu_estimate": MU,
        "start_s": NONNEGATIVE,
        "vehicle": OrNone(VEHICLE),
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_end(self, self.start_s, self.end_s)


@dataclass(frozen=True)
class SolverFault(Settings):
    """Follower ``vehicle``'s optimisation is reported failed at every sample in the window."""

    vehicle: int
    start_s: float
    end_s: float

    constraints: ClassVar[Constraints] = {
        "vehicle": VEHICLE,
        "start_s": NONNEGATIVE,
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_end(self, self.start_s, self.end_s)


@dataclass(frozen=True)
class LyingMessages(Settings):
    """Vehicle ``sender``'s messages sent in the window lie about what it does and may do.

    - ``braking_shown``: a braking (a negative acceleration, its command and every negative
      sample of its plan) is reported at this fraction of its value (0: hidden, the sender
      seems to cruise; 1: the truth);
    - ``declared_lag_s``: the lag it declares instead of its own (a larger one claims a slower
      build-up of its deceleration than it has, which a receiver would credit);
    - ``declared_brake_limit_mps2``: the braking limit it declares (above its real one: it
      then brakes harder than it said it could).

    Position and speed stay true: a lie there the receiver's radar contradicts at once. None
    keeps the honest declaration. The loop applies it to each broadcast in the window
    (:func:`cacc_mpc.channel.lying_message`)."""

    sender: int
    start_s: float
    end_s: float = math.inf
    braking_shown: float = 1.0
    declared_lag_s: float | None = None
    declared_brake_limit_mps2: float | None = None

    constraints: ClassVar[Constraints] = {
        "sender": Integer(0),
        "start_s": NONNEGATIVE,
        "braking_shown": Interval(0.0, 1.0, reason="the fraction of its braking the message shows"),
        "declared_lag_s": OrNone(POSITIVE),
        "declared_brake_limit_mps2": OrNone(Interval(high=0.0, high_open=True, reason="a deceleration")),
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_end(self, self.start_s, self.end_s)


Fault = V2VOutage | RadarDropout | RadarReadingNaN | WrongGripEstimate | SolverFault | LyingMessages
FAULT_TYPES = (V2VOutage, RadarDropout, RadarReadingNaN, WrongGripEstimate, SolverFault, LyingMessages)


def check_faults(
    field: str, faults: tuple[Fault, ...], n_vehicles: int, links: list[tuple[int, int]] | None = None
) -> None:
    """Every fault is a known fault type naming vehicles of the scenario; a V2V outage names
    a sender somebody listens to and, with a receiver, one of the scenario's ``links``
    (sender, receiver) — by default the rows' two-predecessor links, the receiver one or two
    vehicles behind the sender."""
    for k, fault in enumerate(faults):
        check_instance(f"{field}[{k}]", fault, FAULT_TYPES, "fault (V2VOutage, RadarDropout, ...)")
        for name in ("vehicle", "sender", "receiver"):
            index = getattr(fault, name, None)
            if index is not None and index >= n_vehicles:
                raise ConfigError(f"{field}[{k}].{name}={index} is beyond the last vehicle {n_vehicles - 1}")
        if not isinstance(fault, V2VOutage):
            continue
        if links is not None:
            if not any(s == fault.sender for s, _ in links):
                raise ConfigError(f"{field}[{k}].sender={fault.sender}: nobody listens to it (no V2V link from it)")
            if fault.receiver is not None and (fault.sender, fault.receiver) not in links:
                raise ConfigError(f"{field}[{k}]: {fault.sender} → {fault.receiver} is not a link of this scenario")
            continue
        if fault.sender >= n_vehicles - 1:
            raise ConfigError(f"{field}[{k}].sender={fault.sender} is the last vehicle: nobody listens to it")
        if fault.receiver is not None and fault.receiver - fault.sender not in (1, 2):
            raise ConfigError(
                f"{field}[{k}]: {fault.sender} → {fault.receiver} is not a link (the receiver is one or two "
                "vehicles behind the sender)"
            )
