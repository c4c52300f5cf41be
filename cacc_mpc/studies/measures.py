"""What a study records of each run: named metrics over every follower, or a callable.

The named metrics (:data:`METRICS`) are computed from :mod:`cacc_mpc.metrics` over the
followers of one run (the leader is left out) in the study's window (None: the whole run):

========================  =====================================================================
``collided``              any follower hit the vehicle ahead (bool)
``n_collisions``          number of collisions
``first_collision_s``     time of the first collision [s] (NaN without)
``min_gap_m``             smallest bumper gap of any follower [m] (the worst follower)
``min_gap_vehicle``       the follower with that gap (vehicle index, leader = 0)
``max_ttc_inv_1ps``       largest closing TTC⁻¹ = (v − v_ahead)/gap of any follower [1/s]
``min_ttc_s``             1/``max_ttc_inv_1ps`` [s] (inf when no follower ever closes in)
``max_decel_mps2``        largest deceleration of any follower, positive [m/s²]
``rms_accel_mps2``        largest RMS acceleration of any follower [m/s²] (worst comfort)
``rms_accel_last_mps2``   RMS acceleration of the last follower [m/s²] (the paper's 8th car)
``rms_jerk_mps3``         largest RMS jerk of any follower [m/s³]
``min_spacing_error_m``   most negative gap − (d_min + h·v) of any follower [m]
``string_gain_l2_max``    largest L2 acceleration string gain over the followers [–]
``string_gain_linf_max``  largest L∞ acceleration string gain over the followers [–]
``string_gain_l2_max_from_car2``, ``string_gain_linf_max_from_car2``
                          the same over followers 2 … n (NaN with one follower): the first
                          follows the imposed leader, which has no lag, so its gain is not
                          that of a string of identical vehicles
``tfc_vph``               traffic-flow capacity 3600·v/(h·v + d_min + L) of the first
                          follower's h, d_min and length at the leader's mean speed in the
                          window [vehicles/lane/h] (paper, eq. lane_capac2)
========================  =====================================================================

A string gain > 1 means the disturbance grows along the string (string instability); the
gains use :func:`cacc_mpc.metrics.string_gain`, so a follower's gain is its norm over its
predecessor's.

A *metric spec* is what ``sweep(metrics=...)`` accepts: None (all of :data:`METRICS`), a list
of names and/or callables, or one callable. A callable takes the
:class:`~cacc_mpc.result.Result` and returns a dict of scalars (its keys become columns).
"""

from __future__ import annotations

import hashlib
import inspect
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .. import metrics
from ..errors import ConfigError
from ..result import Result

Window = tuple[float, float] | None
MetricFunction = Callable[[Result], dict[str, Any]]

METRICS: tuple[str, ...] = (
    "collided",
    "n_collisions",
    "first_collision_s",
    "min_gap_m",
    "min_gap_vehicle",
    "max_ttc_inv_1ps",
    "min_ttc_s",
    "max_decel_mps2",
    "rms_accel_mps2",
    "rms_accel_last_mps2",
    "rms_jerk_mps3",
    "min_spacing_error_m",
    "string_gain_l2_max",
    "string_gain_linf_max",
    "string_gain_l2_max_from_car2",
    "string_gain_linf_max_from_car2",
    "tfc_vph",
)
"""The named metrics, in their column order (see the module docstring for units)."""


def _max_finite(values: np.ndarray) -> float:
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    return float(x.max()) if x.size else math.nan


