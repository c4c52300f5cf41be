"""Surrogate safety measures of a :class:`~cacc_mpc.result.Result`, per vehicle and step.

Beside the minimum gap and the largest TTC⁻¹ of :func:`cacc_mpc.metrics.summarize`, three
oracles from the safety literature, each on the true states the run recorded (row i follows
row i − 1; row 0, the leader, has none and is NaN):

**RSS minimum safe distance** (Shalev-Shwartz, Shammah & Shashua 2017, "On a formal model of
safe and scalable self-driving cars", arXiv:1708.06374, Definition 1). The gap the rear car
(speed v_r) needs so that it stops behind the front car (v_f) even if, during its response
time ρ, it accelerates at up to a_max and then brakes at only b_min, while the front car
brakes at up to b_max:

.. math::
    d_{min} = \\left[v_r\\,\\rho + \\tfrac12 a_{max}\\,\\rho^2
              + \\frac{(v_r + \\rho\\,a_{max})^2}{2\\,b_{min}} - \\frac{v_f^2}{2\\,b_{max}}\\right]_+

and its margin gap − d_min (negative: the gap is not RSS-safe). Defaults
(:class:`RSSParameters`): ρ = 0.5 s, the nominal lower-level lag τ of the paper's cars (the
time a brake command needs to take 63 % effect); a_max = 2 m/s², the controllers' highest
command a_max^des (paper), so the most a follower can accelerate; b_min = 4 m/s² and
b_max = 8 m/s², the longitudinal minimum and maximum braking of the test parameters of
Intel's reference implementation of RSS (ad-rss-lib,
``ad_rss/impl/test/test_support/RssTestParameters.hpp``), whose response times there are 1 s
for the ego car and 2 s for others; b_max = 8 m/s² exceeds what a wet road (μ = 0.5, μg =
4.9 m/s²) lets a car brake: RSS's worst case, not the road's.

**Time-exposed and time-integrated TTC** (Minderhoud & Bovy 2001, "Extended time-to-collision
measures for road traffic safety assessment", Accident Analysis & Prevention 33, 89–97). With
TTC = gap/(v_r − v_f) while closing (v_r > v_f), infinite otherwise, and a threshold TTC*:

.. math::
    TET = \\sum_k \\Delta t\\,[0 < TTC_k < TTC^*], \\qquad
    TIT = \\sum_k (TTC^* - TTC_k)\\,\\Delta t\\,[0 < TTC_k < TTC^*]

per vehicle over the samples k of the window (rectangle rule, Δt the result's step). Default
TTC* = 3 s, the TTC threshold of SUMO's SSM device (``device.ssm.thresholds``, TTC 3.0 s;
Minderhoud & Bovy discuss 1–3 s). A sample with gap ≤ 0 is a collision
(:func:`cacc_mpc.metrics.collision_table`), not a short TTC, and is not counted.

**DRAC**, the deceleration rate to avoid a crash (Cooper & Ferguson 1976, "Traffic studies at
T-junctions: a conflict simulation model", Traffic Engineering & Control 17, 306–309; Archer
2005, "Indicators for traffic safety assessment and prediction and their application in
micro-simulation modelling", doctoral thesis, KTH Stockholm): the constant deceleration
relative to the front car that stops the closing within the gap,

.. math::
    DRAC = \\frac{(v_r - v_f)^2}{2\\,\\text{gap}} \\text{ while closing, else } 0

(infinite at a gap ≤ 0 while closing). SUMO's SSM device flags DRAC > 3 m/s²
(``device.ssm.thresholds``); 3.35 m/s² is the threshold of a serious conflict often taken from
Archer (2005).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import check_nonnegative, check_positive
from .result import Result

TTC_THRESHOLD_S = 3.0
"""Default TTC* [s] of TET and TIT: SUMO's SSM device's TTC threshold."""


@dataclass(frozen=True)
class RSSParameters:
    """The four parameters of the longitudinal RSS distance (module docstring for the sources)."""

    response_time_s: float = 0.5
    """ρ [s], the rear car's response time."""
    accel_max_mps2: float = 2.0
    """a_max [m/s²], the rear car's largest acceleration during ρ."""
    brake_min_mps2: float = 4.0
    """b_min [m/s²], the braking the rear car is sure to apply after ρ (positive)."""
    brake_max_mps2: float = 8.0
    """b_max [m/s²], the hardest braking of the front car (positive)."""

    def __post_init__(self) -> None:
        check_positive("RSSParameters.response_time_s", self.response_time_s)
        check_positive("RSSParameters.brake_min_mps2", self.brake_min_mps2)
        check_positive("RSSParameters.brake_max_mps2", self.brake_max_mps2)
        check_nonnegative("RSSParameters.accel_max_mps2", self.accel_max_mps2)


DEFAULT_RSS = RSSParameters()
"""The default parameters (class docstring, module docstring for their sources)."""


