r"""Frequency-domain string stability of the linear spacing laws.

For a string of identical vehicles, each with a first-order lower level

.. math::
    \dot a = \frac{a_{des} - a}{\tau}
    \quad\Longleftrightarrow\quad
    X(s) = \frac{A_{des}(s)}{s^2(\tau s + 1)}

(τ = ``lag_s``), the *string transfer function* Γ(s) maps the predecessor's acceleration
to the follower's. Because the vehicles are identical, the same Γ maps speed to speed and
position to position (X_i = G A_{des,i} with one G for all). The string is (L2-)string
stable when

.. math::
    \|\Gamma\|_\infty = \sup_{\omega \ge 0} |\Gamma(j\omega)| \le 1 .

All the laws below have Γ(0) = 1 (a constant speed is reproduced exactly), so the peak is
always ≥ 1; "string stable" here means ``peak ≤ 1 + PEAK_TOLERANCE``.

Three time gaps are easily confused; the toolbox names them so:

- the *analytic minimum string-stable time gap*, :func:`min_stable_time_gap`: the smallest h
  with ‖Γ‖∞ ≤ 1 for the linear law with lag τ and a pure delay θ (no constraints, no
  sampling of the V2V messages);
- the *smallest passing time gap in simulation (from the 2nd follower)*, the built-in study
  :func:`cacc_mpc.studies.min_stable_time_gap_vs_latency`: the smallest h of a grid from
  which every larger one runs the paper's oscillation without a collision and with every L2
  acceleration string gain of followers 2 … n ≤ 1 (the first follower drives behind the
  paper's imposed leader, which has no lag);
- the *smallest passing time gap in simulation (strict)*,
  :func:`cacc_mpc.reports.mpc.smallest_passing_time_gap`: every follower, the first one
  included, with L2 and L∞ gains ≤ 1 in both of the paper's oscillations.

The strict one is the largest of the three, the analytic one usually the smallest: the
simulated messages are also up to a broadcast period old (a longer effective delay), and
the first follower's gain is not that of a string of identical vehicles.

A V2V communication delay θ = ``delay_s`` enters as the exact factor exp(−jωθ) on the
communicated term (no Padé approximation: the frequency response of a pure delay is known
in closed form, so an approximation would only add error). Γ is therefore held as

.. math::
    \Gamma(s) = \Gamma_{direct}(s) + \Gamma_{delayed}(s)\, e^{-\theta s}

with two rational python-control transfer functions (see :class:`StringTransferFunction`).

This module is the analysis API above the laws. The Γ algebra itself
(:class:`StringTransferFunction`, :func:`peak_gain_of` and the per-law builders) lives in
:mod:`cacc_mpc.freqresp`, below the controllers, so that a law can state its own Γ without
importing its analysis; those names are re-exported here.

Laws (``controller`` is a registered name or a config object; each config provides its own
Γ through ``ControllerConfig.string_transfer_function``, built from :mod:`cacc_mpc.freqresp`):

- ``"ctg"``: Ioannou & Chien constant-time-gap law (paper eq. ``controller_CTH``).
  Radar only, so θ does not enter.
- ``"acc"``: the commercial ACC's spacing law (Winner, paper eq. ``eq_winner``) with
  τ_v = h and τ_d = γ/h (eq. ``taudgamma``). Radar only, so θ does not enter. The other ACC
  modes (speed control, transitional manoeuvres) are not linear following laws and are not
  part of Γ.
- ``"cacc"``: the CACC with Add-Ons keeps the same Winner spacing law; its Add-Ons (Ṙ_mod,
  braking distance, h_mod, μ-limits) are nonlinear and are **ignored** here, so Γ is that of
  the Winner law at the CACC's time gap.
- ``"ploeg"``: Ploeg et al. 2011 CACC with feed-forward of the predecessor's desired
  acceleration over V2V, delayed by θ.

- ``"mpc"``: the MPC without active constraints is a linear sampled law; its Γ is the
  exact sampled-data response of :class:`cacc_mpc.controllers.mpc.linear.SampledStringResponse`
  (with the configured extrapolation of the delayed broadcast acceleration; a broadcast
  plan is not part of it), evaluated up to the Nyquist frequency π/T_s.

If the rational part of Γ has a pole with Re ≥ 0 (one vehicle's loop is unstable), the
H∞ norm is infinite and :func:`peak_string_gain` returns ``math.inf``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .controllers.base import ControllerConfig, controller_config
from .errors import ConfigError, check_finite, check_nonnegative, check_positive
from .freqresp import (
    FrequencyResponse,
    StringTransferFunction,
    ctg_string_transfer_function,
    peak_gain_of,
    ploeg_string_transfer_function,
    winner_law_string_transfer_function,
    winner_string_transfer_function,
)

__all__ = [
    "DEFAULT_TIME_GAP_BOUNDS_S",
    "PEAK_TOLERANCE",
    "FrequencyResponse",
    "StringTransferFunction",
    "ctg_string_transfer_function",
    "frequency_response",
    "min_stable_time_gap",
    "peak_gain_of",
    "peak_string_gain",
    "ploeg_string_transfer_function",
    "string_transfer_function",
    "winner_law_string_transfer_function",
    "winner_string_transfer_function",
]

PEAK_TOLERANCE = 1e-6
"""A peak |Γ| ≤ 1 + PEAK_TOLERANCE counts as string stable (absorbs round-off at the
exactly-marginal points, e.g. CTG at h = 2τ where |Γ| touches 1 at ω > 0)."""

DEFAULT_TIME_GAP_BOUNDS_S = (0.01, 10.0)
"""Search range [s] of :func:`min_stable_time_gap`: from a gap far below any practical
CACC (0.01 s) to far above any ACC setting (10 s)."""

_TIME_GAP_SCAN_POINTS = 25
"""Coarse log scan of the time-gap range before the bisection (see min_stable_time_gap)."""

_TIME_GAP_XTOL_S = 1e-6
"""Bisection stops when the bracket on h is narrower than this [s]."""


def _resolve(controller: str | ControllerConfig) -> ControllerConfig:
    return controller_config(controller)


def string_transfer_function(
    controller: str | ControllerConfig, lag_s: float, delay_s: float
) -> StringTransferFunction:
    r"""Γ(s) from the predecessor's acceleration to the follower's, identical vehicles.

    Derivations (linearised about steady following, R = x_{i−1} − x_i − L, Ṙ = v_{i−1} −
    v_i, d_min drops out; X_i = A_des,i / (s²(τs + 1))):

    **CTG** (Ioannou & Chien 1993; Rajamani 2012 §7; paper eq. ``controller_CTH``),
    a_des = (Ṙ − λ(d_min + h v − R))/h with λ = ``gain_lambda_1ps``:

    .. math::
        h s^2(\tau s+1) X_i = (s+\lambda) X_{i-1} - (s + \lambda h s + \lambda) X_i
        \;\Rightarrow\;
        \Gamma(s) = \frac{s+\lambda}{h\tau s^3 + h s^2 + (1+\lambda h) s + \lambda}

    |den|² − |num|² = ω²[λ²h² + (h² − 2hτ(1+λh))ω² + h²τ²ω⁴] ≥ 0 for all ω iff h ≥ 2τ
    (paper eq. ``condition_CTH``); at h = 2τ the peak is exactly 1, reached at ω > 0.

    **Winner** (``"acc"``, ``"cacc"``; paper eq. ``eq_winner``), τ_v = h, τ_d = γ/h with
    γ = ``spacing_tau_product_s2`` (eq. ``taudgamma``): see
    :func:`winner_string_transfer_function`; with τ_v τ_d = γ,

    .. math::
        \Gamma(s) = \frac{(\gamma/h) s + 1}{\gamma\tau s^3 + \gamma s^2 + (\gamma/h + h) s + 1}
                  = \frac{s + h/\gamma}{h\tau s^3 + h s^2 + (1 + h^2/\gamma) s + h/\gamma},

    i.e. the CTG Γ with λ = h/γ. For ``"cacc"`` the nonlinear Add-Ons are ignored.

    **Ploeg** (Ploeg et al., "Design and experimental evaluation of cooperative adaptive
    cruise control", IEEE ITSC 2011), h u̇ = −u + k_p e + k_d ė + u_{i−1}(t − θ),
    e = R − r − h v, a = u/(τs + 1), k_p = ``gain_kp_1ps2``, k_d = ``gain_kd_1ps``. With
    E = X_{i−1} − (1 + hs) X_i, K = k_p + k_d s, G = 1/(s²(τs+1)) and X = G U for both cars:

    .. math::
        (hs+1)(1 + K G)\, U_i = (K G + e^{-\theta s})\, U_{i-1}
        \;\Rightarrow\;
        \Gamma(s) = \frac{k_p + k_d s + e^{-\theta s} s^2(\tau s+1)}
                         {(hs+1)\,(s^2(\tau s+1) + k_d s + k_p)}

    At θ = 0 this reduces to 1/(hs + 1): string stable for every h > 0.

    Parameters
    ----------
    controller:
        A registered name or a config object. The config provides its own Γ
        (``ControllerConfig.string_transfer_function``); the laws below and the MPC
        (:class:`cacc_mpc.controllers.mpc.linear.SampledStringResponse`) do, others raise
        :class:`ConfigError`.
    lag_s:
        Lower-level lag τ [s], > 0 (ȧ = (a_des − a)/τ).
    delay_s:
        V2V delay θ [s], ≥ 0. Ignored (Γ has no delay) for the radar-only laws ``"ctg"``,
        ``"acc"`` and ``"cacc"``: a radar-only law has no communication delay.
    """
    config = _resolve(controller)
    tau = check_positive("lag_s", lag_s)
    theta = check_nonnegative("delay_s", delay_s)
    check_positive(f"{type(config).__name__}.time_gap_s", config.time_gap_s)
    return config.string_transfer_function(tau, theta)


def frequency_response(
    controller: str | ControllerConfig, lag_s: float, delay_s: float, omega_rps: ArrayLike
) -> NDArray[np.complex128]:
    """Complex Γ(jω) at ``omega_rps`` [rad/s] (same shape); see :func:`string_transfer_function`.

    ``np.abs`` of the result is the Bode magnitude [–] (20·log10 for dB).
    """
    return string_transfer_function(controller, lag_s, delay_s).frequency_response(omega_rps)


def peak_string_gain(controller: str | ControllerConfig, lag_s: float, delay_s: float) -> float:
    """sup over ω ≥ 0 of |Γ(jω)| [–] for lag τ = ``lag_s`` [s] and V2V delay θ = ``delay_s`` [s].

    ≥ 1 always (Γ(0) = 1); ≤ 1 + :data:`PEAK_TOLERANCE` means string stable. ``math.inf`` if
    the vehicle loop itself is unstable. See :meth:`StringTransferFunction.peak_gain` for the
    numerical method and :func:`string_transfer_function` for Γ and its arguments.
    """
    return string_transfer_function(controller, lag_s, delay_s).peak_gain()


def min_stable_time_gap(
    controller: str | ControllerConfig,
    lag_s: float,
    delay_s: float,
    *,
    time_gap_bounds_s: tuple[float, float] = DEFAULT_TIME_GAP_BOUNDS_S,
) -> float:
    """The analytic minimum string-stable time gap: the smallest h [s] with peak
    |Γ| ≤ 1 + :data:`PEAK_TOLERANCE` (see the module docstring for the two simulated ones).

    Only the config's ``time_gap_s`` is varied; all its other fields are kept (for ``"acc"``
    and ``"cacc"`` τ_v = h and τ_d = γ/h follow h, as in the paper's eq. ``taudgamma``).

    Search range ``time_gap_bounds_s`` = (h_lo, h_hi), default (0.01, 10) s:

    - not string stable at h_hi → ``math.inf``;
    - string stable at h_lo → h_lo (e.g. Ploeg at θ = 0, stable for every h > 0);
    - otherwise the range is scanned on 25 log-spaced gaps, the largest unstable scan point
      and its stable neighbour bracket the boundary, and bisection narrows it to 1e-6 s;
      the upper end of the bracket is returned, so the result is (just) stable. The result
      is thus the smallest h above which every scanned gap is stable.

    Parameters as in :func:`string_transfer_function`.
    """
    config = _resolve(controller)
    check_positive("lag_s", lag_s)
    check_nonnegative("delay_s", delay_s)
    h_lo, h_hi = _check_bounds(time_gap_bounds_s)

    def stable(h: float) -> bool:
        trial = config.replace(time_gap_s=h)
        return string_transfer_function(trial, lag_s, delay_s).peak_gain() <= 1.0 + PEAK_TOLERANCE

    if not stable(h_hi):
        return math.inf
    if stable(h_lo):
        return h_lo
    scan = np.geomspace(h_lo, h_hi, _TIME_GAP_SCAN_POINTS)
    unstable_below, stable_above = h_lo, h_hi
    for k in range(scan.size - 2, 0, -1):  # from the top, skipping the ends already tested
        if not stable(float(scan[k])):
            unstable_below, stable_above = float(scan[k]), float(scan[k + 1])
            break
        stable_above = float(scan[k])
    while stable_above - unstable_below > _TIME_GAP_XTOL_S:
        mid = 0.5 * (unstable_below + stable_above)
        if stable(mid):
            stable_above = mid
        else:
            unstable_below = mid
    return stable_above


def _check_bounds(bounds: Any) -> tuple[float, float]:
    try:
        lo_raw, hi_raw = bounds
    except (TypeError, ValueError):
        raise ConfigError(f"time_gap_bounds_s must be a pair (low, high) in s, got {bounds!r}") from None
    lo = check_positive("time_gap_bounds_s[0]", lo_raw)
    hi = check_finite("time_gap_bounds_s[1]", hi_raw)
    if hi <= lo:
        raise ConfigError(f"time_gap_bounds_s must have low < high, got {bounds!r}")
    return lo, hi
