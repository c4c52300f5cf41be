"""What a connected controller predicts of the vehicle ahead from its V2V messages.

One module for every connected controller: dead-reckoning of a message over its age, and
the acceleration *preview* of a predecessor over a prediction horizon, either from the plan
it broadcasts (:class:`cacc_mpc.channel.Plan`, an MPC's) or extrapolated from its broadcast
acceleration.

**Plan and its shift.** A plan is the sender's predicted acceleration at the instants
``start_time_s + k·step_s`` (k = 0 … n−1), stamped by the controller at the time it computed
it and copied unchanged into every message that carries it. A receiver at time t reads it
at its own grid t + j·Δ, j = 0 … N−1, i.e. shifted by t − ``start_time_s`` (not by the
message age, which also contains the broadcast phase): a plan started 0.3 s ago at 0.1 s
steps is read from its 4th sample on. Between plan samples the acceleration is interpolated
linearly; past its end the last sample is held.

**Extrapolation of a broadcast acceleration** a₀ of age θ (no plan), ``extrapolation``:

- ``"hold"``: a(θ + t) = a₀ over the whole horizon (what the linear analysis of
  :mod:`cacc_mpc.stability` assumes);
- ``"decay"``: a(θ + t) = a₀·exp(−(θ + t)/τ_a), a lead acceleration that relaxes towards
  constant speed with the time constant τ_a (openpilot's longitudinal planner extrapolates
  the lead's acceleration with such a decay, because drivers do not hold an acceleration for
  seconds).

In both, a predecessor that would reach standstill within the horizon stops there (its
acceleration becomes 0 once its dead-reckoned speed reaches 0); it never reverses.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..channel import Plan as Plan  # re-exported: the plan lives beside the message that carries it
from ..channel import sample_indices

if TYPE_CHECKING:
    from ..channel import V2VMessage

EXTRAPOLATIONS = ("hold", "decay")


def dead_reckon(position_m: float, speed_mps: float, accel_mps2: float, age_s: float) -> tuple[float, float]:
    """(x, v) of a message's sender ``age_s`` after its send time at constant acceleration.

    x + v·θ + a·θ²/2 and v + a·θ for θ = ``age_s``; a braking vehicle stops at v = 0 rather
    than reversing; a negative age counts as 0.
    """
    age = max(age_s, 0.0)
    if accel_mps2 < 0.0 and speed_mps + accel_mps2 * age < 0.0:
        t_stop = max(-speed_mps / accel_mps2, 0.0)
        return position_m + speed_mps * t_stop + 0.5 * accel_mps2 * t_stop * t_stop, 0.0
    return position_m + speed_mps * age + 0.5 * accel_mps2 * age * age, speed_mps + accel_mps2 * age


def stop_at_standstill(accel_mps2: np.ndarray, speed_mps: float, step_s: float) -> np.ndarray:
    """``accel_mps2`` (held over steps of ``step_s``) with 0 from the step its speed reaches 0 on.

    The step in which the speed would cross zero is shortened to a deceleration that ends
    exactly at v = 0, so the integrated speed is never negative.
    """
    out = np.array(accel_mps2, dtype=float)
    if out.size == 0:
        return out
    lowest = float(out.min())
    if lowest >= 0.0 or speed_mps + step_s * out.size * lowest >= 0.0:
        return out  # even the lowest sample held throughout leaves a speed ≥ 0
    speed_after = speed_mps + step_s * np.cumsum(out)
    below = np.flatnonzero(speed_after < 0.0)
    if below.size:
        k = int(below[0])
        speed_before = speed_mps + step_s * float(np.sum(out[:k]))
        out[k] = -speed_before / step_s
        out[k + 1 :] = 0.0
    return out


def preview_accel_mps2(
    msg: V2VMessage,
    time_s: float,
    horizon: int,
    step_s: float,
    *,
    extrapolation: str = "decay",
    decay_time_s: float = 1.5,
) -> np.ndarray:
    """The sender's acceleration at ``time_s + j·step_s``, j = 0 … ``horizon`` − 1 [m/s²].

    From ``msg.plan`` when it carries one (shifted by ``time_s − plan.start_time_s``),
    otherwise from ``msg.accel_mps2`` extrapolated as ``extrapolation`` says (module
    docstring); in both cases stopped at standstill, starting from the speed dead-reckoned to
    ``time_s``.
    """
    age = max(time_s - msg.send_time_s, 0.0)
    steps = sample_indices(horizon)
    if msg.plan is not None:
        accel = msg.plan.sample(time_s + step_s * steps)
    elif extrapolation == "hold":
        accel = np.full(horizon, msg.accel_mps2)
    else:
        accel = msg.accel_mps2 * np.exp(-(age + step_s * steps) / decay_time_s)
    _, speed_now = dead_reckon(msg.position_m, msg.speed_mps, msg.accel_mps2, age)
    return stop_at_standstill(accel, speed_now, step_s)


def message_is_fresh(msg: V2VMessage | None, time_s: float, max_age_s: float) -> bool:
    """True when ``msg`` exists and is at most ``max_age_s`` old at ``time_s``."""
    return msg is not None and time_s - msg.send_time_s <= max_age_s