def default_metrics(result: Result, window_s: Window = None) -> dict[str, Any]:
    """Every metric of :data:`METRICS` of one run (see the module docstring)."""
    table = metrics.summarize(result, window_s=window_s)
    followers = table.iloc[1:]
    gap_vehicle, min_gap = metrics.worst_follower(table, "min_gap_m")
    _, max_ttc_inv = metrics.worst_follower(table, "max_ttc_inv_1ps", largest=True)
    _, max_decel = metrics.worst_follower(table, "max_decel_mps2", largest=True)
    _, rms_accel = metrics.worst_follower(table, "rms_accel_mps2", largest=True)
    _, rms_jerk = metrics.worst_follower(table, "rms_jerk_mps3", largest=True)
    _, min_err = metrics.worst_follower(table, "min_spacing_error_m")
    if math.isnan(max_ttc_inv):
        min_ttc = math.nan
    else:
        min_ttc = 1.0 / max_ttc_inv if max_ttc_inv > 0.0 else math.inf
    with np.errstate(divide="ignore", invalid="ignore"):
        l2 = metrics.string_gain(result, norm="l2", window_s=window_s)
        linf = metrics.string_gain(result, norm="linf", window_s=window_s)
    mask = result.window_mask(window_s)
    lead_speed = result.speed_mps[0, mask]
    lead_speed = lead_speed[np.isfinite(lead_speed)]
    h = float(result.time_gap_s[1])
    d0 = float(result.standstill_gap_m[1])
    if lead_speed.size and math.isfinite(h) and math.isfinite(d0):
        tfc = float(metrics.traffic_flow_capacity(float(np.mean(lead_speed)), h, d0, float(result.vehicle_length_m[1])))
    else:
        tfc = math.nan
    return {
        "collided": bool(result.collided),
        "n_collisions": len(result.collisions),
        "first_collision_s": min((c.time_s for c in result.collisions), default=math.nan),
        "min_gap_m": min_gap,
        "min_gap_vehicle": gap_vehicle,
        "max_ttc_inv_1ps": max_ttc_inv,
        "min_ttc_s": min_ttc,
        "max_decel_mps2": max_decel,
        "rms_accel_mps2": rms_accel,
        "rms_accel_last_mps2": float(followers["rms_accel_mps2"].iloc[-1]),
        "rms_jerk_mps3": rms_jerk,
        "min_spacing_error_m": min_err,
        "string_gain_l2_max": _max_finite(l2),
        "string_gain_linf_max": _max_finite(linf),
        "string_gain_l2_max_from_car2": _max_finite(l2[1:]),
        "string_gain_linf_max_from_car2": _max_finite(linf[1:]),
        "tfc_vph": tfc,
    }


def _plain(value: Any) -> Any:
    """NumPy scalars as Python scalars (for JSON and for equal tables)."""
    if isinstance(value, np.generic):
        return value.item()
    return value


class MetricSpec:
    """A normalised metric spec: the named metrics and the callables, in order.

    Picklable when its callables are (module-level functions; the ``dask`` executor also
    sends lambdas and closures). :meth:`key` identifies it in the cache: the names, the
    window and each callable's qualified name and source text.
    """

    def __init__(self, spec: Any = None, window_s: Window = None) -> None:
        self.window_s: Window = None if window_s is None else (float(window_s[0]), float(window_s[1]))
        if self.window_s is not None and not self.window_s[0] < self.window_s[1]:
            raise ConfigError(f"window_s must be (start_s, end_s) with start < end, got {window_s!r}")
        if spec is None:
            items: Sequence[Any] = list(METRICS)
        elif callable(spec) or isinstance(spec, str):
            items = [spec]
        else:
            items = list(spec)
        self.names: list[str] = []
        self.functions: list[MetricFunction] = []
        for item in items:
            if isinstance(item, str):
                if item not in METRICS:
                    raise ConfigError(f"unknown metric {item!r}; named metrics: {', '.join(METRICS)}")
                if item not in self.names:
                    self.names.append(item)
            elif callable(item):
                self.functions.append(item)
            else:
                raise ConfigError(f"metrics must be names of {METRICS} or callables(result) -> dict, got {item!r}")
        if not self.names and not self.functions:
            raise ConfigError("metrics is empty")

    def key(self) -> str:
        """Text that changes when what the spec computes changes."""
        parts = [f"names={self.names}", f"window_s={self.window_s}"]
        for fn in self.functions:
            name = f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', repr(fn))}"
            try:
                source = inspect.getsource(fn)
            except (OSError, TypeError):
                source = ""
            parts.append(f"{name}:{hashlib.sha256(source.encode()).hexdigest()[:16]}")
        return "; ".join(parts)

    def compute(self, result: Result) -> dict[str, Any]:
        """The metrics of one run, named ones first, then each callable's dict in order."""
        out: dict[str, Any] = {}
        if self.names:
            every = default_metrics(result, self.window_s)
            out.update({n: every[n] for n in self.names})
        for fn in self.functions:
            values = fn(result)
            if not isinstance(values, dict):
                raise ConfigError(f"metric callable {fn!r} must return a dict, got {type(values).__name__}")
            out.update({str(k): _plain(v) for k, v in values.items()})
        return {k: _plain(v) for k, v in out.items()}
