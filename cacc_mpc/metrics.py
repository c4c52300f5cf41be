"""Metrics of a :class:`~cacc_mpc.result.Result`: comfort, safety, string stability, capacity.

The safety oracles beyond min gap and TTC⁻¹ (RSS margin, TET/TIT, DRAC) are computed in
:mod:`cacc_mpc.safety` and importable from here; :func:`safety_summary` tabulates them.

All windows are ``(start_s, end_s)`` inclusive, None for the whole run; a window outside the
run raises :class:`~cacc_mpc.errors.ConfigError`. Samples after a collision are NaN and are
left out, so the figures of a run cut short by a collision cover less time than those of a
complete run: :func:`summarize` marks such rows (``complete`` is False) and
:func:`collision_table` gives the time, the cars and the impact speed.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .errors import ConfigError, check_instance, check_nonnegative, check_positive
from .result import Collision, Mode, Result
from .safety import (  # noqa: F401 (the oracles, available from metrics)
    DEFAULT_RSS,
    TTC_THRESHOLD_S,
    RSSParameters,
    drac_mps2,
    rss_distance_m,
    rss_margin_m,
    rss_min_distance_m,
    time_exposed_ttc_s,
    time_integrated_ttc_s2,
    ttc_s,
)
from .scenario import VEHICLE_LENGTH_M

if TYPE_CHECKING:
    import pandas as pd  # imported where a table is made: 0.3 s that `import cacc_mpc` need not pay

Window = tuple[float, float] | None


def rms(values: np.ndarray) -> float:
    """Root mean square of the finite samples, sqrt(mean(x²)); NaN when there are none."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def jerk_mps3(result: Result) -> np.ndarray:
    """Jerk da/dt by forward differences [m/s³], shape (vehicles, steps − 1)."""
    check_instance("metrics.jerk_mps3(result)", result, Result)
    return np.diff(result.accel_mps2, axis=1) / result.step_s


def spacing_error_m(result: Result) -> np.ndarray:
    """gap − (d_min + h·v) of each follower with its controller's h and d_min [m]
    (``Result.time_gap_s``, ``Result.standstill_gap_m``); NaN for the leader and for laws
    without either setting."""
    check_instance("metrics.spacing_error_m(result)", result, Result)
    h, d0 = result.time_gap_s, result.standstill_gap_m
    return result.gap_m - (d0[:, None] + h[:, None] * result.speed_mps)


