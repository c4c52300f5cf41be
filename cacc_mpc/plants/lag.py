"""The first-order lag plant: the lower level as a lag from desired to actual acceleration.

.. math::
    \\dot a = \\frac{a_{des} - a}{\\tau}, \\qquad \\dot v = a, \\qquad \\dot x = v

Discretised exactly for a command held over one step Δt (zero-order hold), with
E = e^{−Δt/τ}:

.. math::
    a_{k+1} &= u + (a_k - u)E \\\\
    v_{k+1} &= v_k + u\\,Δt + (a_k - u)\\,τ(1 - E) \\\\
    x_{k+1} &= x_k + v_k Δt + u\\,Δt^2/2 + (a_k - u)\\,τ\\,(Δt - τ(1 - E))

The input u is a_des limited by the actuators and by the tyre: u ∈ [max(a_act,min, −μg),
min(a_act,max, μg)] with μ the friction of the road under the vehicle, so μ is physical,
not only a controller input (the friction circle with no lateral force, drag neglected).
The state a is also clipped to ±μg, for a μ that drops under a moving vehicle.
A vehicle stops, it never reverses: when the speed would turn negative it is set to zero,
the position advances to the stopping point and a braking acceleration is released.
τ = 0.5 s is the paper's and Rajamani's typical lower-level lag (Rajamani 2006, Vehicle Dynamics and Control).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar, cast

import numpy as np

from ..constants import GRAVITY_MPS2
from ..errors import check_mu, check_nonnegative, check_positive
from ..validation import POSITIVE, Constraints, Interval
from .base import PlantConfig, configs_of, register_plant


@register_plant
@dataclass(frozen=True)
class LagPlantConfig(PlantConfig):
    """Settings of the first-order lag plant of one vehicle (``plant="lag"``)."""

    name: ClassVar[str] = "lag"

    lag_s: float = 0.5
    """Lower-level time constant τ [s] (paper: "typically around 0.5 s")."""
    accel_max_mps2: float = 3.0
    """Drivetrain limit [m/s²]: a 2012 VW Beetle 2.5 l does 0–100 km/h in about 9 s (≈3 m/s²)."""
    accel_min_mps2: float = -10.0
    """Brake-system limit [m/s²]; on real roads the tyre limit −μg binds first."""

    constraints: ClassVar[Constraints] = {
        "lag_s": POSITIVE,
        "accel_max_mps2": POSITIVE,
        "accel_min_mps2": Interval(high=0, high_open=True, reason="a deceleration"),
    }

    @classmethod
    def build_bank(
        cls, configs: Sequence[PlantConfig], step_s: float, speed_mps: np.ndarray, accel_mps2: np.ndarray
    ) -> LagPlantBank:
        """The vectorised bank (the lag plant has no state beyond x, v, a)."""
        return LagPlantBank(configs_of(cls, configs), step_s)


FLOAT_PATH_MAX_VEHICLES = 16
"""Most vehicles a :class:`LagPlantBank` steps in Python floats rather than NumPy arrays: a
step in arrays is a fixed dozen NumPy calls whatever the number of vehicles, one in floats
costs per vehicle, and the floats win up to about sixteen vehicles (measured side by side in
one process)."""


def _max(a: float, b: float) -> float:
    """``np.maximum`` of two floats: the first if it is not smaller, NaN if either is NaN."""
    return a if a >= b or a != a else b


def _min(a: float, b: float) -> float:
    """``np.minimum`` of two floats: the first if it is not larger, NaN if either is NaN."""
    return a if a <= b or a != a else b


def _frozen(values: np.ndarray) -> bool:
    """Whether ``values`` and the array owning its memory (if it is a view) are read-only."""
    base = values.base
    return not values.flags.writeable and (base is None or (isinstance(base, np.ndarray) and not base.flags.writeable))


class LagPlantBank:
    """Integrates many lag-plant vehicles at once (vectorised over vehicles).

    A step in arrays is a fixed dozen NumPy calls whatever the number of vehicles, which is
    most of its cost in a platoon of a few cars; so the speed and position updates share
    their calls (rows of one array, the same operations element by element), the tyre
    limits ±μg are kept from the last step while ``mu`` is the same read-only array (a road
    whose μ cannot have changed in place, as :class:`~cacc_mpc.sensors.SensorSuite` hands
    out a uniform road's), and a bank of at most :data:`FLOAT_PATH_MAX_VEHICLES` vehicles
    does the same operations in Python floats, which give the same values to the last bit
    (IEEE double arithmetic, in the same order; a step in which a vehicle stops, or a value
    is NaN, is left to the arrays).
    """

    def __init__(self, configs: list[LagPlantConfig], step_s: float) -> None:
        lag = np.array([c.lag_s for c in configs])
        decay = np.exp(-step_s / lag)
        self.step_s = step_s
        self._decay = decay
        self._c_speed = lag * (1.0 - decay)
        self._c_pos = lag * (step_s - lag * (1.0 - decay))
        self._act_max = np.array([c.accel_max_mps2 for c in configs])
        self._act_min = np.array([c.accel_min_mps2 for c in configs])
        # rows (new speed, displacement, acceleration − u): v·(1, Δt), u·(Δt, Δt²/2) and
        # (a − u)·(τ(1 − E), τ(Δt − τ(1 − E)), E), the factors of the exact discretisation
        self._of_speed = np.array([[1.0], [step_s]])
        self._of_command = np.array([[step_s], [0.5 * step_s * step_s]])
        self._of_lag = np.stack([self._c_speed, self._c_pos, decay])
        self._float_path = len(configs) <= FLOAT_PATH_MAX_VEHICLES
        self._factors = list(zip(self._c_speed.tolist(), self._c_pos.tolist(), decay.tolist(), strict=True))
        """Per vehicle (τ(1 − E), τ(Δt − τ(1 − E)), E) as floats, for the float path."""
        self._mu: np.ndarray | None = None
        self._limits: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] = (np.empty(0),) * 4
        self._float_limits: list[tuple[float, float, float, float]] | None = None

    def _tyre_limits(self, mu: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(−μg, μg, lowest input, highest input) for ``mu``: worked out again unless ``mu``
        is the array of the last step and frozen (read-only, and so is the array whose memory
        it views: nothing can have changed it, short of making it writeable again)."""
        if mu is not self._mu or not _frozen(mu):
            tyre = mu * GRAVITY_MPS2
            neg_tyre = -tyre
            self._limits = limits = (
                neg_tyre, tyre, np.maximum(self._act_min, neg_tyre), np.minimum(self._act_max, tyre)
            )  # fmt: skip
            self._mu = mu
            self._float_limits = None
            if self._float_path:  # where no limit is zero or NaN (a tie of ±0 would need NumPy's own choice)
                rows = list(zip(*(limit.tolist() for limit in limits), strict=True))
                self._float_limits = rows if all(t > 0.0 for _, t, _, _ in rows) else None
        return self._limits

    def step(
        self,
        position_m: np.ndarray,
        speed_mps: np.ndarray,
        accel_mps2: np.ndarray,
        accel_cmd_mps2: np.ndarray,
        mu: np.ndarray,
    ) -> tuple[np.ndarray, ...]:
        """Advance the states one step in place under the held commands and road μ (the lag
        plant records no extra signals: returns ``()``)."""
        limits = self._tyre_limits(mu)
        if self._float_limits is not None and self._step_floats(position_m, speed_mps, accel_mps2, accel_cmd_mps2):
            return ()
        dt = self.step_s
        neg_tyre, tyre, u_min, u_max = limits
        u = np.minimum(np.maximum(accel_cmd_mps2, u_min), u_max)
        da = accel_mps2 - u
        # new speed v + uΔt + (a − u)τ(1 − E) and displacement vΔt + uΔt²/2 + (a − u)τ(Δt − τ(1 − E)),
        # each the same three products and two sums, in this order, as written out by hand
        lag_terms = self._of_lag * da
        moved = self._of_speed * speed_mps + self._of_command * u
        moved += lag_terms[:2]
        new_speed, displacement = moved
        # clip to ±μg (np.minimum/np.maximum: the same values as np.clip, at a fraction of its call cost)
        np.minimum(np.maximum(u + lag_terms[2], neg_tyre, out=accel_mps2), tyre, out=accel_mps2)
        if not np.minimum.reduce(new_speed) >= 0.0:  # some vehicle stops within the step (or a NaN)
            # Stop within the step: the speed falls linearly to zero at the fraction
            # v0/(v0 − v1) of the step, the vehicle covers v0²/(v0 − v1)·Δt/2 and stays;
            # a braking acceleration is released (brakes hold a standing car).
            stopped = new_speed < 0.0
            v0 = speed_mps[stopped]
            v1 = new_speed[stopped]
            displacement[stopped] = 0.5 * dt * v0 * v0 / (v0 - v1)
            new_speed[stopped] = 0.0
            accel_mps2[stopped] = np.maximum(accel_mps2[stopped], 0.0)
        position_m += displacement
        speed_mps[:] = new_speed
        return ()

    def _step_floats(
        self, position_m: np.ndarray, speed_mps: np.ndarray, accel_mps2: np.ndarray, accel_cmd_mps2: np.ndarray
    ) -> bool:
        """:meth:`step` in Python floats, the same operations in the same order; False (and
        nothing changed) when a vehicle would stop within the step or a speed is NaN, which
        the arrays handle."""
        dt = self.step_s
        half_dt2 = 0.5 * dt * dt
        xs, vs, accs = [], [], []
        rows = zip(
            position_m.tolist(), speed_mps.tolist(), accel_mps2.tolist(), accel_cmd_mps2.tolist(),
            self._factors, cast(list, self._float_limits), strict=True,
        )  # fmt: skip
        for x, v, a, cmd, (c_speed, c_pos, decay), (neg_tyre, tyre, u_min, u_max) in rows:
            u = _min(_max(cmd, u_min), u_max)
            da = a - u
            new_speed = v + u * dt + da * c_speed
            if not new_speed >= 0.0:
                return False
            xs.append(x + (v * dt + half_dt2 * u + da * c_pos))
            vs.append(new_speed)
            accs.append(_min(_max(u + da * decay, neg_tyre), tyre))
        position_m[:] = xs
        speed_mps[:] = vs
        accel_mps2[:] = accs
        return True


class LagPlant:
    """One vehicle on the lag plant, for scripts and notebooks (the simulation uses
    :class:`LagPlantBank` for all followers at once).

    ``step(accel_cmd_mps2, mu)`` advances one step of ``step_s`` under the held command on a
    road of friction ``mu`` and returns (position [m], speed [m/s], acceleration [m/s²]).
    """

    def __init__(
        self,
        config: LagPlantConfig | None = None,
        step_s: float = 0.01,
        position_m: float = 0.0,
        speed_mps: float = 0.0,
        accel_mps2: float = 0.0,
    ) -> None:
        self.config = LagPlantConfig() if config is None else config
        self._bank = LagPlantBank([self.config], check_positive("step_s", step_s))
        self._x = np.array([float(position_m)])
        self._v = np.array([check_nonnegative("speed_mps", speed_mps)])
        self._a = np.array([float(accel_mps2)])

    @property
    def state(self) -> tuple[float, float, float]:
        """(position [m], speed [m/s], acceleration [m/s²])."""
        return float(self._x[0]), float(self._v[0]), float(self._a[0])

    def step(self, accel_cmd_mps2: float, mu: float = 0.8) -> tuple[float, float, float]:
        """Advance one step; returns the new state."""
        self._bank.step(self._x, self._v, self._a, np.array([float(accel_cmd_mps2)]), np.array([check_mu("mu", mu)]))
        return self.state