def rss_min_distance_m(
    rear_speed_mps: np.ndarray | float, front_speed_mps: np.ndarray | float, params: RSSParameters = DEFAULT_RSS
) -> np.ndarray:
    """d_min of RSS Definition 1 [m] for the rear and front speeds (arrays broadcast; module
    docstring)."""
    v_r = np.asarray(rear_speed_mps, dtype=float)
    v_f = np.asarray(front_speed_mps, dtype=float)
    rho, a = params.response_time_s, params.accel_max_mps2
    d = (
        v_r * rho
        + 0.5 * a * rho**2
        + (v_r + rho * a) ** 2 / (2.0 * params.brake_min_mps2)
        - v_f**2 / (2.0 * params.brake_max_mps2)
    )
    return np.maximum(d, 0.0)


def _front_speed_mps(result: Result) -> np.ndarray:
    """v of the car ahead of each row in the lane [m/s], v + Ṙ with Ṙ the recorded range rate
    to it (:mod:`cacc_mpc.lane`: the car ahead need not be the row before); NaN where there
    is none (the leader, a car not in the lane)."""
    return result.speed_mps + result.range_rate_mps


def rss_distance_m(result: Result, params: RSSParameters = DEFAULT_RSS) -> np.ndarray:
    """d_min of each follower at each step [m], vehicle × step (NaN for the leader)."""
    return rss_min_distance_m(result.speed_mps, _front_speed_mps(result), params)


def rss_margin_m(result: Result, params: RSSParameters = DEFAULT_RSS) -> np.ndarray:
    """gap − d_min [m], vehicle × step: negative where the gap is shorter than RSS's safe
    distance (NaN for the leader and after a collision)."""
    return result.gap_m - rss_distance_m(result, params)


def closing_speed_mps(result: Result) -> np.ndarray:
    """v_r − v_f = −Ṙ [m/s], vehicle × step, positive when closing (NaN for the leader)."""
    return -result.range_rate_mps


def ttc_s(result: Result) -> np.ndarray:
    """TTC = gap/(v_r − v_f) [s] while closing, +inf otherwise, vehicle × step (NaN for the
    leader and after a collision; ≤ 0 at a collision sample)."""
    return ttc_of_s(result.gap_m, closing_speed_mps(result))


def ttc_of_s(gap_m: np.ndarray, closing_mps: np.ndarray) -> np.ndarray:
    """TTC = gap/closing speed [s] where closing (> 0), +inf otherwise, NaN where either is
    NaN (arrays of any shape, broadcast): :func:`ttc_s` on arrays that are not a result's
    (the SUMO drivers of a co-simulation)."""
    closing = np.asarray(closing_mps, dtype=float)
    gap = np.asarray(gap_m, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where(closing > 0.0, gap / closing, np.inf)
    return np.where(np.isnan(gap) | np.isnan(closing), np.nan, ttc)


def _exposed(result: Result, threshold_s: float, mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    ttc = ttc_s(result)
    if mask is not None:
        ttc = np.where(mask[None, :], ttc, np.nan)
    with np.errstate(invalid="ignore"):
        exposed = (ttc > 0.0) & (ttc < threshold_s)
    return ttc, exposed


def time_exposed_ttc_s(
    result: Result, threshold_s: float = TTC_THRESHOLD_S, mask: np.ndarray | None = None
) -> np.ndarray:
    """TET [s] of each vehicle: the time with 0 < TTC < TTC* (``threshold_s``), over the samples
    of ``mask`` (a :meth:`Result.window_mask`, None: all); NaN for the leader."""
    check_positive("threshold_s (TTC*)", threshold_s)
    _, exposed = _exposed(result, threshold_s, mask)
    tet = exposed.sum(axis=1) * result.step_s
    return _leader_nan(tet.astype(float))


def time_integrated_ttc_s2(
    result: Result, threshold_s: float = TTC_THRESHOLD_S, mask: np.ndarray | None = None
) -> np.ndarray:
    """TIT [s²] of each vehicle: Σ (TTC* − TTC) Δt over the samples with 0 < TTC < TTC*;
    NaN for the leader."""
    check_positive("threshold_s (TTC*)", threshold_s)
    ttc, exposed = _exposed(result, threshold_s, mask)
    tit = np.where(exposed, threshold_s - ttc, 0.0).sum(axis=1) * result.step_s
    return _leader_nan(tit)


def drac_mps2(result: Result) -> np.ndarray:
    """DRAC = (v_r − v_f)²/(2 gap) [m/s²] while closing, else 0, vehicle × step (inf at a gap
    ≤ 0 while closing; NaN for the leader and after a collision)."""
    closing = closing_speed_mps(result)
    gap = result.gap_m
    with np.errstate(divide="ignore", invalid="ignore"):
        drac = np.where(closing > 0.0, np.where(gap > 0.0, closing**2 / (2.0 * gap), np.inf), 0.0)
    return np.where(np.isnan(gap) | np.isnan(closing), np.nan, drac)


def _leader_nan(per_vehicle: np.ndarray) -> np.ndarray:
    per_vehicle[0] = np.nan
    return per_vehicle
