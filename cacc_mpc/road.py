"""Road friction μ(x, t): a base value, optional time changes and position patches.

μ is physical in cacc_mpc: the plants saturate the longitudinal acceleration at the tyre
limit |a| ≤ μ(x, t)·g of the road under the vehicle, and the grip sensor reads it.
Dry asphalt μ = 0.8 and wet μ = 0.5 are the paper's values (after Cheli et al. 2015).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ConfigError, check_finite, check_mu, check_nonnegative

MU_DRY = 0.8
MU_WET = 0.5


@dataclass(frozen=True)
class FrictionPatch:
    """A road section [start_m, end_m) with its own friction coefficient."""

    start_m: float
    end_m: float
    mu: float

    def __post_init__(self) -> None:
        start = check_finite("FrictionPatch.start_m", self.start_m)
        end = check_finite("FrictionPatch.end_m", self.end_m)
        if end <= start:
            raise ConfigError(f"FrictionPatch.end_m must be > start_m={start}, got {self.end_m!r}")
        check_mu("FrictionPatch.mu", self.mu)


@dataclass(frozen=True)
class RoadFriction:
    """μ of the road: ``mu`` everywhere, changed from ``time_changes[k][0]`` seconds on to
    ``time_changes[k][1]`` (rain starting, say), and overridden on ``patches`` (later patches
    win where they overlap)."""

    mu: float = MU_DRY
    patches: tuple[FrictionPatch, ...] = ()
    time_changes: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        check_mu("RoadFriction.mu", self.mu)
        object.__setattr__(self, "patches", tuple(self.patches))
        object.__setattr__(self, "time_changes", tuple(tuple(c) for c in self.time_changes))
        for p in self.patches:
            if not isinstance(p, FrictionPatch):
                raise ConfigError(f"RoadFriction.patches must hold FrictionPatch objects, got {p!r}")
        last = -np.inf
        for k, change in enumerate(self.time_changes):
            if len(change) != 2:
                raise ConfigError(f"RoadFriction.time_changes[{k}] must be (time_s, mu), got {change!r}")
            t = check_nonnegative(f"RoadFriction.time_changes[{k}] time_s", change[0])
            check_mu(f"RoadFriction.time_changes[{k}] mu", change[1])
            if t <= last:
                raise ConfigError(f"RoadFriction.time_changes must be in increasing time, got {self.time_changes!r}")
            last = t

    @property
    def is_uniform(self) -> bool:
        """True when μ is the same everywhere at all times."""
        return not self.patches and not self.time_changes

    def base_mu_at(self, time_s: float) -> float:
        """μ outside the patches at ``time_s``."""
        mu = self.mu
        for t, m in self.time_changes:
            if time_s >= t:
                mu = m
        return mu

    def mu_along(self, position_m: np.ndarray, time_s: np.ndarray) -> np.ndarray:
        """μ under one vehicle along its path: at ``position_m[k]`` [m] at ``time_s[k]`` [s]."""
        mu = np.full(np.shape(time_s), float(self.mu))
        for t, m in self.time_changes:
            mu[time_s >= t] = m
        for p in self.patches:
            mu[(position_m >= p.start_m) & (position_m < p.end_m)] = p.mu
        return mu

    def mu_at(self, position_m: np.ndarray, time_s: float) -> np.ndarray:
        """μ under each of the positions [m] at ``time_s``."""
        mu = np.full(np.shape(position_m), self.base_mu_at(time_s))
        for p in self.patches:
            mu[(position_m >= p.start_m) & (position_m < p.end_m)] = p.mu
        return mu