def _nanmin(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(x.min()) if x.size else math.nan


def _nanmax(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(x.max()) if x.size else math.nan


def summarize(result: Result, window_s: Window = None) -> pd.DataFrame:
    """One row per vehicle (leader first) with comfort and safety figures in ``window_s``.

    Columns: ``vehicle, controller, rms_accel_mps2, rms_jerk_mps3, max_decel_mps2`` (the
    largest deceleration as a positive number), ``max_accel_mps2, min_gap_m,
    max_ttc_inv_1ps`` (closing only: the largest (v − v_ahead)/gap), ``min_spacing_error_m,
    final_spacing_error_m, collided`` (this vehicle hit the one ahead), ``coverage`` (the
    share of the window's samples where this vehicle's state exists) and ``complete`` (False
    for every row of a run cut short by a collision, and for any row whose window misses
    samples: its figures cover less than the window).
    """
    check_instance("metrics.summarize(result)", result, Result)
    mask = result.window_mask(window_s)
    jerk = jerk_mps3(result)
    jmask = mask[1:] & mask[:-1]
    err = spacing_error_m(result)
    collided = {c.follower for c in result.collisions}
    rows = []
    for i in range(result.n_vehicles):
        a = result.accel_mps2[i, mask]
        coverage = float(np.isfinite(result.speed_mps[i, mask]).mean()) if mask.any() else 0.0
        e = err[i, mask]
        finite_e = e[np.isfinite(e)]
        rows.append(
            {
                "vehicle": i,
                "controller": result.controller_names[i],
                "rms_accel_mps2": rms(a),
                "rms_jerk_mps3": rms(jerk[i, jmask]),
                "max_decel_mps2": max(0.0, -_nanmin(a)) if np.isfinite(a).any() else math.nan,
                "max_accel_mps2": _nanmax(a),
                "min_gap_m": _nanmin(result.gap_m[i, mask]),
                "max_ttc_inv_1ps": _nanmax(result.ttc_inv_1ps[i, mask]),
                "min_spacing_error_m": _nanmin(e),
                "final_spacing_error_m": float(finite_e[-1]) if finite_e.size else math.nan,
                "collided": i in collided,
                "coverage": coverage,
                "complete": not result.collided and coverage == 1.0,
            }
        )
    import pandas as pd

    return pd.DataFrame(rows)


def impact_speed_mps(result: Result, collision: Collision) -> float:
    """Closing speed v_follower − v_ahead [m/s] at the first sample with the gap ≤ 0."""
    k = round(collision.time_s / result.step_s)
    return float(result.speed_mps[collision.follower, k] - result.speed_mps[collision.leader_index, k])


def collision_table(result: Result) -> pd.DataFrame:
    """One row per collision: ``time_s, follower, leader_index, impact_speed_mps``."""
    check_instance("metrics.collision_table(result)", result, Result)
    import pandas as pd

    return pd.DataFrame(
        [
            {
                "time_s": c.time_s,
                "follower": c.follower,
                "leader_index": c.leader_index,
                "impact_speed_mps": impact_speed_mps(result, c),
            }
            for c in result.collisions
        ],
        columns=["time_s", "follower", "leader_index", "impact_speed_mps"],
    )


def worst_follower(table: pd.DataFrame, column: str, largest: bool = False) -> tuple[int, float]:
    """(vehicle, value) of the follower with the smallest (``largest``: largest) ``column``.

    ``table`` is a :func:`summarize` table; the leader (row 0) is left out, NaN values too.
    (−1, NaN) when no follower has a value.
    """
    if column not in table.columns:
        raise ConfigError(f"column must be one of {list(table.columns)}, got {column!r}")
    values = table[column].iloc[1:].astype(float).dropna()
    if values.empty:
        return -1, math.nan
    index = values.idxmax() if largest else values.idxmin()
    return int(table.loc[index, "vehicle"]), float(values[index])


def harmonic_amplitude(signal: np.ndarray, time_s: np.ndarray, omega_rps: float) -> complex:
    """Complex amplitude of ``signal`` at ``omega_rps`` [rad/s]: 2·mean(x·e^{−jωt}).

    Exact for a sinusoid A·sin(ωt + φ) (|·| = A) sampled over whole periods; the string
    gain at ω is the ratio of two cars' magnitudes.
    """
    x = np.asarray(signal, dtype=float)
    t = np.asarray(time_s, dtype=float)
    if x.shape != t.shape:
        raise ConfigError(f"signal and time_s must have the same shape, got {x.shape} and {t.shape}")
    return complex(2.0 * np.mean(x * np.exp(-1j * omega_rps * t)))


def _norm(x: np.ndarray, norm: str, step_s: float) -> float:
    x = x[np.isfinite(x)]
    if norm == "l2":
        return float(np.sqrt(np.sum(x * x) * step_s))
    return float(np.max(np.abs(x))) if x.size else math.nan


def string_gain(result: Result, signal: str = "accel", norm: str = "l2", window_s: Window = None) -> np.ndarray:
    """Each follower's norm of ``signal`` divided by its predecessor's (one ratio per follower).

    The predecessor is the vehicle ahead of it in the lane over the whole window
    (:meth:`~cacc_mpc.result.Result.lane_predecessors`; row i − 1 in a platoon nobody
    enters or leaves); NaN where there is none or it changed within the window (a cut-out, a
    merge): a ratio between two different cars measures no string.

    ``signal``: ``"accel"`` (acceleration) or ``"speed"`` (speed deviation from the speed at
    the window's first sample). ``norm``: ``"l2"`` (sqrt(∫x² dt)) or ``"linf"`` (max |x|).
    A ratio > 1 means the disturbance grows along the string (string instability). A ratio
    is NaN when the window misses samples of either car (a run cut short), never a norm of
    part of the window.
    """
    check_instance("metrics.string_gain(result)", result, Result)
    if signal not in ("accel", "speed"):
        raise ConfigError(f"signal must be 'accel' or 'speed', got {signal!r}")
    if norm not in ("l2", "linf"):
        raise ConfigError(f"norm must be 'l2' or 'linf', got {norm!r}")
    mask = result.window_mask(window_s)
    if signal == "accel":
        x = result.accel_mps2[:, mask]
    else:
        x = result.speed_mps[:, mask]
        x = x - x[:, :1]
    norms = np.array([_norm(row, norm, result.step_s) if np.isfinite(row).all() else math.nan for row in x])
    ahead = np.array(result.lane_predecessors(window_s)[1:])
    before = np.where(ahead >= 0, norms[np.maximum(ahead, 0)], math.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        return norms[1:] / before


FOLLOWING_MIN_SPEED_MPS = 5.0
"""Below this speed [m/s] a sample is no following at speed: gap/v grows without bound as
v → 0 (the standstill gap d₀ over a vanishing speed), so crawling samples would swamp the
median of :func:`effective_time_gap_s`."""
FOLLOWING_MAX_RANGE_RATE_MPS = 0.5
"""A sample with |Ṙ| above this [m/s] is closing in or falling back, not following: the
steady gap of a spacing policy holds only at Ṙ ≈ 0."""


def steady_following(result: Result, window_s: Window = None) -> np.ndarray:
    """Boolean (vehicle × samples of ``window_s``): the car follows another steadily at speed.

    True where the car is in the lane behind another (finite gap), drives at
    v ≥ :data:`FOLLOWING_MIN_SPEED_MPS`, |Ṙ| ≤ :data:`FOLLOWING_MAX_RANGE_RATE_MPS` and its
    controller is in neither speed (cruise) control nor the leader's imposed motion.
    """
    check_instance("metrics.steady_following(result)", result, Result)
    mask = result.window_mask(window_s)
    v, gap = result.speed_mps[:, mask], result.gap_m[:, mask]
    rate, mode = result.range_rate_mps[:, mask], result.mode[:, mask]
    with np.errstate(invalid="ignore"):
        return (
            np.isfinite(gap)
            & (v >= FOLLOWING_MIN_SPEED_MPS)
            & (np.abs(rate) <= FOLLOWING_MAX_RANGE_RATE_MPS)
            & (mode != Mode.SPEED)
            & (mode != Mode.IMPOSED)
        )


def _median_per_follower(result: Result, window_s: Window, values: np.ndarray) -> np.ndarray:
    """Each vehicle's median of ``values`` (vehicle × window samples) over its steady-following samples."""
    steady = steady_following(result, window_s)
    out = np.full(result.n_vehicles, math.nan)
    for i in range(1, result.n_vehicles):
        if steady[i].any():
            out[i] = float(np.median(values[i, steady[i]]))
    return out


def _median_of_followers(per_vehicle: np.ndarray) -> float:
    finite = per_vehicle[1:][np.isfinite(per_vehicle[1:])]
    return float(np.median(finite)) if finite.size else math.nan


def effective_time_gaps_s(result: Result, window_s: Window = None) -> np.ndarray:
    """Each vehicle's measured time gap [s]: the median of gap/v over its steady-following
    samples in ``window_s`` (:func:`steady_following`); NaN for the leader and for a car with
    no such sample.

    It is the time headway of traffic engineering without the car length: a law whose steady
    spacing is d = d₀ + h·v keeps

        gap/v = h + d₀/v,

    e.g. 1 s + 2 m/(22.2 m/s) = 1.09 s for the CTG law at h = 1 s, 80 km/h (Rajamani,
    *Vehicle Dynamics and Control*, 2nd ed., 2012, §7.5, constant-time-gap spacing).
    """
    mask = result.window_mask(window_s)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = result.gap_m[:, mask] / result.speed_mps[:, mask]
    return _median_per_follower(result, window_s, ratio)


def effective_time_gap_s(result: Result, window_s: Window = None) -> float:
    """The run's measured time gap [s]: the median over the followers of
    :func:`effective_time_gaps_s` (each the median of gap/v over its steady-following
    samples in ``window_s``), NaN when no follower follows steadily at speed:

        h_eff = median_i median_k { gap_i(t_k) / v_i(t_k) : car i follows steadily at t_k }.

    What a law keeps, beside the h it is given: a constant-time-gap law at steady state has
    h_eff = h + d₀/v; a law that plans on a larger gap (the MPC's safety policy) shows it here.
    """
    return _median_of_followers(effective_time_gaps_s(result, window_s))


def kept_time_gap_s(result: Result, window_s: Window = None) -> float:
    """The h of the spacing policy d₀ + h·v that the run kept [s]: the median over the
    followers of the median of (gap − d₀)/v over each one's steady-following samples, with
    d₀ its controller's standstill gap (``Result.standstill_gap_m``; 0 for a law without
    one). Equal to the nominal h for a constant-time-gap law at steady state (the d₀/v of
    :func:`effective_time_gap_s` taken out); where a law sits on the capacity curve
    3600·v/(d₀ + h·v + L) (:func:`traffic_flow_capacity`)."""
    mask = result.window_mask(window_s)
    d0 = np.nan_to_num(result.standstill_gap_m, nan=0.0)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = (result.gap_m[:, mask] - d0) / result.speed_mps[:, mask]
    return _median_of_followers(_median_per_follower(result, window_s, ratio))


def traffic_flow_capacity(
    speed_mps: float | np.ndarray,
    time_gap_s: float,
    standstill_gap_m: float = 2.0,
    car_length_m: float = VEHICLE_LENGTH_M,
) -> float | np.ndarray:
    """TFC = 3600·v/(L_v + L_c) [vehicles/lane/h] (paper, eq. lane_capac2).

    L_v = d_min + h·v is the spacing of the constant-time-gap policy, L_c the car length.
    """
    check_nonnegative("time_gap_s", time_gap_s)
    check_nonnegative("standstill_gap_m", standstill_gap_m)
    check_positive("car_length_m", car_length_m)
    v = np.asarray(speed_mps, dtype=float)
    if np.any(v < 0) or not np.all(np.isfinite(v)):
        raise ConfigError(f"speed_mps must be finite and >= 0, got {speed_mps!r}")
    tfc = 3600.0 * v / (standstill_gap_m + time_gap_s * v + car_length_m)
    return float(tfc) if tfc.ndim == 0 else tfc


SAFETY_COLUMNS = ("min_rss_margin_m", "tet_s", "tit_s2", "max_drac_mps2")
"""The oracles of :func:`safety_summary` (besides ``vehicle``, ``controller``, ``collided``)."""


def safety_summary(
    result: Result,
    window_s: Window = None,
    rss: RSSParameters = DEFAULT_RSS,
    ttc_threshold_s: float = TTC_THRESHOLD_S,
) -> pd.DataFrame:
    """One row per vehicle (leader first, NaN) with the oracles of :mod:`cacc_mpc.safety` in
    ``window_s``: ``min_rss_margin_m`` (the smallest gap − d_min of RSS, with ``rss``),
    ``tet_s`` and ``tit_s2`` (time exposed and time-integrated TTC below
    ``ttc_threshold_s``), ``max_drac_mps2`` (the largest DRAC) and ``collided``.
    :func:`worst_safety` names the worst follower of each."""
    mask = result.window_mask(window_s)
    margin = rss_margin_m(result, rss)[:, mask]
    drac = drac_mps2(result)[:, mask]
    tet = time_exposed_ttc_s(result, ttc_threshold_s, mask)
    tit = time_integrated_ttc_s2(result, ttc_threshold_s, mask)
    collided = {c.follower for c in result.collisions}
    rows = []
    for i in range(result.n_vehicles):
        leader = i == 0
        rows.append(
            {
                "vehicle": i,
                "controller": result.controller_names[i],
                "min_rss_margin_m": math.nan if leader else _nanmin(margin[i]),
                "tet_s": float(tet[i]),
                "tit_s2": float(tit[i]),
                "max_drac_mps2": math.nan if leader else _nanmax_inf(drac[i]),
                "collided": i in collided,
            }
        )
    import pandas as pd

    return pd.DataFrame(rows)


def _nanmax_inf(x: np.ndarray) -> float:
    """The largest non-NaN value (inf counts: a DRAC at a collision)."""
    x = x[~np.isnan(x)]
    return float(x.max()) if x.size else math.nan


def worst_safety(table: pd.DataFrame) -> dict[str, tuple[int, float]]:
    """Column → (vehicle, value) of the worst follower of a :func:`safety_summary` table: the
    smallest RSS margin, the longest TET, the largest TIT and DRAC (a tie, e.g. no exposure
    at all, names the first of the tied followers)."""
    return {column: worst_follower(table, column, largest=column != "min_rss_margin_m") for column in SAFETY_COLUMNS}
