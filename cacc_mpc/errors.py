"""The exception tree of cacc_mpc.

Every error this package raises on purpose derives from :class:`CaccError`, and each
subclass is also a built-in exception, so callers may catch either:

- :class:`ConfigError` (also ``ValueError``): bad input in a scenario, a setting or a
  command-line argument. Raised where the input enters, before any simulation step runs;
  the message names the field, the value and what is allowed.
- :class:`ConfigTypeError` (also ``TypeError``): input of the wrong type.
- :class:`SimulationError` (also ``RuntimeError``): a run could not go on (for example a
  non-finite state produced by a user-supplied controller).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


class CaccError(Exception):
    """Base of every error raised by cacc_mpc on purpose."""


class ConfigError(CaccError, ValueError):
    """Invalid value in a scenario, a setting or a command-line argument."""


class ConfigTypeError(CaccError, TypeError):
    """Value of the wrong type in a scenario, a setting or a command-line argument."""


class SimulationError(CaccError, RuntimeError):
    """A simulation could not continue."""


class ResultFileError(ConfigError):
    """A file that is not a readable result of this package (missing, corrupt, truncated,
    foreign, of another format version, or with arrays of the wrong shape)."""


def _as_float(field: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ConfigTypeError(f"{field} must be a number, got {value!r} ({type(value).__name__})")
    return float(value)


def check_finite(field: str, value: Any) -> float:
    """Return ``value`` as float, or raise :class:`ConfigError` if it is NaN or infinite."""
    x = _as_float(field, value)
    if not math.isfinite(x):
        raise ConfigError(f"{field} must be finite, got {value!r}")
    return x


def check_positive(field: str, value: Any) -> float:
    """Return ``value`` as float if it is finite and > 0, else raise :class:`ConfigError`."""
    x = check_finite(field, value)
    if x <= 0.0:
        raise ConfigError(f"{field} must be > 0, got {value!r}")
    return x


def check_nonnegative(field: str, value: Any) -> float:
    """Return ``value`` as float if it is finite and >= 0, else raise :class:`ConfigError`."""
    x = check_finite(field, value)
    if x < 0.0:
        raise ConfigError(f"{field} must be >= 0, got {value!r}")
    return x


def check_range(
    field: str,
    value: Any,
    low: float,
    high: float,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """Return ``value`` as float if it lies in the interval, else raise :class:`ConfigError`.

    ``low_open``/``high_open`` exclude the bound, e.g. μ ∈ (0, 1.5] is
    ``check_range("mu", mu, 0.0, 1.5, low_open=True)``.
    """
    x = check_finite(field, value)
    below = x <= low if low_open else x < low
    above = x >= high if high_open else x > high
    if below or above:
        lb = "(" if low_open else "["
        hb = ")" if high_open else "]"
        raise ConfigError(f"{field} must be in {lb}{low}, {high}{hb}, got {value!r}")
    return x


def check_bool(field: str, value: Any) -> bool:
    """Return ``value`` if it is a bool (numpy's included), else raise :class:`ConfigTypeError`
    (a string such as ``'no'`` is not silently true)."""
    if not isinstance(value, bool | np.bool_):
        raise ConfigTypeError(f"{field} must be True or False, got {value!r} ({type(value).__name__})")
    return bool(value)


def check_int(field: str, value: Any, minimum: int | None = None) -> int:
    """Return ``value`` as int if it is an integer (numpy's included, bool excluded) and, when
    given, >= ``minimum``; else raise :class:`ConfigTypeError` / :class:`ConfigError`."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise ConfigTypeError(f"{field} must be an integer, got {value!r} ({type(value).__name__})")
    if minimum is not None and value < minimum:
        raise ConfigError(f"{field} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_instance(field: str, value: Any, kind: type | tuple[type, ...], what: str | None = None) -> Any:
    """Return ``value`` if it is an instance of ``kind``, else raise :class:`ConfigTypeError`."""
    if not isinstance(value, kind):
        names = what or (kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind))
        raise ConfigTypeError(f"{field} must be a {names}, got {value!r} ({type(value).__name__})")
    return value


def check_accel_limits(owner: str, accel_min_mps2: Any, accel_max_mps2: Any) -> tuple[float, float]:
    """Acceleration limits of ``owner``: finite numbers with min < 0 < max."""
    low = check_finite(f"{owner}.accel_min_mps2", accel_min_mps2)
    high = check_finite(f"{owner}.accel_max_mps2", accel_max_mps2)
    if not low < 0.0:
        raise ConfigError(f"{owner}.accel_min_mps2 must be < 0 (a deceleration), got {accel_min_mps2!r}")
    if not high > 0.0:
        raise ConfigError(f"{owner}.accel_max_mps2 must be > 0, got {accel_max_mps2!r}")
    return low, high


def check_fields(owner: object, **checks: Any) -> None:
    """Apply one check per field: ``check_fields(self, lag_s=check_positive, ...)`` calls
    ``check_positive("LagPlantConfig.lag_s", self.lag_s)``; the one place a config's field
    names meet their checks."""
    prefix = type(owner).__name__
    for name, check in checks.items():
        check(f"{prefix}.{name}", getattr(owner, name))


def check_mu(field: str, value: Any) -> float:
    """Road friction coefficient μ: finite and in (0, 1.5]."""
    return check_range(field, value, 0.0, 1.5, low_open=True)


def reject_unknown_keys(owner: str, given: dict[str, Any], allowed: set[str] | frozenset[str]) -> None:
    """Raise :class:`ConfigError` listing keys of ``given`` that ``owner`` does not have."""
    unknown = sorted(set(given) - set(allowed))
    if unknown:
        raise ConfigError(
            f"{owner} has no field(s) {', '.join(map(repr, unknown))}; known fields: {', '.join(sorted(allowed))}"
        )
